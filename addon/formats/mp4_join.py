"""Join MP4 movies of one encoding into one movie without re-encoding (bytes in, bytes out).

A film's shots are encoded one MP4 each (Blender's FFmpeg, H.264); the whole film is the same
frames in shot order. Encoding them a second time costs as much as the shots' own encodes (216
frames of 640x360: about 19 CPU seconds), while the shots' compressed frames can simply be put
one after another: each shot starts with a key frame, and movies written with the same encoder
settings and size share one sample description (``stsd``: codec, size, SPS/PPS).

:func:`join_mp4` handles the plain layout Blender writes (ISO base media file, one video
track, 32-bit offsets, no composition offsets, an edit list that plays the whole track from its
start) and refuses anything else by returning False, writing nothing, so the caller can fall
back to encoding the frames. The result holds the parts' samples in order, in one chunk of one
``mdat``, with the sample tables (``stts``, ``stss``, ``stsz``, ``stsc``, ``stco``) and the
durations (``mvhd``, ``tkhd``, ``mdhd``, ``elst``) rebuilt; every other box is the first part's.
"""

from __future__ import annotations

import struct
from pathlib import Path

from .atomic import atomic_open

#: boxes whose children are boxes (the ones on the way to the sample tables)
_CONTAINERS = {b"moov", b"trak", b"edts", b"mdia", b"minf", b"stbl"}


class _Refused(Exception):
    """This part cannot be joined without re-encoding (the reason is the message)."""


def _boxes(data: bytes, start: int, end: int) -> list[tuple[bytes, int, int, int]]:
    """``[(type, body start, box end, box start)]`` of the boxes in ``data[start:end]``."""
    out = []
    pos = start
    while pos < end:
        if pos + 8 > end:
            raise _Refused("truncated box header")
        size, kind = struct.unpack_from(">I4s", data, pos)
        body = pos + 8
        if size == 1:
            if pos + 16 > end:
                raise _Refused("truncated box header")
            size = struct.unpack_from(">Q", data, pos + 8)[0]
            body = pos + 16
        elif size == 0:
            size = end - pos
        if size < body - pos or pos + size > end:
            raise _Refused(f"box {kind!r} runs past its parent")
        out.append((kind, body, pos + size, pos))
        pos += size
    return out


def _child(data, parent, kind, optional=False):
    found = [b for b in _boxes(data, parent[1], parent[2]) if b[0] == kind]
    if len(found) > 1:
        raise _Refused(f"more than one {kind.decode()} box")
    if not found:
        if optional:
            return None
        raise _Refused(f"no {kind.decode()} box")
    return found[0]


def _full_box(data, box, version_ok=(0,)):
    """The body of a full box after its version and flags (version must be in ``version_ok``)."""
    version = data[box[1]]
    if version not in version_ok:
        raise _Refused(f"{box[0].decode()} version {version}")
    return box[1] + 4


def _table(data, box, fields: str) -> list[tuple]:
    """The entries of a counted table box (``stts``, ``stss``, ``stsc``, ``stco``)."""
    pos = _full_box(data, box)
    (n,) = struct.unpack_from(">I", data, pos)
    size = struct.calcsize(">" + fields)
    if pos + 4 + n * size > box[2]:
        raise _Refused(f"{box[0].decode()} table runs past its box")
    return list(struct.iter_unpack(">" + fields, data[pos + 4:pos + 4 + n * size]))


