import importlib.util
import re
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import pytest

from conftest import ROOT

import addon


def load_manifest():
    with open(ROOT / "blender_manifest.toml", "rb") as f:
        return tomllib.load(f)


@pytest.mark.smoke
def test_manifest_required_keys():
    m = load_manifest()
    for key in ("schema_version", "id", "version", "name", "tagline", "maintainer", "type",
                "blender_version_min", "license"):
        assert key in m, key
    assert m["schema_version"] == "1.0.0"
    assert m["id"] == "scanreel" and m["name"] == "ScanReel" and m["type"] == "add-on"
    assert m["blender_version_min"] == "4.2.0"
    assert m["license"] == ["SPDX:GPL-3.0-or-later"]
    assert m["permissions"]["files"]
    assert len(m["tagline"]) <= 64 and not m["tagline"].endswith(".")


def test_manifest_version_matches_addon():
    assert load_manifest()["version"] == addon.__version__


def test_manifest_wheels_match_pins():
    """Every pinned runtime library ships as a wheel, and every wheel is pinned."""
    pins = {}
    for line in (ROOT / "requirements-wheels.txt").read_text().splitlines():
        line = line.split("#")[0].strip()
        if line:
            name, version = line.split("==")
            pins[name.lower().replace("-", "_")] = version
    shipped = {}
    for wheel in load_manifest()["wheels"]:
        m = re.match(r"\./wheels/([A-Za-z0-9_.]+?)-([0-9][^-]*)-", wheel)
        assert m, wheel
        shipped[m.group(1).lower()] = m.group(2)
    assert shipped == pins


def test_build_excludes_tests_and_dotfiles():
    excl = load_manifest()["build"]["paths_exclude_pattern"]
    for pattern in ("/tests/", ".*", "__pycache__/", "/Makefile"):
        assert pattern in excl


# --- platforms: every zip Blender's tool builds holds exactly the wheels its platform needs ---------

BLENDER_EXT = ROOT / ".ci" / "blender_ext.py"
# Blender releases whose Python is 3.11 (the cp311 wheels): 4.2 LTS to 5.0. Blender 5.1 moved to
# Python 3.13, so it must refuse this build (blender_version_max is the first version refused).
BLENDER_PYTHON_311 = ((4, 2, 0), (5, 1, 0))


