"""The growth benchmark's plot and fit (tests/bench/bench_growth.py; the runs themselves are not for CI)."""

import argparse
import math

import pytest

from tests.bench import bench_growth as bg


def test_a_partial_point_is_drawn_with_its_note_and_left_out_of_the_fit(tmp_path):
    rows = [{"points": n, "tiled": (n / 1e4, n / 1e5, n / 2e4)} for n in (1_000_000, 4_000_000)]
    whole = bg.fit_series(bg.series_of(rows))["tiled"]
    assert whole == pytest.approx((1.0, 1.0, 1.0))
    point = bg.parse_point("100219341,9000,23366610944,tiled,5863,the resumed part only, tiles 115-180")
    assert point["note"] == "the resumed part only, tiles 115-180"
    assert point["tiled"] == pytest.approx((9000, 23366610944 / 2 ** 20, 5863))
    series = bg.series_of(rows + [point])
    # the partial point would pull the slopes far from 1; it stays out
    assert bg.fit_series(series)["tiled"] == pytest.approx(whole)
    svg = tmp_path / "g.svg"
    bg.write_svg(svg, series, bg.fit_series(series))
    text = svg.read_text()
    assert "the resumed part only, tiles 115-180" in text and "100,219,341 points" in text
    long = bg.parse_point("100219341,9000,23366610944,tiled,5863," + "a long note " * 40)
    bg.write_svg(svg, bg.series_of(rows + [long]), bg.fit_series(bg.series_of(rows + [long])))
    lines = [t for t in svg.read_text().splitlines() if "long note" in t]
    assert len(lines) >= 2 and all(len(t) < 300 for t in lines)          # wrapped to the figure
    assert "+1 partial*, not fitted" in text
    # without a note a point measured elsewhere is a whole run: fitted
    plain = bg.parse_point("100219341,9000,23366610944,tiled,5863")
    assert "note" not in plain
    assert not math.isclose(bg.fit_series(bg.series_of(rows + [plain]))["tiled"][0], 1.0)


def test_bad_points_are_refused():
    for text in ("1,2,3", "x,2,3,tiled", "1,2,3,paint", "0,2,3,mesh"):
        with pytest.raises(argparse.ArgumentTypeError):
            bg.parse_point(text)
