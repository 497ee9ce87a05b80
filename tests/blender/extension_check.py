"""Install a built ScanReel zip into a throw-away user extension repository and exercise it.

Run as ``python extension_check.py <zip> <tiny.pts>`` with BLENDER_USER_RESOURCES pointing at an
empty folder (tests/blender/test_extension.py does this in a subprocess, so the installed copy never
meets the development copy that the rest of the suite registers). Prints one JSON line.
"""

import json
import os
import sys

import bpy  # first: addon_utils lives on the path that importing bpy sets up
import addon_utils

zip_path, pts_path = sys.argv[1], sys.argv[2]
result = {}

bpy.ops.extensions.package_install_files(filepath=zip_path, repo="user_default", enable_on_install=True)
module_name = "bl_ext.user_default.scanreel"
result["enabled"] = module_name in {m.module for m in bpy.context.preferences.addons}
result["module_file"] = sys.modules[module_name].__file__ if module_name in sys.modules else None

# No default cube in the counts below (read_factory_settings would also disable the extension).
bpy.data.batch_remove(list(bpy.data.objects) + list(bpy.data.meshes))
op_class = getattr(bpy.types, "IMPORT_SCENE_OT_scanreel_points", None)
result["op_module"] = op_class.__module__ if op_class else None
result["import_result"] = sorted(bpy.ops.import_scene.scanreel_points(filepath=pts_path))
result["n_vertices"] = sum(len(o.data.vertices) for o in bpy.data.objects if o.type == 'MESH')
# Wheels shipped in the zip must be importable from the installed extension.
for lib in ("numba", "laspy", "pye57", "OpenEXR"):
    try:
        __import__(lib)
        result[lib] = True
    except ImportError:
        result[lib] = False

# Blender installs the manifest's wheels into the user extensions' private site-packages.
site = os.path.join(bpy.utils.user_resource('EXTENSIONS'), ".local", "lib",
                    "python%d.%d" % sys.version_info[:2], "site-packages")
result["installed_wheels"] = sorted(os.listdir(site)) if os.path.isdir(site) else []

# The README's way to reach the core inside an installed extension (warm_up not run: a minute).
import importlib
package = next(m.__name__ for m in addon_utils.modules() if m.__name__.endswith(".scanreel"))
result["warmup_module"] = importlib.import_module(package + ".addon.core.warmup").__name__
result["warm_up_callable"] = callable(importlib.import_module(package + ".addon.core.warmup").warm_up)
# Preferences under the extension's name; caches in its user folder, not in the extension folder.
prefs = bpy.context.preferences.addons[module_name].preferences
result["prefs"] = [prefs.render_device, prefs.threads, prefs.cache_folder]
result["numba_cache"] = os.environ.get("NUMBA_CACHE_DIR")
result["extension_dir"] = os.path.dirname(sys.modules[module_name].__file__)
result["user_dir"] = bpy.utils.extension_path_user(module_name, create=False)

addon_utils.disable(module_name, default_set=True)
leftovers = [name for name in dir(bpy.types) if "scanreel" in name.lower()]
result["leftover_classes"] = leftovers
result["scene_property_left"] = hasattr(bpy.types.Scene, "scanreel")
print("EXTENSION_CHECK " + json.dumps(result))
