"""Build the Linux zip as `make extension` does (Blender's own tool, --split-platforms), install
it into a temporary user repository, enable it as bl_ext.user_default.scanreel, run an operator
from the installed copy, disable it."""

import json
import os
import subprocess
import sys
import zipfile

import pytest

from conftest import ROOT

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
    out = tmp_path_factory.mktemp("dist")
    build = subprocess.run([sys.executable, str(ROOT / ".ci" / "blender_ext.py"), "build",
                            "--split-platforms", "--source-dir", str(ROOT), "--output-dir",
                            str(out)], capture_output=True, text=True)
    assert build.returncode == 0, build.stdout + build.stderr
    zips = list(out.glob("scanreel-*-linux_x64.zip"))
    assert len(zips) == 1, build.stdout
    check = subprocess.run([sys.executable, blender_ext_cli, "validate", str(zips[0])],
                           capture_output=True, text=True)
    assert check.returncode == 0, check.stdout + check.stderr
    return zips[0]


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
    assert "render/movie.py" in names
    for wheel in _linux_wheels():
        assert wheel in names
    assert not [n for n in names if n.endswith((
        "win_amd64.whl", "arm64.whl"))], "other platforms' wheels in the Linux zip"
    assert not [n for n in names if n.startswith(("tests/", ".ci/", ".git")) or "__pycache__" in n
                or n.startswith(".venv")]


def test_installed_extension_registers_runs_and_unregisters(built_zip, tmp_path):
    pts = tmp_path / "tiny.pts"
    pts.write_text("3\n0 0 0 0.5 10 20 30\n1 0 0 0.5 40 50 60\n0 1 0 0.5 70 80 90\n")
    env = dict(os.environ, BLENDER_USER_RESOURCES=str(tmp_path / "blender_user"))
    proc = subprocess.run([sys.executable, str(ROOT / "tests" / "blender" / "extension_check.py"),
                           str(built_zip), str(pts)], capture_output=True, text=True, env=env,
                          cwd=tmp_path, timeout=600)
    # A class left registered makes bpy 4.2 segfault (rc 139) at exit, so rc 0 is part of the check.
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    line = next(ln for ln in proc.stdout.splitlines() if ln.startswith("EXTENSION_CHECK "))
    result = json.loads(line.split(" ", 1)[1])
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