class _Part:
    """One movie's track: its sample description, sample sizes, durations and media bytes."""

    def __init__(self, path: Path):
        data = Path(path).read_bytes()
        self.data = data
        top = _boxes(data, 0, len(data))
        kinds = [b[0] for b in top]
        if kinds.count(b"moov") != 1 or kinds.count(b"ftyp") != 1:
            raise _Refused("not one ftyp and one moov box")
        self.ftyp = next(b for b in top if b[0] == b"ftyp")
        self.moov = next(b for b in top if b[0] == b"moov")
        traks = [b for b in _boxes(data, self.moov[1], self.moov[2]) if b[0] == b"trak"]
        if len(traks) != 1:
            raise _Refused(f"{len(traks)} tracks (only one video track is joined)")
        self.trak = traks[0]
        mvhd = _child(data, self.moov, b"mvhd")
        pos = _full_box(data, mvhd)
        self.movie_timescale = struct.unpack_from(">I", data, pos + 8)[0]
        mdia = _child(data, self.trak, b"mdia")
        mdhd = _child(data, mdia, b"mdhd")
        pos = _full_box(data, mdhd)
        self.media_timescale = struct.unpack_from(">I", data, pos + 8)[0]
        edts = _child(data, self.trak, b"edts", optional=True)
        if edts is not None:
            elst = _table(data, _child(data, edts, b"elst"), "IiI")
            if len(elst) != 1 or elst[0][1] != 0 or elst[0][2] != 0x00010000:
                raise _Refused("an edit list other than the whole track from its start")
        stbl = _child(data, _child(data, mdia, b"minf"), b"stbl")
        children = {b[0] for b in _boxes(data, stbl[1], stbl[2])}
        unknown = children - {b"stsd", b"stts", b"stss", b"stsc", b"stsz", b"stco"}
        if unknown:
            # ctts (B-frames), co64, sample groups ...: not this simple layout
            raise _Refused(f"sample table boxes {sorted(k.decode() for k in unknown)}")
        stsd = _child(data, stbl, b"stsd")
        self.stsd = data[stsd[1]:stsd[2]]
        self.stts = _table(data, _child(data, stbl, b"stts"), "II")
        stss = _child(data, stbl, b"stss", optional=True)
        stsz = _child(data, stbl, b"stsz")
        pos = _full_box(data, stsz)
        fixed, n = struct.unpack_from(">II", data, pos)
        if fixed:
            self.sizes = [fixed] * n
        else:
            if pos + 8 + 4 * n > stsz[2]:
                raise _Refused("stsz table runs past its box")
            self.sizes = list(struct.unpack_from(f">{n}I", data, pos + 8))
        self.sync = None if stss is None else [s for (s,) in _table(data, stss, "I")]
        if sum(c for c, _ in self.stts) != n:
            raise _Refused("stts and stsz disagree on the number of samples")
        self.media = self._media_bytes(_table(data, _child(data, stbl, b"stsc"), "III"),
                                       [o for (o,) in _table(data, _child(data, stbl, b"stco"), "I")])

    def _media_bytes(self, stsc, chunks) -> bytes:
        """The samples' bytes, which must lie one after another in the file (one run)."""
        if not stsc or not chunks or stsc[0][0] != 1:
            raise _Refused("empty or malformed sample-to-chunk table")
        offsets = []
        sample = 0
        for i, chunk_offset in enumerate(chunks, start=1):
            per_chunk = next(spc for first, spc, _ in reversed(stsc) if first <= i)
            pos = chunk_offset
            for _ in range(per_chunk):
                if sample >= len(self.sizes):
                    raise _Refused("chunks hold more samples than stsz")
                offsets.append(pos)
                pos += self.sizes[sample]
                sample += 1
        if sample != len(self.sizes):
            raise _Refused("chunks hold fewer samples than stsz")
        start = offsets[0]
        expected = start
        for offset, size in zip(offsets, self.sizes):
            if offset != expected:
                raise _Refused("samples are not stored in order, one after another")
            expected += size
        if expected > len(self.data):
            raise _Refused("samples run past the end of the file")
        return self.data[start:expected]

    @property
    def media_duration(self) -> int:
        return sum(count * delta for count, delta in self.stts)


#: bytes of a visual sample entry (``avc1`` ...) before its child boxes (ISO 14496-12 12.1.3)
_VISUAL_ENTRY_FIELDS = 78


def _btrt_offset(stsd: bytes) -> int | None:
    """Where in ``stsd`` (a box body) the single sample entry's ``btrt`` box body starts, or None.

    ``btrt`` holds the movie's own buffer size and bit rates, which differ between movies of one
    encoding; everything else in the sample description must be equal to join them."""
    try:
        entries = _boxes(stsd, 8, len(stsd))
        if len(entries) != 1 or struct.unpack_from(">I", stsd, 4)[0] != 1:
            return None
        _, body, end, _ = entries[0]
        for kind, child_body, child_end, _ in _boxes(stsd, body + _VISUAL_ENTRY_FIELDS, end):
            if kind == b"btrt" and child_end - child_body == 12:
                return child_body
    except _Refused:
        return None
    return None


def _box(kind: bytes, body: bytes) -> bytes:
    return struct.pack(">I4s", 8 + len(body), kind) + body


def _full(kind: bytes, fields: bytes, version_flags: bytes = b"\0\0\0\0") -> bytes:
    return _box(kind, version_flags + fields)


def _rebuild(data: bytes, box, path: tuple, replace: dict) -> bytes:
    """Box ``box`` of ``data`` again, with the boxes at the paths in ``replace`` (tuples of box
    types from the top, e.g. ``(b"moov", b"trak", b"tkhd")``) swapped for the given bytes."""
    kind, body, end, start = box
    here = path + (kind,)
    if here in replace:
        return replace[here]
    if kind not in _CONTAINERS:
        return data[start:end]
    return _box(kind, b"".join(_rebuild(data, child, here, replace)
                               for child in _boxes(data, body, end)))


def _with_duration(data: bytes, box, offset_in_body: int, duration: int) -> bytes:
    """A copy of version-0 full box ``box`` with the 32-bit duration at ``offset_in_body``."""
    body = bytearray(data[box[1]:box[2]])
    struct.pack_into(">I", body, offset_in_body, duration)
    return _box(box[0], bytes(body))