def blender_tool():
    """Blender's own extension tool (.ci/blender_ext.py, stdlib only) as a module."""
    spec = importlib.util.spec_from_file_location("blender_ext_for_tests", BLENDER_EXT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def wheel_names():
    return [w.rsplit("/", 1)[1] for w in load_manifest()["wheels"]]


def pins():
    out = {}
    for line in (ROOT / "requirements-wheels.txt").read_text().splitlines():
        line = line.split("#")[0].strip()
        if line:
            name, version = line.split("==")
            out[re.sub(r"[-_.]+", "_", name).lower()] = version
    return out


def wheels_for(tool, platform):
    return [w for w in wheel_names()
            if tool.blender_platform_compatible_with_wheel_platform_from_filepath(platform, w)]


@pytest.mark.smoke
def test_platforms_are_the_ones_the_wheels_exist_for():
    """Linux, Windows and Apple-silicon macOS; not Intel Macs (numba 0.68.1, llvmlite 0.50.0 and
    pye57 0.4.19 publish no x86_64 macOS wheels), and the README says so."""
    m = load_manifest()
    assert m["platforms"] == ["linux-x64", "macos-arm64", "windows-x64"]
    readme = (ROOT / "README.md").read_text()
    assert "Intel Mac" in readme and "not supported" in readme
    for platform in m["platforms"]:       # the zip the README tells each platform to install
        assert f"scanreel-{m['version']}-{platform.replace('-', '_')}.zip" in readme


@pytest.mark.smoke
def test_blender_versions_match_the_wheels_python():
    """Every binary wheel is cp311; the manifest's Blender range is exactly the cp311 Blenders, so a
    Blender on another Python refuses the package instead of installing wheels it cannot load."""
    tool = blender_tool()
    m = load_manifest()
    lo, hi = BLENDER_PYTHON_311
    assert tool.blender_version_parse_any_or_error(m["blender_version_min"]) == lo
    assert tool.blender_version_parse_any_or_error(m["blender_version_max"]) == hi
    for wheel in wheel_names():
        versions = tool.python_versions_from_wheel(wheel)
        assert not isinstance(versions, str), (wheel, versions)
        assert (3, 11) in versions or (3,) in versions, (wheel, versions)
        python_tag, abi_tag = wheel[:-4].split("-")[-3:-1]
        assert python_tag in ("cp311", "py3") and abi_tag in ("cp311", "none"), wheel


@pytest.mark.smoke
def test_every_platform_gets_each_pin_exactly_once():
    """Blender's own wheel-to-platform rule (from its build tool) gives each declared platform one
    wheel of every pinned library, and no wheel serves no declared platform."""
    tool = blender_tool()
    m = load_manifest()
    for platform in m["platforms"]:
        dists = sorted(re.sub(r"[-_.]+", "_", w.split("-")[0]).lower()
                       for w in wheels_for(tool, platform))
        assert dists == sorted(pins()), (platform, dists)
    for wheel in wheel_names():
        assert any(tool.blender_platform_compatible_with_wheel_platform_from_filepath(p, wheel)
                   for p in m["platforms"]), wheel


def test_vendored_blender_ext_is_blenders_own():
    """.ci/blender_ext.py is byte for byte the tool bundled with the pinned bpy (5.0.x), so zips
    built without bpy are the ones Blender's tool builds."""
    bpy = pytest.importorskip("bpy")
    if bpy.app.version[:2] != (5, 0):
        pytest.skip("the vendored copy is bpy 5.0's")
    bundled = Path(bpy.utils.system_resource('SCRIPTS'), "addons_core", "bl_pkg", "cli",
                   "blender_ext.py")
    assert bundled.read_bytes() == BLENDER_EXT.read_bytes()


@pytest.fixture(scope="module")
def split_zips(tmp_path_factory):
    """{platform: zip path} from ``blender_ext.py build --split-platforms`` (what `make extension`
    runs), each zip validated by the same tool."""
    missing = [w for w in wheel_names() if not (ROOT / "wheels" / w).is_file()]
    if missing:
        pytest.fail(f"wheels missing ({missing[0]} ...): run `make wheels` first")
    out = tmp_path_factory.mktemp("dist")
    run = [sys.executable, str(BLENDER_EXT)]
    proc = subprocess.run(run + ["validate", str(ROOT)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    proc = subprocess.run(run + ["build", "--split-platforms", "--source-dir", str(ROOT),
                                 "--output-dir", str(out)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    version = load_manifest()["version"]
    zips = {p: out / f"scanreel-{version}-{p.replace('-', '_')}.zip"
            for p in load_manifest()["platforms"]}
    assert sorted(out.glob("*.zip")) == sorted(zips.values()), proc.stdout
    for path in zips.values():
        proc = subprocess.run(run + ["validate", str(path)], capture_output=True, text=True)
        assert proc.returncode == 0, proc.stdout + proc.stderr
    return zips


@pytest.mark.slow
def test_each_zip_holds_its_platforms_wheels_and_manifest(split_zips):
    tool = blender_tool()
    for platform, path in split_zips.items():
        with zipfile.ZipFile(path) as z:
            names = z.namelist()
            inner = tomllib.loads(z.read("blender_manifest.toml").decode())
        generated = inner["build"]["generated"]
        assert generated["platforms"] == [platform]
        expected = sorted("./wheels/" + w for w in wheels_for(tool, platform))
        assert sorted(generated["wheels"]) == expected
        shipped = sorted("./" + n for n in names if n.startswith("wheels/"))
        assert shipped == expected, (platform, shipped)
        # The zip's own (generated) manifest passes Blender's validation for that platform.
        manifest = tool.pkg_manifest_from_zipfile_and_validate_all_errors(
            zipfile.ZipFile(path), "", strict=True)
        assert not isinstance(manifest, list), manifest
        assert manifest.blender_version_max == load_manifest()["blender_version_max"]
        for required in ("__init__.py", "addon/blender/__init__.py", "addon/core/scanset.py",
                         "render/movie.py"):
            assert required in names, (platform, required)
        assert not [n for n in names if n.startswith(("tests/", ".ci/", ".git", "dist/", ".venv"))
                    or "__pycache__" in n], platform
