"""Fuzz suite: every reader and the camera-path parser on mutated real files.

Each example takes a small real file (cut from ``shared/data`` or from ``camera_paths/``),
applies one to four mutations (truncation, bit flips, overwritten or deleted bytes, a header
count made to lie, two fields swapped) and reads it in :class:`tests.hostile.Sandbox`: a forked
child whose address space may grow by at most 400 MB. The reader must return a result or raise a
``ValueError`` subclass whose message names the file, within :data:`TIME_BOUND` seconds, with
peak resident memory under :data:`MEMORY_BOUND_MB` above the worker's.

CI runs a fixed budget of examples per reader (the whole suite takes tens of seconds). A longer
run is one environment variable::

    SCANREEL_FUZZ_EXAMPLES=2000 .venv/bin/python -m pytest -q --no-bpy tests/formats/test_fuzz_readers.py

(Hypothesis keeps failing examples in ``.hypothesis/`` and replays them first on the next run.)
"""

import os
import re
import struct
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.hostile import Sandbox

EXAMPLES = int(os.environ.get("SCANREEL_FUZZ_EXAMPLES", "20"))
TIME_BOUND = 10.0
MEMORY_BOUND_MB = 200.0
ROOT = Path(__file__).resolve().parents[2]

LYING = [0, 1, 2, 3, 7, 255, 65535, 2 ** 31 - 1, 2 ** 31, 2 ** 32 - 1, 10 ** 9, 10 ** 12, 10 ** 19, -1, -7]


def _lines(path, n):
    with open(path, "rb") as f:
        return b"".join(f.readline() for _ in range(n))


def _make_seeds(shared, folder):
    """{name: (path, kind)} of small real files, one per reader (plus the camera-path parser)."""
    from addon.formats import read
    from addon.formats.ply import write_ply

    seeds = {}
    pts = shared / "pump-ptx-pts-derived" / "pump_stride2.pts"
    body = _lines(pts, 121).split(b"\n", 1)[1]
    (folder / "seed.pts").write_bytes(b"120\n" + body)
    seeds["pts"] = folder / "seed.pts"
    seeds["ptx"] = shared / "ptx-libptx" / "points.ptx"
    seeds["e57"] = shared / "e57-pump" / "pumpAVisualReferenceImage.e57"
    seeds["ply_ascii"] = shared / "stanford-bunny-mesh" / "bun_zipper_res4.ply"
    small = read(seeds["ply_ascii"])
    small.triangles = None                  # the points only: a vertex-element binary PLY
    keep = np.zeros(small.n_points, bool)
    keep[::4] = True
    write_ply(folder / "seed_binary.ply", small.subset(keep))
    seeds["ply_binary"] = folder / "seed_binary.ply"
    seeds["las"] = shared / "las-autzen" / "1.2-with-color.las"
    seeds["laz"] = shared / "las-autzen" / "autzen_trim.laz"
    xyz = b"".join(b" ".join(line.split()[:3] + line.split()[4:7]) + b"\n"
                   for line in body.splitlines()[:120])
    (folder / "seed.xyz").write_bytes(xyz)
    seeds["xyz"] = folder / "seed.xyz"
    seeds["camera_path"] = ROOT / "camera_paths" / "aisle_walk.json"
    return seeds


@pytest.fixture(scope="module")
def fuzz(shared_data, tmp_path_factory):
    folder = tmp_path_factory.mktemp("fuzz")
    seeds = _make_seeds(shared_data, folder)
    warm = [("camera_path" if k == "camera_path" else "scan", p) for k, p in seeds.items()]
    with Sandbox(warm, limit_mb=400, timeout=3 * TIME_BOUND) as box:
        yield box, seeds, folder


# --------------------------------------------------------------------------- mutations

def _numbers(data, limit):
    """Spans of ASCII integers in the first ``limit`` bytes."""
    return [m.span() for m in re.finditer(rb"-?\d+", data[:limit])]


