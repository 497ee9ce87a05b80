"""Layers only look down (../shared/STYLE.md): ``addon/blender`` -> ``addon/kernels.py`` ->
``addon/formats`` -> ``addon/core``. A static check over the source files (ast, no import), so
a function-local import that only runs in one code path is caught too."""

import ast
from pathlib import Path

import pytest

from conftest import BLOCKED_MODULES, ROOT

ADDON = ROOT / "addon"
BLENDER_MODULES = BLOCKED_MODULES + ("addon_utils",)


def _imports(path):
    """``[(line, absolute dotted name)]`` of every import in the file at ``path`` (relative
    imports resolved against its package, ``from X import name`` counted as ``X.name``)."""
    package = path.relative_to(ROOT).with_suffix("").parts[:-1]
    found = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = ".".join(package[:len(package) - node.level + 1]
                                + ((node.module,) if node.module else ()))
            else:
                base = node.module
            found += [(node.lineno, f"{base}.{alias.name}") for alias in node.names]
    return found


def _violations(files, forbidden):
    bad = []
    for path in files:
        for line, name in _imports(path):
            if any(name == f or name.startswith(f + ".") for f in forbidden):
                bad.append(f"{path.relative_to(ROOT)}:{line} imports {name}")
    return bad


def _sources(*parts):
    return sorted(p for p in ADDON.joinpath(*parts).rglob("*.py") if "__pycache__" not in p.parts)


def test_core_imports_neither_formats_nor_blender():
    files = _sources("core")
    assert len(files) > 20
    assert _violations(files, ("addon.formats", "addon.blender", "addon.kernels")
                       + BLENDER_MODULES) == []


def test_formats_and_kernels_import_no_blender():
    files = _sources("formats") + [ADDON / "kernels.py"]
    assert len(files) > 10
    assert _violations(files, ("addon.blender",) + BLENDER_MODULES) == []
    assert _violations(_sources("formats"), ("addon.kernels",)) == []


@pytest.mark.parametrize("source, expected", [
    ("from ..formats import read\n", "addon.formats.read"),
    ("def f():\n    from ..blender import ops\n", "addon.blender.ops"),
    ("import bpy.types\n", "bpy.types"),
    ("from . import kernel_cache\n", "addon.core.kernel_cache"),
])
def test_the_check_resolves_relative_and_function_local_imports(tmp_path, source, expected,
                                                                 monkeypatch):
    """The check itself: a file at addon/core/x.py with ``source`` is seen importing
    ``expected`` (so a broken resolver cannot pass the tests above by finding nothing)."""
    import sys
    module = sys.modules[__name__]
    monkeypatch.setattr(module, "ROOT", tmp_path)
    path = tmp_path / "addon" / "core" / "x.py"
    path.parent.mkdir(parents=True)
    path.write_text(source)
    assert [name for _, name in _imports(path)] == [expected]
