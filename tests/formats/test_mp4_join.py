"""addon.formats.mp4_join: movies of one encoding joined without re-encoding.

The movies here are small synthetic MP4s in the layout Blender's FFmpeg writes (ftyp, mdat,
moov with one video track, an ``avc1`` sample entry with a ``btrt`` box); their "frames" are
arbitrary bytes, since joining never decodes them. A real Blender MP4 is joined in
tests/render/test_movie.py."""

from __future__ import annotations

import struct

import pytest

from addon.formats.mp4_join import _Part, join_mp4


def box(kind, body):
    return struct.pack(">I4s", 8 + len(body), kind) + body


def full(kind, body, version=0):
    return box(kind, bytes([version, 0, 0, 0]) + body)


def avc1_stsd(width=64, height=36, avg_rate=1000, profile=b"\x64"):
    visual = (bytes(6) + struct.pack(">H", 1) + bytes(16) + struct.pack(">HH", width, height)
              + bytes(50))
    assert len(visual) == 78
    avcc = box(b"avcC", b"\x01" + profile + b"\x00\x1e\xff\xe1\x00\x04abcd\x01\x00\x02ef")
    btrt = box(b"btrt", struct.pack(">III", 5000, 9000, avg_rate))
    return full(b"stsd", struct.pack(">I", 1) + box(b"avc1", visual + avcc + btrt))


def movie(samples, sync=None, chunks=None, stsd=None, delta=512, media_ts=12288, movie_ts=1000,
          extra_stbl=b"", elst_media_time=0, scatter=False):
    """An MP4 holding ``samples`` (list of bytes) as one track; ``chunks``: samples per chunk."""
    ftyp = box(b"ftyp", b"isom\x00\x00\x02\x00isomiso2avc1mp41")
    free = box(b"free", b"")
    payload = b""
    offsets = []
    base = len(ftyp) + len(free) + 8
    chunks = chunks or [len(samples)]
    k = 0
    for n in chunks:
        if scatter:
            payload += b"\xee" * 3            # bytes between chunks: not one run
        offsets.append(base + len(payload))
        for _ in range(n):
            payload += samples[k]
            k += 1
    mdat = box(b"mdat", payload)
    n = len(samples)
    media_dur = n * delta
    movie_dur = round(media_dur * movie_ts / media_ts)
    stsc = full(b"stsc", struct.pack(">I", len(chunks)) + b"".join(
        struct.pack(">III", i + 1, c, 1) for i, c in enumerate(chunks)))
    stbl = box(b"stbl", (stsd or avc1_stsd())
               + full(b"stts", struct.pack(">III", 1, n, delta))
               + (b"" if sync is None else full(b"stss", struct.pack(f">I{len(sync)}I", len(sync), *sync)))
               + stsc
               + full(b"stsz", struct.pack(f">II{n}I", 0, n, *[len(s) for s in samples]))
               + full(b"stco", struct.pack(f">I{len(offsets)}I", len(offsets), *offsets))
               + extra_stbl)
    mdhd = full(b"mdhd", struct.pack(">IIIIHH", 0, 0, media_ts, media_dur, 0x55c4, 0))
    minf = box(b"minf", full(b"vmhd", bytes(8)) + box(b"dinf", full(b"dref", struct.pack(">I", 0))) + stbl)
    mdia = box(b"mdia", mdhd + full(b"hdlr", bytes(8) + b"vide" + bytes(12) + b"Video\x00") + minf)
    tkhd = full(b"tkhd", struct.pack(">IIIII", 0, 0, 1, 0, movie_dur) + bytes(60))
    edts = box(b"edts", full(b"elst", struct.pack(">IIiI", 1, movie_dur, elst_media_time, 0x00010000)))
    mvhd = full(b"mvhd", struct.pack(">IIII", 0, 0, movie_ts, movie_dur) + bytes(80))
    moov = box(b"moov", mvhd + box(b"trak", tkhd + edts + mdia) + box(b"udta", b"meta"))
    return ftyp + free + mdat + moov


def frames(tag, n):
    return [bytes([tag]) * (3 + (i * 7) % 11) + bytes([i]) for i in range(n)]


