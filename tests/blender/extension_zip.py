"""Building the Linux extension zip and checking an installed copy in a fresh bpy process: the
steps test_extension.py and test_extension_seed.py share."""

import json
import os
import subprocess
import sys

from conftest import ROOT

#: the three-point PTS file the installed extension imports
TINY_PTS = "3\n0 0 0 0.5 10 20 30\n1 0 0 0.5 40 50 60\n0 1 0 0.5 70 80 90\n"


def build_linux_zip(out):
    """The Linux zip as `make extension` builds it (.ci/blender_ext.py --split-platforms, no
    bpy, no kernel seed) in the folder ``out``; returns its path."""
    build = subprocess.run([sys.executable, str(ROOT / ".ci" / "blender_ext.py"), "build",
                            "--split-platforms", "--source-dir", str(ROOT), "--output-dir",
                            str(out)], capture_output=True, text=True)
    assert build.returncode == 0, build.stdout + build.stderr
    zips = list(out.glob("scanreel-*-linux_x64.zip"))
    assert len(zips) == 1, build.stdout
    return zips[0]


def run_installed_check(script, zip_path, tmp_path, tag, env=None):
    """Run ``tests/blender/<script> <zip> <tiny.pts>`` in a fresh Python with the real bpy and
    ``BLENDER_USER_RESOURCES`` in ``tmp_path`` (the installed copy never meets the development
    copy the rest of the suite registers); returns the JSON after its ``tag`` line. ``env``:
    the environment (default: this process's). Exit status 0 is part of the check: a class
    left registered makes bpy 4.2 segfault (rc 139) at exit."""
    pts = tmp_path / "tiny.pts"
    pts.write_text(TINY_PTS)
    env = dict(os.environ if env is None else env,
               BLENDER_USER_RESOURCES=str(tmp_path / "blender_user"))
    proc = subprocess.run([sys.executable, str(ROOT / "tests" / "blender" / script),
                           str(zip_path), str(pts)], capture_output=True, text=True, env=env,
                          cwd=tmp_path, timeout=600)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    line = next(ln for ln in proc.stdout.splitlines() if ln.startswith(tag + " "))
    return json.loads(line.split(" ", 1)[1])
