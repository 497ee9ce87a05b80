"""Add-on preferences (*Edit > Preferences > Add-ons > ScanReel*) and the folder ScanReel caches in.

* **Cache Folder**: numba's compiled kernels (and whatever else a caller caches through
  :func:`cache_dir`). Empty means the extension's user
  folder, ``bpy.utils.extension_path_user(<package>, path="cache")``, which Blender keeps outside
  the extension's own (read-only, replaced on every update) folder; a development checkout that is
  not installed as an extension uses :func:`addon.formats.demo_scan.user_cache_dir`.
* **Render Device**: the Cycles device films render on unless a film's own *Device* setting was
  changed (Automatic: the GPU set in *Preferences > System*, else any GPU Cycles finds, else the
  CPU).
* **Threads**: render threads; 0 lets Blender use every core.

numba writes its cache next to the compiled module unless ``NUMBA_CACHE_DIR`` says otherwise;
inside an installed extension that would be the extension's folder, so :func:`register` points
``NUMBA_CACHE_DIR`` at the cache folder (unless the user set it already), then seeds it from the
kernels the extension ships (:func:`seed_numba_cache`).
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import bpy
from bpy.props import EnumProperty, IntProperty, StringProperty

#: The add-on's module name: ``bl_ext.<repo>.scanreel`` when installed as an extension, ``addon``
#: (the package itself) when a checkout registers it directly; preferences are keyed by it.
ROOT_PACKAGE = __package__.rpartition(".addon")[0] if ".addon" in __package__ else __package__.split(".")[0]

from .ops_film import DEVICE_ITEMS     # the film's own Device choice, whose default this is


class SCANREEL_AP_preferences(bpy.types.AddonPreferences):
    bl_idname = ROOT_PACKAGE

    cache_folder: StringProperty(
        name="Cache Folder", subtype='DIR_PATH', default="",
        description="Folder for the compiled simplifier kernels; empty uses the extension's user "
                    "folder, which survives updates (takes effect when the add-on is next enabled)")
    render_device: EnumProperty(
        name="Render Device", items=DEVICE_ITEMS, default='AUTO',
        description="Cycles device films render on unless a film's own Device setting is changed")
    threads: IntProperty(
        name="Threads", default=0, min=0, max=1024,
        description="Render threads for films; 0 uses every core")

    def draw(self, context):
        layout = self.layout
        layout.use_property_split = True
        layout.use_property_decorate = False
        layout.prop(self, "cache_folder")
        layout.prop(self, "render_device")
        layout.prop(self, "threads")
        col = layout.column()
        col.active = False
        col.label(text=bpy.app.translations.pgettext_iface("In use: {:s}").format(str(cache_dir())),
                  translate=False)


def preferences():
    """This add-on's preferences, or None when it is not enabled under :data:`ROOT_PACKAGE`."""
    addon = bpy.context.preferences.addons.get(ROOT_PACKAGE)
    return addon.preferences if addon is not None else None


def cache_dir(create: bool = True) -> Path:
    """The folder ScanReel caches in (see the module docstring), created if ``create``."""
    prefs = preferences()
    if prefs is not None and prefs.cache_folder:
        folder = Path(bpy.path.abspath(prefs.cache_folder))
    else:
        try:
            folder = Path(bpy.utils.extension_path_user(ROOT_PACKAGE, path="cache", create=create))
        except (ValueError, AttributeError):   # not an extension (a checkout), or Blender < 4.2
            from ..formats.demo_scan import user_cache_dir
            folder = user_cache_dir()
    if create:
        folder.mkdir(parents=True, exist_ok=True)
    return folder


def render_device() -> str:
    prefs = preferences()
    return prefs.render_device if prefs is not None else 'AUTO'


def render_threads() -> int:
    prefs = preferences()
    return int(prefs.threads) if prefs is not None else 0


def point_numba_cache_here() -> None:
    """Send numba's kernel cache to ``cache_dir()/numba`` unless the user chose a place."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        return
    try:
        folder = cache_dir() / "numba"
    except OSError:
        return                        # an unwritable cache folder: numba keeps its default
    os.environ["NUMBA_CACHE_DIR"] = str(folder)
    if "numba" in sys.modules:        # already imported (another add-on): re-read the setting
        sys.modules["numba"].config.reload_config()


classes = (SCANREEL_AP_preferences,)


def seed_numba_cache() -> None:
    """Fill numba's cache from the kernels shipped in the extension (``kernel_seed/``, built by
    ``make extension`` for Linux), once per installed version, so the first import, mesh and
    simplification load their kernels instead of compiling them for minutes
    (:func:`..kernels.use_shipped_seed`; its report is ``core.kernel_cache.LAST_SEED``).
    Without a seed (other platforms) or with one that does not fit, the kernels compile on
    first use as before; the Simplify button does that in a background thread."""
    folder = os.environ.get("NUMBA_CACHE_DIR")
    if not folder:
        return
    from .. import kernels
    kernels.use_shipped_seed(folder, package=ROOT_PACKAGE)


def register_hooks():
    # Only where ScanReel is an installed extension: a checkout keeps numba's default cache.
    if ROOT_PACKAGE.startswith("bl_ext."):
        point_numba_cache_here()
        seed_numba_cache()
