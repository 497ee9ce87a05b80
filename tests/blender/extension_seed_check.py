"""Install a built ScanReel zip that carries a kernel seed and check its first use.

Run as ``python extension_seed_check.py <zip> <tiny.pts>`` with BLENDER_USER_RESOURCES pointing at
an empty folder (tests/blender/test_extension_seed.py does, in a subprocess). Enabling the
extension seeds numba's cache from ``kernel_seed/`` (preferences.seed_numba_cache); the import
operator then runs the PTS parser, whose kernels the seed holds. Prints one JSON line: the
seeding report, the CPU name numba runs with, the kernels compiled during the import, the
seeded kernels loaded from the cache, and any cache file inside the extension's own folder.
"""

import json
import os
import sys
from pathlib import Path

import bpy  # first: addon_utils lives on the path that importing bpy sets up
import addon_utils  # noqa: F401

zip_path, pts_path = sys.argv[1], sys.argv[2]
module_name = "bl_ext.user_default.scanreel"
bpy.ops.extensions.package_install_files(filepath=zip_path, repo="user_default", enable_on_install=True)
result = {"enabled": module_name in {m.module for m in bpy.context.preferences.addons}}
extension_dir = Path(sys.modules[module_name].__file__).parent
kernel_cache = sys.modules[module_name + ".addon.core.kernel_cache"]
result["seed"] = kernel_cache.LAST_SEED
result["numba_cpu_name"] = os.environ.get("NUMBA_CPU_NAME")
seeded = {Path(rel).name.split(".py3")[0]
          for rel in json.loads((extension_dir / "kernel_seed" / "manifest.json").read_text())["files"]}

from numba.core import event  # noqa: E402
from numba.core.registry import CPUDispatcher  # noqa: E402


def kernel_name(dispatcher):
    f = dispatcher.py_func
    return f"{Path(f.__code__.co_filename).stem}.{f.__qualname__}-{f.__code__.co_firstlineno}"


bpy.data.batch_remove(list(bpy.data.objects) + list(bpy.data.meshes))
with event.install_recorder("numba:compile") as rec:
    result["import_result"] = sorted(bpy.ops.import_scene.scanreel_points(filepath=pts_path))
result["n_vertices"] = sum(len(o.data.vertices) for o in bpy.data.objects if o.type == 'MESH')
result["compiled"] = sorted({kernel_name(ev.data["dispatcher"]) for _, ev in rec.buffer if ev.is_start})
loaded = []
for name, module in list(sys.modules.items()):
    if name.startswith(module_name + ".addon."):
        for value in list(vars(module).values()):
            if isinstance(value, CPUDispatcher) and sum(value.stats.cache_hits.values()):
                loaded.append(kernel_name(value))
result["loaded_from_cache"] = sorted(loaded)
result["seeded_kernels"] = sorted(seeded)
result["cache_files_in_extension"] = sorted(
    str(p.relative_to(extension_dir)) for p in extension_dir.rglob("*")
    if p.suffix in (".nbi", ".nbc") and "kernel_seed" not in p.parts)
cache = Path(os.environ["NUMBA_CACHE_DIR"])
formats_cache = cache / kernel_cache.numba_subpath(extension_dir / "addon" / "formats")
result["seeded_files"] = sorted(p.name for p in formats_cache.iterdir()) if formats_cache.is_dir() else []
result["cache_in_user_dir"] = str(cache).startswith(bpy.utils.extension_path_user(module_name, create=False))
addon_utils.disable(module_name, default_set=True)
print("EXTENSION_SEED_CHECK " + json.dumps(result))
