"""Atomic writes: complete file under the final name, or nothing; the temporary file never stays."""

import os

import pytest

from addon.formats import atomic


def test_text_and_bytes_land_whole_and_replace_old_files(tmp_path):
    target = tmp_path / "a.json"
    atomic.write_text(target, "one")
    atomic.write_text(target, "two")
    assert target.read_text() == "two"
    atomic.write_bytes(tmp_path / "b.bin", b"\x00\x01")
    assert (tmp_path / "b.bin").read_bytes() == b"\x00\x01"
    assert sorted(os.listdir(tmp_path)) == ["a.json", "b.bin"]


def test_a_failing_writer_leaves_the_old_file_and_no_partial(tmp_path):
    target = tmp_path / "scan.ply"
    target.write_bytes(b"old")
    with pytest.raises(RuntimeError):
        with atomic.atomic_open(target) as f:
            f.write(b"half")
            assert atomic.partial_paths(target) == [atomic.temporary_path(target)]
            raise RuntimeError("disk full")
    assert target.read_bytes() == b"old"
    assert os.listdir(tmp_path) == ["scan.ply"]


def test_atomic_path_keeps_the_suffix_and_needs_the_file_written(tmp_path):
    target = tmp_path / "frame_0001.png"
    with atomic.atomic_path(target) as tmp:
        assert tmp.endswith(".png") and os.path.basename(tmp).startswith(".")
        with open(tmp, "wb") as f:
            f.write(b"png")
    assert target.read_bytes() == b"png"
    with pytest.raises(FileNotFoundError, match="did not produce"):
        with atomic.atomic_path(tmp_path / "never.png"):
            pass
    assert sorted(os.listdir(tmp_path)) == ["frame_0001.png"]
    with pytest.raises(ValueError, match="mode"):
        with atomic.atomic_open(target, "ab"):
            pass
