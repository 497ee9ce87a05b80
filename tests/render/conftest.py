"""Fixtures for the render tests: a tiny coloured room (PLY mesh and point .blend) and camera paths.

Everything is generated into ``tmp_path``; frames are rendered by ``render/movie.py`` run as a
subprocess, exactly as users run it.
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
MOVIE = ROOT / "render" / "movie.py"
TINY = ["--resolution", "48x27", "--samples", "4", "--engine", "CYCLES", "--no-denoise",
        "--sun-strength", "0"]


def room_geometry(n=24):
    """A 6 x 4 x 3 m room (floor, four walls, ceiling) plus a box, as a coloured triangle mesh.

    Returns positions (v, 3) float64, triangles (m, 3) int64 (facing into the room), colours (v, 3) uint8.
    """
    u = np.linspace(0, 1, n)
    uu, vv = np.meshgrid(u, u, indexing="ij")
    quads = []
    for i in range(n - 1):
        for j in range(n - 1):
            a = i * n + j
            quads.append((a, a + n, a + n + 1, a + 1))
    quads = np.array(quads)
    grid_tris = np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]])
    sheets = [  # origin, edge u, edge v  (u x v points into the room)
        ((0, 0, 0), (6, 0, 0), (0, 4, 0)),      # floor
        ((0, 0, 3), (0, 4, 0), (6, 0, 0)),      # ceiling
        ((0, 0, 0), (0, 0, 3), (6, 0, 0)),      # wall y=0
        ((0, 4, 0), (6, 0, 0), (0, 0, 3)),      # wall y=4
        ((0, 0, 0), (0, 4, 0), (0, 0, 3)),      # wall x=0
        ((6, 0, 0), (0, 0, 3), (0, 4, 0)),      # wall x=6
        ((2.5, 1.5, 0.8), (1, 0, 0), (0, 1, 0)),  # a table top, seen from above
    ]
    pos, tris, cols = [], [], []
    rng = np.random.default_rng(1)
    base = 0
    for k, (o, eu, ev) in enumerate(sheets):
        p = np.asarray(o, float) + uu.reshape(-1, 1) * np.asarray(eu, float) + vv.reshape(-1, 1) * np.asarray(ev, float)
        checker = ((uu * 6).astype(int) + (vv * 6).astype(int)) % 2
        hue = rng.integers(60, 230, 3)
        c = np.where(checker.reshape(-1, 1) == 1, hue, 255 - hue // 2).astype(np.uint8)
        pos.append(p)
        cols.append(c)
        tris.append(grid_tris + base)
        base += len(p)
    return np.concatenate(pos), np.concatenate(tris), np.concatenate(cols)


def write_ply(path, positions, triangles, colors):
    lines = ["ply", "format ascii 1.0", f"element vertex {len(positions)}",
             "property float x", "property float y", "property float z",
             "property uchar red", "property uchar green", "property uchar blue",
             f"element face {len(triangles)}", "property list uchar int vertex_indices", "end_header"]
    rows = [f"{p[0]:.5f} {p[1]:.5f} {p[2]:.5f} {c[0]} {c[1]} {c[2]}" for p, c in zip(positions, colors)]
    faces = [f"3 {t[0]} {t[1]} {t[2]}" for t in triangles]
    Path(path).write_text("\n".join(lines + rows + faces) + "\n")


def write_path(path, n_frames=3, offset=(0.0, 0.0, 0.0), **extra):
    """A 2-key path through the room; ``offset`` shifts it into a scan's common frame."""
    o = np.asarray(offset, float)
    doc = {"scanreel_camera_path": 1, "name": "test", "fps": 24, "frame_start": 1,
           "frame_end": n_frames, "interpolation": "CATMULL_ROM",
           "keyframes": [
               {"frame": 1, "location": (o + [0.8, 0.6, 1.6]).tolist(),
                "look_at": (o + [4.5, 3.0, 1.0]).tolist(), "lens": 20},
               {"frame": n_frames, "location": (o + [2.5, 0.5, 1.8]).tolist(),
                "look_at": (o + [5.5, 3.5, 0.8]).tolist(), "lens": 24},
           ]}
    doc.update(extra)
    Path(path).write_text(json.dumps(doc, indent=2))
    return path


@pytest.fixture(scope="session")
def room_ply(tmp_path_factory):
    path = tmp_path_factory.mktemp("room") / "room.ply"
    write_ply(path, *room_geometry())
    return path


POINTS_OFFSET = (1000.0, 2000.0, 0.0)

BLEND_SCRIPT = """
import sys, numpy as np
sys.path.insert(0, sys.argv[1])
import bpy
from addon.blender.mesh_bridge import new_mesh, new_object
data = np.load(sys.argv[2])
bpy.ops.wm.read_factory_settings(use_empty=True)
mesh = new_mesh("room points", data["positions"], None,
                {"Col": data["colors"], "intensity": data["intensity"]})
obj = new_object("room points", mesh)
obj["scanreel_offset"] = [float(v) for v in data["offset"]]
bpy.ops.wm.save_as_mainfile(filepath=sys.argv[3])
"""


@pytest.fixture(scope="session")
def blend_points(tmp_path_factory):
    """A .blend with one vertex-only scan object (colour, intensity) of the room, recentred by
    :data:`POINTS_OFFSET` as the importer would (so paths use ``write_path(offset=POINTS_OFFSET)``)."""
    folder = tmp_path_factory.mktemp("blend")
    pos, _, cols = room_geometry(n=70)
    rng = np.random.default_rng(0)
    np.savez(folder / "pts.npz", positions=pos + rng.normal(0, 0.004, pos.shape), colors=cols,
             intensity=rng.uniform(0.2, 0.9, len(pos)).astype(np.float32), offset=np.array(POINTS_OFFSET))
    blend = folder / "points.blend"
    r = subprocess.run([sys.executable, "-c", BLEND_SCRIPT, str(ROOT), str(folder / "pts.npz"), str(blend)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and blend.is_file(), r.stderr[-2000:]
    return blend


def run_movie(args, timeout=180, via_dashdash=False, env=None):
    cmd = [sys.executable, str(MOVIE)] + (["--"] if via_dashdash else []) + [str(a) for a in args]
    full_env = dict(os.environ, **(env or {}))
    return subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=timeout, env=full_env)


def image_pixels(paths):
    """The decoded RGBA pixels of image files, one flat float32 array each (Blender decodes them:
    bpy is imported here, so a benchmark can time its renders before loading it)."""
    import bpy

    out = []
    for p in paths:
        img = bpy.data.images.load(str(p))
        buf = np.empty(len(img.pixels), np.float32)
        img.pixels.foreach_get(buf)
        bpy.data.images.remove(img)
        out.append(buf)
    return out
