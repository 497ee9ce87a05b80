import re
import tomllib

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
