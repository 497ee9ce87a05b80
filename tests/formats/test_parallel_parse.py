"""The threaded text parse (pieces of a chunk parsed at once) against the sequential one.

Pieces are made tiny here (a few lines each) so that every file below is cut into many of them,
with blank lines, CRLF, PTS count lines and bad lines falling inside, at and across piece and
chunk borders. Each file is read with one thread and with three; the results must be the same
arrays, and a bad file must raise the same message naming the same line.
"""

import numpy as np
import pytest

from addon.core.scanset import Scan, ScanSet
from addon.formats import ScanFormatError, read, write
from addon.formats import text as text_module


@pytest.fixture
def tiny_pieces(monkeypatch):
    """Small chunks and pieces, and a count of the rows the threaded path parsed."""
    monkeypatch.setattr(text_module, "CHUNK_BYTES", 2048)
    monkeypatch.setattr(text_module, "PIECE_BYTES", 96)
    threaded = []
    parse_pieces = text_module.NumericText._parse_pieces

    def spy(self, out, n_cols):
        result = parse_pieces(self, out, n_cols)
        threaded.append(result[1])
        return result

    monkeypatch.setattr(text_module.NumericText, "_parse_pieces", spy)

    def read_with(path, threads, **options):
        monkeypatch.setattr(text_module, "PARSE_THREADS", threads)
        threaded.clear()
        try:
            return read(path, **options), sum(threaded)
        except ScanFormatError as exc:
            return exc, sum(threaded)

    return read_with


def _lines(rng, n, n_cols=7, blank=0.05, crlf=False):
    xyz = np.round(rng.uniform(-50, 50, (n, 3)), 6)
    rest = np.column_stack([rng.integers(-2048, 2048, n), rng.integers(0, 256, (n, 3))])
    rest = rest[:, 1:] if n_cols == 6 else rest[:, :n_cols - 3]      # x y z r g b
    out = []
    for row, extra in zip(xyz, rest):
        out.append(" ".join("%.6f" % v for v in row) + "".join(" %d" % v for v in extra))
        if rng.random() < blank:
            out.append("" if rng.random() < 0.5 else "  \t")
    end = "\r\n" if crlf else "\n"
    return [line + end for line in out]


def _same(a, b):
    if isinstance(a, Exception) or isinstance(b, Exception):
        assert type(a) is type(b) and str(a) == str(b) and getattr(a, "line", None) == getattr(b, "line", None)
        return
    for name in ("positions", "colors", "intensity", "normals"):
        x, y = getattr(a, name), getattr(b, name)
        assert (x is None) == (y is None), name
        if x is not None:
            np.testing.assert_array_equal(x, y, err_msg=name)
    assert [(s.start, s.stop) for s in a.scans] == [(s.start, s.stop) for s in b.scans]


@pytest.mark.parametrize("seed", range(4))
def test_pts_blocks_blank_lines_crlf(tmp_path, tiny_pieces, seed):
    rng = np.random.default_rng(seed)
    parts = []
    for _ in range(3):
        body = _lines(rng, int(rng.integers(200, 700)), crlf=seed % 2 == 1)
        n = sum(1 for line in body if line.strip())
        parts.append(f"{n}\n" + "".join(body))
    path = tmp_path / "a.pts"
    path.write_text("".join(parts))
    one, _ = tiny_pieces(path, 1)
    three, rows = tiny_pieces(path, 3)
    assert not isinstance(one, Exception) and one.n_points > 600
    assert rows > one.n_points // 2          # the threaded path did most of the work
    _same(one, three)


@pytest.mark.parametrize("seed", range(6))
def test_bad_lines_give_the_same_error(tmp_path, tiny_pieces, seed):
    rng = np.random.default_rng(100 + seed)
    body = _lines(rng, 1500, n_cols=4)
    bad = int(rng.integers(300, len(body)))
    body[bad] = ["1 2 x 4\n", "1 2 3\n", "1 nan 3 4\n", "1 2 3 4 5\n", "1 2 1e999 4\n", "# note\n"][seed]
    path = tmp_path / "bad.xyz"
    path.write_text("".join(body))
    one, _ = tiny_pieces(path, 1)
    three, rows = tiny_pieces(path, 3)
    assert isinstance(one, ScanFormatError) and one.line == bad + 1
    assert rows > 0
    _same(one, three)


def test_pts_count_ends_inside_a_piece(tmp_path, tiny_pieces):
    """A count line may fall anywhere in a chunk: the threads stop before it, never parse it as a
    point."""
    rng = np.random.default_rng(7)
    parts = []
    for n in (333, 1, 457, 2):
        parts.append(f"{n}\n" + "".join(_lines(rng, n, n_cols=3, blank=0)))
    path = tmp_path / "c.pts"
    path.write_text("".join(parts))
    one, _ = tiny_pieces(path, 1)
    three, rows = tiny_pieces(path, 3)
    assert [s.n_points for s in one.scans] == [333, 1, 457, 2]
    assert rows > 0
    _same(one, three)
    # and a truncated last block is reported at the same line
    path.write_text("".join(parts)[:-20])
    _same(tiny_pieces(path, 1)[0], tiny_pieces(path, 3)[0])


def test_ptx_and_xyz_header(tmp_path, tiny_pieces):
    rng = np.random.default_rng(3)
    n_rows, n_cols = 30, 40
    cells = np.flatnonzero(rng.random(n_rows * n_cols) < 0.8)
    positions = rng.uniform(1, 9, (len(cells), 3))
    scan = Scan("s", np.eye(4), np.zeros(3), 0, len(cells), (n_rows, n_cols), cells)
    scan_set = ScanSet(positions, rng.integers(0, 256, (len(cells), 3)).astype(np.uint8),
                       rng.random(len(cells)).astype(np.float32), None, [scan], "mem")
    ptx = tmp_path / "s.ptx"
    write(ptx, scan_set)
    one, _ = tiny_pieces(ptx, 1)
    three, rows = tiny_pieces(ptx, 3)
    assert rows > 0 and one.n_points == len(cells)
    _same(one, three)
    xyz = tmp_path / "h.csv"
    xyz.write_text("x,y,z,red,green,blue\n" + "".join(
        line.replace(" ", ",") for line in _lines(rng, 800, n_cols=6, blank=0.02)))
    one, _ = tiny_pieces(xyz, 1)
    three, rows = tiny_pieces(xyz, 3)
    assert not isinstance(one, Exception), one
    assert rows > 0 and one.colors is not None
    _same(one, three)
