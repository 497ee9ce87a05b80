"""The core and the readers must load without Blender."""

import importlib
import pkgutil
import subprocess
import sys

import pytest

from conftest import ROOT


@pytest.mark.smoke
def test_core_and_formats_import_with_bpy_blocked():
    code = (
        "import sys, pkgutil, importlib\n"
        "for m in ('bpy', 'bmesh', 'mathutils', 'gpu', 'bpy_extras'): sys.modules[m] = None\n"
        "import addon, addon.core, addon.formats, addon.kernels\n"
        "for pkg in (addon.core, addon.formats):\n"
        "    for info in pkgutil.walk_packages(pkg.__path__, pkg.__name__ + '.'):\n"
        "        importlib.import_module(info.name)\n"
        "print('ok')\n"
    )
    result = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip().endswith("ok")


def test_this_run_blocks_bpy_when_asked(request):
    if not request.config.getoption("--no-bpy"):
        pytest.skip("only meaningful under --no-bpy (as make test runs the core suite)")
    with pytest.raises(ImportError):
        importlib.import_module("bpy")
    import addon.core  # noqa: F401  (still loads)
    assert [m.name for m in pkgutil.iter_modules(__import__("addon.core").core.__path__)]
