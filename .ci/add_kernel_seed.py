"""Add a numba kernel seed to a built extension zip: ``python add_kernel_seed.py ZIP SEED``.

``SEED`` is a folder written by ``python -m addon.kernels build`` (its manifest.json
names the system and machine it was compiled on). Its files go into the zip under
``kernel_seed/``, where the installed extension looks for them at first use
(``addon.kernels.use_shipped_seed``). Standard library only. Refuses a seed for another
platform than the zip's (``..._linux_x64.zip`` takes only a linux / x86_64 seed) and a zip that
already holds one.
"""

import json
import sys
import zipfile
from pathlib import Path

#: the zip name's platform suffix (blender_ext.py --split-platforms) -> (sys.platform, machine)
PLATFORMS = {"linux_x64": ("linux", "x86_64"), "macos_arm64": ("darwin", "arm64"),
             "windows_x64": ("win32", "amd64")}


def main(argv=None) -> int:
    zip_path, seed = (Path(a) for a in (argv or sys.argv[1:]))
    manifest = json.loads((seed / "manifest.json").read_text(encoding="utf-8"))
    suffix = next((p for p in PLATFORMS if zip_path.stem.endswith("-" + p)), None)
    if suffix is None or PLATFORMS[suffix] != (manifest["system"], manifest["machine"]):
        print(f"add_kernel_seed: the seed is for {manifest['system']}/{manifest['machine']}, "
              f"not for {zip_path.name}", file=sys.stderr)
        return 1
    files = [seed / "manifest.json"] + [seed / rel for rel in manifest["files"]]
    with zipfile.ZipFile(zip_path, "a", compression=zipfile.ZIP_DEFLATED) as z:
        if any(n.startswith("kernel_seed/") for n in z.namelist()):
            print(f"add_kernel_seed: {zip_path.name} already holds a kernel seed", file=sys.stderr)
            return 1
        for f in files:
            z.write(f, "kernel_seed/" + f.relative_to(seed).as_posix())
    size = sum(f.stat().st_size for f in files)
    print(f"add_kernel_seed: {len(files)} files ({size / 1e6:.1f} MB, {manifest['cpu_name']} CPU, "
          f"numba {manifest['numba']}) added to {zip_path.name}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
