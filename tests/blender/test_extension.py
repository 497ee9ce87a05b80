"""Build the Linux zip as `make extension` does (Blender's own tool, --split-platforms), install
it into a temporary user repository, enable it as bl_ext.user_default.scanreel, run an operator
from the installed copy, disable it."""

import os
import subprocess
import sys
import zipfile

import pytest

from conftest import ROOT
from tests.blender.extension_zip import build_linux_zip, run_installed_check

pytestmark = [pytest.mark.slow, pytest.mark.smoke]


@pytest.fixture(scope="module")
def blender_ext_cli():
    """The extension tool bundled with the running bpy (4.2's or 5.0's)."""
    bpy = pytest.importorskip("bpy")
    cli = os.path.join(bpy.utils.system_resource('SCRIPTS'), "addons_core", "bl_pkg", "cli",
                       "blender_ext.py")
    assert os.path.isfile(cli), cli
    return cli


@pytest.fixture(scope="module")
def built_zip(blender_ext_cli, tmp_path_factory):
    """The Linux zip as `make extension` builds it (.ci/blender_ext.py --split-platforms, no bpy),
    validated also by the running Blender's own tool."""
    missing = [w for w in _manifest_wheels() if not (ROOT / w).is_file()]
    if missing:
        pytest.fail(f"wheels missing ({missing[0]} ...): run `make wheels` first")
    zip_path = build_linux_zip(tmp_path_factory.mktemp("dist"))
    check = subprocess.run([sys.executable, blender_ext_cli, "validate", str(zip_path)],
                           capture_output=True, text=True)
    assert check.returncode == 0, check.stdout + check.stderr
    return zip_path


def _linux_wheels():
    return [w for w in _manifest_wheels() if "-py3-none-any" in w or "manylinux" in w]


def _manifest_wheels():
    import tomllib
    with open(ROOT / "blender_manifest.toml", "rb") as f:
        return [w.lstrip("./") for w in tomllib.load(f)["wheels"]]


def test_zip_holds_the_addon_and_wheels_but_not_tests(built_zip):
    names = zipfile.ZipFile(built_zip).namelist()
    assert "blender_manifest.toml" in names and "__init__.py" in names
    assert "addon/blender/__init__.py" in names and "addon/core/scanset.py" in names
    # the core's sub-packages go whole (the tiled job is one)
    assert {"addon/core/tiles/__init__.py", "addon/core/tiles/seams.py", "addon/core/simplify/__init__.py"} <= set(names)
    assert "render/movie.py" in names
    for wheel in _linux_wheels():
        assert wheel in names
    assert not [n for n in names if n.endswith((
        "win_amd64.whl", "arm64.whl"))], "other platforms' wheels in the Linux zip"
    assert not [n for n in names if n.startswith(("tests/", ".ci/", ".git")) or "__pycache__" in n
                or n.startswith(".venv")]


def test_installed_extension_registers_runs_and_unregisters(built_zip, tmp_path):
    result = run_installed_check("extension_check.py", built_zip, tmp_path, "EXTENSION_CHECK")
    assert result["enabled"], result
    assert result["op_module"].startswith("bl_ext.user_default.scanreel"), result
    assert str(tmp_path / "blender_user") in result["module_file"], result
    assert result["import_result"] == ["FINISHED"], result
    assert result["n_vertices"] == 3, result
    installed = " ".join(result["installed_wheels"]).lower()
    for lib in ("numba", "llvmlite", "laspy", "lazrs", "pye57", "openexr"):
        assert lib in installed, result["installed_wheels"]
    assert all(result[lib] for lib in ("numba", "laspy", "pye57", "OpenEXR")), result
    assert result["leftover_classes"] == [], result
    assert result["warmup_module"] == "bl_ext.user_default.scanreel.addon.core.warmup", result
    assert result["warm_up_callable"] and result["prefs"] == ["AUTO", 0, ""], result
    # numba's cache sits in the extension's user folder, outside the (replaceable) extension.
    assert result["numba_cache"].startswith(result["user_dir"]), result
    assert not result["numba_cache"].startswith(result["extension_dir"]), result
    assert result["scene_property_left"] is False, result
