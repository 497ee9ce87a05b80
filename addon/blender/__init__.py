"""Blender layer of ScanReel: the only package that imports bpy.

Each module lists its classes in a ``classes`` tuple and may define ``register_hooks()`` /
``unregister_hooks()`` for menus and handlers. Order matters: the parent panel comes before
the sub-panels of the feature modules, and every feature's PropertyGroup is registered before
``properties.ScanSettings``, which points at them.
"""

import bpy

from . import preferences, panels, ops_import, ops_register, ops_mesh, ops_simplify, ops_film, properties

MODULES = (preferences, panels, ops_import, ops_register, ops_mesh, ops_simplify, ops_film, properties)


def register():
    for module in MODULES:
        for cls in module.classes:
            bpy.utils.register_class(cls)
        if hasattr(module, "register_hooks"):
            module.register_hooks()


def unregister():
    for module in reversed(MODULES):
        if hasattr(module, "unregister_hooks"):
            module.unregister_hooks()
        for cls in reversed(module.classes):
            if getattr(cls, "is_registered", False):
                bpy.utils.unregister_class(cls)