@st.composite
def mutation(draw, data, binary_counts):
    kind = draw(st.sampled_from(["truncate", "flip", "overwrite", "delete", "lie", "swap", "lie_binary"]))
    n = len(data)
    if kind == "truncate":
        return data[:draw(st.integers(0, max(n - 1, 0)))]
    if kind == "flip" and n:
        i = draw(st.integers(0, n - 1))
        # most structure sits near the start: bias half the flips into the first 2 KB
        if draw(st.booleans()):
            i = draw(st.integers(0, min(n, 2048) - 1))
        b = bytearray(data)
        b[i] ^= 1 << draw(st.integers(0, 7))
        return bytes(b)
    if kind == "overwrite" and n:
        i = draw(st.integers(0, min(n, 4096) - 1))
        chunk = draw(st.binary(min_size=1, max_size=16))
        return data[:i] + chunk + data[i + len(chunk):]
    if kind == "delete" and n:
        i = draw(st.integers(0, n - 1))
        return data[:i] + data[i + draw(st.integers(1, 64)):]
    if kind == "lie":
        spans = _numbers(data, 4096)
        if spans:
            a, b = draw(st.sampled_from(spans))
            return data[:a] + str(draw(st.sampled_from(LYING))).encode() + data[b:]
    if kind == "swap":
        words = list(re.finditer(rb"\S+", data[:2048]))
        if len(words) >= 2:
            i, j = sorted(draw(st.lists(st.integers(0, len(words) - 1), min_size=2, max_size=2, unique=True)))
            (a0, a1), (b0, b1) = words[i].span(), words[j].span()
            return data[:a0] + data[b0:b1] + data[a1:b0] + data[a0:a1] + data[b1:]
    if kind == "lie_binary" and binary_counts:
        offset, fmt = draw(st.sampled_from(binary_counts))
        if offset + struct.calcsize(fmt) <= n:
            size = struct.calcsize(fmt) * 8
            value = draw(st.sampled_from([v % (1 << size) for v in LYING]))
            b = bytearray(data)
            struct.pack_into(fmt, b, offset, value)
            return bytes(b)
    return data[:n // 2]


# Header fields that hold counts or offsets in the binary formats (LAS 1.2: offset to points,
# number of VLRs, record length, legacy point count, counts by return; the E57 page size sits in
# its 48-byte header).
LAS_FIELDS = [(94, "<H"), (96, "<I"), (100, "<I"), (105, "<H"), (107, "<I"), (111, "<I"), (115, "<I")]
E57_FIELDS = [(16, "<Q"), (24, "<Q"), (32, "<Q"), (40, "<Q")]
BINARY_FIELDS = {"las": LAS_FIELDS, "laz": LAS_FIELDS, "e57": E57_FIELDS}


def _check(result, path):
    assert result["outcome"] in ("ok", "error"), result
    if result["outcome"] == "error":
        assert result["is_value_error"], result
        assert str(path) in result["message"], result
    assert result["seconds"] < TIME_BOUND, result
    assert result["peak_mb"] < MEMORY_BOUND_MB, result


def _fuzz_one(fuzz, name, suffix, data_strategy):
    box, seeds, folder = fuzz
    seed = Path(seeds[name])
    data = seed.read_bytes()

    @settings(max_examples=EXAMPLES, deadline=None, derandomize=True,
              suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                     HealthCheck.function_scoped_fixture])
    @given(st.data())
    def run(draw):
        mutated = data
        for _ in range(draw.draw(st.integers(1, 4))):
            mutated = draw.draw(data_strategy(mutated))
        path = folder / f"case_{name}{suffix}"
        path.write_bytes(mutated)
        kind = "camera_path" if name == "camera_path" else "scan"
        _check(box.read(path, kind), path)

    run()


@pytest.mark.parametrize("name, suffix", [
    ("pts", ".pts"), ("ptx", ".ptx"), ("e57", ".e57"), ("ply_ascii", ".ply"), ("ply_binary", ".ply"),
    ("las", ".las"), ("laz", ".laz"), ("xyz", ".xyz"), ("camera_path", ".json"),
])
def test_mutated_real_files(fuzz, name, suffix):
    fields = BINARY_FIELDS.get(name, [])
    _fuzz_one(fuzz, name, suffix, lambda data: mutation(data, fields))


def test_unmutated_seeds_read(fuzz):
    box, seeds, _ = fuzz
    for name, path in seeds.items():
        result = box.read(path, "camera_path" if name == "camera_path" else "scan")
        assert result["outcome"] == "ok", (name, result)
