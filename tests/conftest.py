"""Shared pytest fixtures.

* ``--no-bpy`` blocks bpy, bmesh, mathutils and gpu for the whole run: ``make test`` runs the
  core and format suites that way to prove they need no Blender.
* Blender tests get the real bpy module (never a mock) through ``blender`` / ``clean_scene``;
  ``BLENDER_USER_RESOURCES`` points at a temporary folder so no test touches a user's config.
"""

import os
import sys
import tempfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SHARED_DATA = Path(os.environ.get("SCANREEL_SHARED_DATA", ROOT.parent / "shared" / "data"))
BLOCKED_MODULES = ("bpy", "bmesh", "mathutils", "gpu", "bpy_extras")

# Must be set before bpy is first imported anywhere in this process.
os.environ.setdefault("BLENDER_USER_RESOURCES", tempfile.mkdtemp(prefix="scanreel-blender-user-"))


def pytest_addoption(parser):
    parser.addoption("--no-bpy", action="store_true",
                     help="make 'import bpy' (and bmesh, mathutils, gpu) fail for the whole run")


def pytest_configure(config):
    if config.getoption("--no-bpy"):
        for name in BLOCKED_MODULES:
            sys.modules[name] = None


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """The read-only real scans in ../shared/data (see each folder's SOURCE.md)."""
    if not SHARED_DATA.is_dir():
        pytest.fail(f"real test data not found at {SHARED_DATA}; set SCANREEL_SHARED_DATA")
    return SHARED_DATA


@pytest.fixture(scope="session")
def blender():
    """The bpy module with the ScanReel add-on registered for the whole session."""
    bpy = pytest.importorskip("bpy")
    import addon

    addon.register()
    yield bpy
    # bpy 4.2 segfaults at interpreter exit while UI classes are still registered.
    addon.unregister()


@pytest.fixture
def clean_scene(blender):
    """An empty factory scene (registrations survive the reset)."""
    blender.ops.wm.read_factory_settings(use_empty=True)
    yield blender
