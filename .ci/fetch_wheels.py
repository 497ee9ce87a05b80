"""Download the wheels that blender_manifest.toml lists, for every platform it declares, into wheels/.

Run with any Python 3.11 that has pip (no bpy needed): ``python3.11 .ci/fetch_wheels.py``.
The pins come from requirements-wheels.txt. For each Blender platform, ``pip download`` is asked for
exactly those pins with that platform's wheel tags and Python 3.11 (the Python of Blender 4.2 LTS
to 5.0), so pip picks the wheel a user's Blender on that platform would accept. Pure wheels
(``py3-none-any``) serve every platform and are fetched once.

* Without options: fetch whatever the manifest names and wheels/ lacks, then check that the files
  pip chose are exactly the manifest's list (exit 1 and print the right list if not).
* ``--update-manifest``: fetch for every platform and rewrite the manifest's ``wheels = [...]`` block
  to the files pip chose (after changing a pin or a platform).

Intel Macs (``macos-x64``) are not a platform here: numba 0.68.1, llvmlite 0.50.0 and pye57 0.4.19
publish no x86_64 macOS wheels, so such a build could not load its compiled kernels.
"""

import argparse
import os
import re
import subprocess
import sys
import tempfile
import tomllib

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
MANIFEST = os.path.join(ROOT, "blender_manifest.toml")
PINS = os.path.join(ROOT, "requirements-wheels.txt")
WHEELS = os.path.join(ROOT, "wheels")

# pip --platform tags each Blender platform accepts, newest first. Blender 4.2+ needs glibc 2.28 on
# Linux and macOS 11.2 on Apple silicon; numba/llvmlite are tagged macosx_12_0, so macOS 12+.
PIP_PLATFORMS = {
    "linux-x64": ["manylinux_2_28_x86_64", "manylinux_2_27_x86_64", "manylinux_2_17_x86_64",
                  "manylinux2014_x86_64"],
    "macos-arm64": ["macosx_14_0_arm64", "macosx_13_0_arm64", "macosx_12_0_arm64",
                    "macosx_11_0_arm64", "macosx_11_0_universal2", "macosx_10_9_universal2"],
    "windows-x64": ["win_amd64"],
}
PYTHON_VERSION = "3.11"


def read_pins(path=PINS):
    """{normalised distribution name: version} from requirements-wheels.txt (``name==version`` lines)."""
    pins = {}
    with open(path) as f:
        for line in f:
            line = line.split("#")[0].strip()
            if line:
                name, version = line.split("==")
                pins[normalise(name)] = version.strip()
    return pins


def normalise(name):
    """Wheel-file form of a distribution name (PEP 427: lower case, runs of -_. become _)."""
    return re.sub(r"[-_.]+", "_", name).lower()


def wheel_fields(filename):
    """(distribution, version, python tag, abi tag, platform tag) of a wheel file name."""
    parts = os.path.basename(filename)[:-len(".whl")].split("-")
    if len(parts) not in (5, 6):
        raise ValueError(f"{filename}: not a wheel file name")
    return normalise(parts[0]), parts[1], parts[-3], parts[-2], parts[-1]


def pip_download(platform, dest):
    """Download every pin for one Blender platform into dest; return the file names pip chose."""
    with tempfile.TemporaryDirectory(dir=dest, prefix=".fetch-") as tmp:
        cmd = [sys.executable, "-m", "pip", "download", "-q", "--no-deps", "--only-binary=:all:",
               "--implementation", "cp", "--python-version", PYTHON_VERSION, "-d", tmp, "-r", PINS]
        for tag in PIP_PLATFORMS[platform]:
            cmd += ["--platform", tag]
        print(f"fetch_wheels: {platform}", flush=True)
        subprocess.run(cmd, check=True)
        names = sorted(os.listdir(tmp))
        for name in names:
            os.replace(os.path.join(tmp, name), os.path.join(dest, name))
    return names


def manifest_block(wheels):
    """The manifest's ``wheels = [...]`` text for these file names (pure wheels first, then by name)."""
    lines = "".join(f'  "./wheels/{w}",\n' for w in wheels)
    return f"wheels = [\n{lines}]"


def ordered(names):
    return sorted(set(names), key=lambda w: (wheel_fields(w)[4] != "any", w.lower()))


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--update-manifest", action="store_true",
                        help="fetch for every platform and rewrite the manifest's wheels list")
    args = parser.parse_args(argv)

    with open(MANIFEST, "rb") as f:
        manifest = tomllib.load(f)
    platforms = manifest.get("platforms", [])
    unknown = [p for p in platforms if p not in PIP_PLATFORMS]
    if unknown:
        print("fetch_wheels: no pip tags known for manifest platforms", unknown)
        return 1
    wanted = [os.path.basename(w) for w in manifest.get("wheels", [])]
    os.makedirs(WHEELS, exist_ok=True)
    if not args.update_manifest and all(os.path.isfile(os.path.join(WHEELS, w)) for w in wanted):
        return 0

    chosen = []
    for platform in platforms:
        chosen += pip_download(platform, WHEELS)
    pins = read_pins()
    for name in chosen:
        dist, version, py, abi, _ = wheel_fields(name)
        if pins.get(dist) != version or py not in ("cp311", "py3", "py2.py3") \
                or abi not in ("cp311", "abi3", "none"):
            print(f"fetch_wheels: pip chose {name}, which is not a cp311 build of a pin")
            return 1
    chosen = ordered(chosen)

    if args.update_manifest:
        with open(MANIFEST) as f:
            text = f.read()
        new, n = re.subn(r"^wheels = \[\n(?:.*\n)*?\]", manifest_block(chosen), text, flags=re.M)
        if n != 1:
            print("fetch_wheels: no `wheels = [...]` block found in blender_manifest.toml")
            return 1
        with open(MANIFEST, "w") as f:
            f.write(new)
        print(f"fetch_wheels: manifest now lists {len(chosen)} wheels")
        return 0
    if chosen != ordered(wanted):
        print("fetch_wheels: the manifest's wheels differ from what pip chose for its platforms;",
              "run `python3.11 .ci/fetch_wheels.py --update-manifest`, or paste:",
              manifest_block(chosen), sep="\n")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
