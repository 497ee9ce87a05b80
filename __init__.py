"""ScanReel extension root: Blender needs an __init__.py beside blender_manifest.toml; the code lives in addon/."""


def register():
    from .addon import register as _register
    _register()


def unregister():
    from .addon import unregister as _unregister
    _unregister()