def join_mp4(parts, out_path) -> bool:
    """Write the movies ``parts`` one after another as ``out_path`` without re-encoding.

    Parameters
    ----------
    parts : sequence of paths
        MP4 files of one encoding (identical sample descriptions and time scales), each a
        single video track in the plain layout described in the module docstring.
    out_path : path
        Written atomically (:mod:`.atomic`).

    Returns
    -------
    bool
        True when written; False (nothing written) when the parts cannot be joined so, e.g.
        different sizes or codecs, B-frames, several tracks or an unexpected box: the caller
        then encodes the frames instead. Unreadable files raise ``OSError``.
    """
    try:
        loaded = [_Part(p) for p in parts]
        if not loaded:
            raise _Refused("no movies")
        first = loaded[0]
        btrt = _btrt_offset(first.stsd)

        def without_rates(stsd):
            return stsd if btrt is None else stsd[:btrt] + bytes(12) + stsd[btrt + 12:]
        for part in loaded[1:]:
            if (_btrt_offset(part.stsd) != btrt
                    or without_rates(part.stsd) != without_rates(first.stsd)):
                raise _Refused("the movies differ in codec, size or encoder settings (stsd)")
            if (part.movie_timescale, part.media_timescale) != (first.movie_timescale,
                                                                first.media_timescale):
                raise _Refused("the movies have different time scales")
    except _Refused:
        return False
    stts = []
    for part in loaded:
        for count, delta in part.stts:
            if stts and stts[-1][1] == delta:
                stts[-1][0] += count
            else:
                stts.append([count, delta])
    sizes = [s for part in loaded for s in part.sizes]
    sync = None
    if any(part.sync is not None for part in loaded):
        sync, base = [], 0
        for part in loaded:
            numbers = part.sync if part.sync is not None else range(1, len(part.sizes) + 1)
            sync += [base + s for s in numbers]
            base += len(part.sizes)
    media = b"".join(part.media for part in loaded)
    media_duration = sum(part.media_duration for part in loaded)
    movie_duration = round(media_duration * first.movie_timescale / first.media_timescale)
    if len(media) + 16 >= 2 ** 32 or movie_duration >= 2 ** 32 or media_duration >= 2 ** 32:
        return False                          # 64-bit offsets and durations: not written here
    ftyp = first.data[first.ftyp[3]:first.ftyp[2]]
    data_offset = len(ftyp) + 8               # the samples start right after the mdat header

    d = first.data
    mvhd = _child(d, first.moov, b"mvhd")
    tkhd = _child(d, first.trak, b"tkhd")
    mdia = _child(d, first.trak, b"mdia")
    mdhd = _child(d, mdia, b"mdhd")
    for box in (mvhd, tkhd, mdhd):
        if d[box[1]] != 0:
            return False                      # version 1 (64-bit times): not written here
    moov_path, trak_path = (b"moov",), (b"moov", b"trak")
    stbl_path = trak_path + (b"mdia", b"minf", b"stbl")
    stsd = first.stsd
    if btrt is not None:
        # the joined movie's rates: the largest buffer and peak, the mean over the whole film
        rates = [struct.unpack_from(">III", part.stsd, btrt) for part in loaded]
        seconds = media_duration / first.media_timescale
        mean = round(8 * len(media) / seconds) if seconds > 0 else 0
        stsd = stsd[:btrt] + struct.pack(">III", max(r[0] for r in rates), max(r[1] for r in rates),
                                         min(mean, 2 ** 32 - 1)) + stsd[btrt + 12:]
    tables = {
        stbl_path + (b"stsd",): _box(b"stsd", stsd),
        stbl_path + (b"stts",): _full(b"stts", struct.pack(">I", len(stts))
                                      + b"".join(struct.pack(">II", c, t) for c, t in stts)),
        stbl_path + (b"stsz",): _full(b"stsz", struct.pack(f">II{len(sizes)}I", 0, len(sizes), *sizes)),
        stbl_path + (b"stsc",): _full(b"stsc", struct.pack(">IIII", 1, 1, len(sizes), 1)),
        stbl_path + (b"stco",): _full(b"stco", struct.pack(">II", 1, data_offset)),
        moov_path + (b"mvhd",): _with_duration(d, mvhd, 16, movie_duration),
        trak_path + (b"tkhd",): _with_duration(d, tkhd, 20, movie_duration),
        trak_path + (b"mdia", b"mdhd"): _with_duration(d, mdhd, 16, media_duration),
        trak_path + (b"edts", b"elst"): _full(b"elst", struct.pack(">IIiI", 1, movie_duration, 0,
                                                                    0x00010000)),
    }
    if sync is not None:
        stss = _full(b"stss", struct.pack(f">I{len(sync)}I", len(sync), *sync))
        if first.sync is not None:
            tables[stbl_path + (b"stss",)] = stss
        else:       # the first part has none (all key frames) but a later one has: add it
            tables[stbl_path + (b"stco",)] = stss + tables[stbl_path + (b"stco",)]
    moov = _rebuild(d, first.moov, (), tables)
    with atomic_open(out_path, "wb") as f:
        f.write(ftyp)
        f.write(struct.pack(">I4s", 8 + len(media), b"mdat"))
        f.write(media)
        f.write(moov)
    return True
