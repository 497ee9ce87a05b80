"""Download the wheels that blender_manifest.toml lists into wheels/ (skips those already there).

Run with the project's venv python: ``python .ci/fetch_wheels.py``. The pins come from
requirements-wheels.txt; the file names must match the manifest exactly, or this exits 1.
"""

import os
import subprocess
import sys
import tomllib

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PLATFORMS = ["manylinux_2_28_x86_64", "manylinux_2_27_x86_64", "manylinux_2_17_x86_64",
             "manylinux2014_x86_64"]


def main():
    with open(os.path.join(ROOT, "blender_manifest.toml"), "rb") as f:
        wanted = [os.path.normpath(os.path.join(ROOT, w)) for w in tomllib.load(f).get("wheels", [])]
    missing = [w for w in wanted if not os.path.isfile(w)]
    if missing:
        dest = os.path.join(ROOT, "wheels")
        os.makedirs(dest, exist_ok=True)
        cmd = [sys.executable, "-m", "pip", "download", "-q", "--no-deps", "--only-binary=:all:",
               "--python-version", "3.11", "-d", dest, "-r",
               os.path.join(ROOT, "requirements-wheels.txt")]
        for p in PLATFORMS:
            cmd += ["--platform", p]
        print("fetch_wheels: downloading", len(missing), "wheels", flush=True)
        subprocess.run(cmd, check=True)
    still = [os.path.relpath(w, ROOT) for w in wanted if not os.path.isfile(w)]
    if still:
        print("fetch_wheels: the manifest names wheels that pip did not fetch:", *still, sep="\n  ")
        print("Update blender_manifest.toml to the file names now in wheels/.")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
