"""ScanReel add-on package.

``addon.core`` and ``addon.formats`` are pure numpy and load without Blender; only
``addon.blender`` imports bpy, and only once ``register()`` is called.
"""

__version__ = "0.1.0"


def register():
    from . import blender
    blender.register()


def unregister():
    from . import blender
    blender.unregister()