def durations(data):
    """(mvhd, tkhd, mdhd, elst) durations of a joined movie."""
    def find(kind):
        return data.index(kind) + 4                 # body start (after the type)
    mvhd = struct.unpack_from(">I", data, find(b"mvhd") + 4 + 12)[0]
    tkhd = struct.unpack_from(">I", data, find(b"tkhd") + 4 + 16)[0]
    mdhd = struct.unpack_from(">I", data, find(b"mdhd") + 4 + 12)[0]
    elst = struct.unpack_from(">I", data, find(b"elst") + 4 + 4)[0]
    return mvhd, tkhd, mdhd, elst


def test_join_puts_the_samples_one_after_another(tmp_path):
    a, b, c = frames(1, 72), frames(2, 72), frames(3, 5)
    paths = []
    for name, samples, sync in (("a", a, [1, 12, 30]), ("b", b, [1, 40]), ("c", c, None)):
        p = tmp_path / f"{name}.mp4"
        p.write_bytes(movie(samples, sync=sync))
        paths.append(p)
    out = tmp_path / "film.mp4"
    assert join_mp4(paths, out)
    joined = _Part(out)
    assert joined.media == b"".join(a + b + c)
    assert joined.sizes == [len(s) for s in a + b + c]
    assert joined.stts == [(149, 512)]
    # key frames renumbered; the last movie has no stss (all key frames): every one listed
    assert joined.sync == [1, 12, 30, 73, 112] + list(range(145, 150))
    data = out.read_bytes()
    assert durations(data) == (round(149 * 512 * 1000 / 12288),) * 2 + (149 * 512,) + \
        (round(149 * 512 * 1000 / 12288),)
    # the bit-rate box: the largest buffer and peak, the mean over the whole film
    btrt = struct.unpack_from(">III", data, data.index(b"btrt") + 4)
    seconds = 149 * 512 / 12288
    assert btrt == (5000, 9000, round(8 * len(joined.media) / seconds))
    assert b"udta" in data                      # the first movie's other boxes are kept
    assert not list(tmp_path.glob(".*"))        # written atomically, no partial left


def test_join_reads_several_chunks_in_one_run(tmp_path):
    a, b = frames(4, 10), frames(5, 6)
    pa, pb = tmp_path / "a.mp4", tmp_path / "b.mp4"
    pa.write_bytes(movie(a, sync=[1, 6], chunks=[4, 4, 2]))
    pb.write_bytes(movie(b, sync=[1], chunks=[1, 5]))
    assert join_mp4([pa, pb], tmp_path / "ab.mp4")
    joined = _Part(tmp_path / "ab.mp4")
    assert joined.media == b"".join(a + b) and joined.sync == [1, 6, 11]


@pytest.mark.parametrize("second", [
    dict(stsd=avc1_stsd(width=80)),                      # another size
    dict(stsd=avc1_stsd(profile=b"\x4d")),               # another H.264 profile (avcC)
    dict(media_ts=24000),                                # another time scale
    dict(extra_stbl=full(b"ctts", struct.pack(">III", 1, 4, 512))),   # B-frames
    dict(elst_media_time=1024),                          # an edit list that skips the start
    dict(chunks=[2, 2], scatter=True),                   # samples not in one run
])
def test_join_refuses_what_it_cannot_join_and_writes_nothing(tmp_path, second):
    pa, pb = tmp_path / "a.mp4", tmp_path / "b.mp4"
    pa.write_bytes(movie(frames(1, 4), sync=[1]))
    pb.write_bytes(movie(frames(2, 4), sync=[1], **second))
    out = tmp_path / "film.mp4"
    assert join_mp4([pa, pb], out) is False
    assert not out.exists()


def test_join_tolerates_differing_bit_rates(tmp_path):
    # movies of one encoding differ in their btrt (their own rates): still joined
    pa, pb = tmp_path / "a.mp4", tmp_path / "b.mp4"
    pa.write_bytes(movie(frames(1, 3), stsd=avc1_stsd(avg_rate=111)))
    pb.write_bytes(movie(frames(2, 3), stsd=avc1_stsd(avg_rate=222)))
    assert join_mp4([pa, pb], tmp_path / "ab.mp4")


def test_join_refuses_a_truncated_movie(tmp_path):
    pa, pb = tmp_path / "a.mp4", tmp_path / "b.mp4"
    pa.write_bytes(movie(frames(1, 3)))
    pb.write_bytes(movie(frames(2, 3))[:-30])
    assert join_mp4([pa, pb], tmp_path / "ab.mp4") is False
    assert join_mp4([], tmp_path / "none.mp4") is False
