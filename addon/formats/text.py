"""Chunked parsing of whitespace/comma separated numeric text (PTS, PTX, XYZ, ASCII PLY).

The file is read in fixed-size byte chunks cut at line ends, and a small numba kernel turns the
bytes of each chunk straight into a (rows, columns) float64 block: no Python string or float
object is ever made per value, and only one chunk of text is alive at a time, so peak memory
stays near the size of the final arrays. The kernel counts lines and checks that every row has
the same number of tokens, so errors can name the line.

Once the column count is known, each chunk is cut at line breaks into pieces of about
:data:`PIECE_BYTES`, and the pieces are parsed at once on :data:`PARSE_THREADS` threads (the
kernels release the GIL) straight into their rows of the same block: each piece's newlines are
counted first, which bounds its rows and so gives it a place. A piece that fails is not
reported from its thread: the sequential parse takes over at its first line and raises the one
error a single-threaded read would raise, with the same line number.

Number syntax: optional sign, digits, optional fraction, optional exponent. Every value the kernel returns is finite (NaN/inf
tokens and overflowing exponents are errors), so callers need no extra pass. Values are rebuilt
from an integer mantissa and a power of ten (Clinger's fast path): exact for up to 15-16
significant digits and |exponent| <= 22, which covers every scanner export we know of.
Separators are space, tab, comma and semicolon; ``\\r`` is ignored, so CRLF files work.

Reference: W. D. Clinger, "How to read floating point numbers accurately", PLDI 1990.
"""

from __future__ import annotations

import os

import numpy as np
from numba import njit

from .errors import ScanFormatError

#: Bytes read per chunk. 16 MiB keeps the text buffer small next to a 12 M-point scan's arrays.
CHUNK_BYTES = 1 << 24

#: Bytes per piece parsed on one thread; a chunk smaller than two pieces is parsed sequentially.
PIECE_BYTES = 1 << 20

#: Threads that parse the pieces of a chunk (None: numba's thread count, one per core).
PARSE_THREADS = None

#: Kernel status codes.
OK, BAD_TOKEN, BAD_COUNT, NON_FINITE = 0, 1, 2, 3

_POW10 = np.array([10.0 ** k for k in range(23)])

#: Byte classes for the kernels: 1 separator (space, tab, ``\\r``, comma, semicolon), 2 newline,
#: 0 anything else. One table load replaces five compares a byte. With a decimal comma the comma
#: is part of numbers; byte 255 separates there, as it always did.
_SEP = np.zeros(256, np.uint8)
_SEP[[32, 9, 13, 44, 59]] = 1
_SEP[10] = 2
_SEP_DC = _SEP.copy()
_SEP_DC[44] = 0
_SEP_DC[255] = 1


@njit(cache=True, nogil=True, inline="always")
def _decimal_value(mant, exp10, neg, pow10):
    """``(-1)^neg * mant * 10^exp10`` as a float64: one rounding while ``mant`` < 2^53 and
    ``|exp10|`` <= 22 (Clinger's fast path; the parse keeps at most 18 digits), the power
    computed beyond that."""
    value = float(mant)
    if exp10 < 0:
        if exp10 >= -22:
            value = value / pow10[-exp10]
        else:
            value = value / 10.0 ** (-exp10)
    elif exp10 > 0:
        if exp10 <= 22:
            value = value * pow10[exp10]
        else:
            value = value * 10.0 ** exp10
    return -value if neg else value


@njit(cache=True, nogil=True)
def _parse_block(buf, pos, end, final, out, max_rows, n_cols, decimal_comma=False):
    """Parse lines of ``buf[pos:end]`` into ``out`` rows.

    Parameters
    ----------
    buf : (k,) uint8
    pos, end : int
        Byte range to parse.
    final : bool
        True when ``end`` is the end of the file (a last line without ``\\n`` is complete).
    out : (r, w) float64
        Receives the values; tokens beyond column ``w`` are counted but not stored.
    max_rows : int
        Stop after this many non-blank lines (at most ``r``).
    n_cols : int
        Required tokens per line, or 0 to take the first non-blank line's count.
    decimal_comma : bool
        Read ``,`` as the decimal mark (European CSV); it then no longer separates values.

    Returns
    -------
    pos : int
        Byte offset after the last complete line parsed (start of the bad line on error).
    rows : int
        Non-blank lines stored.
    lines : int
        Lines consumed, blank ones included (on error, the bad line is not counted).
    status : int
        OK, BAD_TOKEN (a token is not a number, NaN and inf included), BAD_COUNT (wrong token
        count) or NON_FINITE (a number too large for float64).
    n_cols : int
        The token count per line (detected if 0 was given).
    bad_count : int
        Tokens on the bad line for BAD_COUNT (0 otherwise).
    """
    pow10 = _POW10
    cls = _SEP_DC if decimal_comma else _SEP
    width = out.shape[1]
    rows = 0
    lines = 0
    while rows < max_rows:
        line_start = pos
        k = 0
        p = pos
        complete = False
        while True:
            while p < end and cls[buf[p]] == 1:
                p += 1
            if p >= end:
                break
            c = buf[p]
            if c == 10:
                p += 1
                complete = True
                break
            neg = c == 45
            if neg or c == 43:
                p += 1
            mant = 0
            ndig = 0
            exp10 = 0
            seen = False
            # leading zeros do not count as significant digits
            while p < end and buf[p] == 48:
                seen = True
                p += 1
            while p < end:
                d = np.int64(buf[p]) - 48
                if np.uint64(d) > 9:
                    break
                seen = True
                if ndig < 18:
                    mant = mant * 10 + d
                    ndig += 1
                else:
                    exp10 += 1
                p += 1
            if p < end and (buf[p] == 46 or (decimal_comma and buf[p] == 44)):
                p += 1
                if ndig == 0:
                    while p < end and buf[p] == 48:
                        seen = True
                        exp10 -= 1
                        p += 1
                while p < end:
                    d = np.int64(buf[p]) - 48
                    if np.uint64(d) > 9:
                        break
                    seen = True
                    if ndig < 18:
                        mant = mant * 10 + d
                        exp10 -= 1
                        ndig += 1
                    p += 1
            if p < end and (buf[p] | 32) == 101:
                p += 1
                eneg = False
                if p < end and (buf[p] == 45 or buf[p] == 43):
                    eneg = buf[p] == 45
                    p += 1
                e = 0
                eseen = False
                while p < end:
                    d = np.int64(buf[p]) - 48
                    if np.uint64(d) > 9:
                        break
                    eseen = True
                    if e < 10000:
                        e = e * 10 + d
                    p += 1
                if not eseen:
                    seen = False
                exp10 += -e if eneg else e
            if p < end:
                if cls[buf[p]] == 0:
                    seen = False
            elif not final:
                break
            if not seen:
                return line_start, rows, lines, BAD_TOKEN, n_cols, k
            value = _decimal_value(mant, exp10, neg, pow10)
            if value - value != 0.0:
                return line_start, rows, lines, NON_FINITE, n_cols, k
            if k < width:
                out[rows, k] = value
            k += 1
        if not complete:
            if p >= end and final and k > 0:
                complete = True
            else:
                if p >= end and final:
                    pos = end
                else:
                    pos = line_start
                break
        pos = p
        lines += 1
        if k == 0:
            continue
        if n_cols == 0:
            n_cols = k
        elif k != n_cols:
            return line_start, rows, lines - 1, BAD_COUNT, n_cols, k
        rows += 1
    return pos, rows, lines, OK, n_cols, 0


@njit(cache=True, nogil=True)
def _parse_lines(buf, pos, end, final, out, max_rows, n_cols, decimal_comma=False):
    """:func:`_parse_block` for a range of whole lines: ``buf[end - 1]`` must be ``\\n``.

    Every scanning loop stops at the closing newline, which is neither a digit nor a separator,
    so the loops need no end-of-range test: a third less work a byte than the general kernel
    (measured 0.60 s against 0.95 s of CPU for 2 M PTS lines). Same arguments (``final`` is
    ignored: a range that ends with a newline holds no unfinished line) and results.
    """
    pow10 = _POW10
    cls = _SEP_DC if decimal_comma else _SEP
    width = out.shape[1]
    rows = 0
    lines = 0
    while rows < max_rows:
        line_start = pos
        k = 0
        p = pos
        complete = False
        while True:
            while cls[buf[p]] == 1:
                p += 1
            if p >= end:
                break
            c = buf[p]
            if c == 10:
                p += 1
                complete = True
                break
            neg = c == 45
            if neg or c == 43:
                p += 1
            mant = 0
            ndig = 0
            exp10 = 0
            seen = False
            # leading zeros do not count as significant digits
            while buf[p] == 48:
                seen = True
                p += 1
            while True:
                d = np.int64(buf[p]) - 48
                if np.uint64(d) > 9:
                    break
                seen = True
                if ndig < 18:
                    mant = mant * 10 + d
                    ndig += 1
                else:
                    exp10 += 1
                p += 1
            if (buf[p] == 46 or (decimal_comma and buf[p] == 44)):
                p += 1
                if ndig == 0:
                    while buf[p] == 48:
                        seen = True
                        exp10 -= 1
                        p += 1
                while True:
                    d = np.int64(buf[p]) - 48
                    if np.uint64(d) > 9:
                        break
                    seen = True
                    if ndig < 18:
                        mant = mant * 10 + d
                        exp10 -= 1
                        ndig += 1
                    p += 1
            if (buf[p] | 32) == 101:
                p += 1
                eneg = False
                if (buf[p] == 45 or buf[p] == 43):
                    eneg = buf[p] == 45
                    p += 1
                e = 0
                eseen = False
                while True:
                    d = np.int64(buf[p]) - 48
                    if np.uint64(d) > 9:
                        break
                    eseen = True
                    if e < 10000:
                        e = e * 10 + d
                    p += 1
                if not eseen:
                    seen = False
                exp10 += -e if eneg else e
            if p < end:
                if cls[buf[p]] == 0:
                    seen = False
            elif not final:
                break
            if not seen:
                return line_start, rows, lines, BAD_TOKEN, n_cols, k
            value = _decimal_value(mant, exp10, neg, pow10)
            if value - value != 0.0:
                return line_start, rows, lines, NON_FINITE, n_cols, k
            if k < width:
                out[rows, k] = value
            k += 1
        if not complete:
            if p >= end and final and k > 0:
                complete = True
            else:
                if p >= end and final:
                    pos = end
                else:
                    pos = line_start
                break
        pos = p
        lines += 1
        if k == 0:
            continue
        if n_cols == 0:
            n_cols = k
        elif k != n_cols:
            return line_start, rows, lines - 1, BAD_COUNT, n_cols, k
        rows += 1
    return pos, rows, lines, OK, n_cols, 0


@njit(cache=True, nogil=True)
def _piece_bounds(buf, pos, end, piece_bytes):
    """Cut ``buf[pos:end]`` at line breaks into pieces of about ``piece_bytes``.

    Returns (m + 1,) int64 offsets: piece k is ``buf[b[k]:b[k + 1]]`` and ends just after a
    ``\\n``; ``b[m]`` is just after the last ``\\n`` before ``end`` (the unfinished last line
    is left out). ``m`` is 0 when the range holds no newline.
    """
    stop = end
    while stop > pos and buf[stop - 1] != 10:
        stop -= 1
    n = max((stop - pos) // max(piece_bytes, 1), 1)
    bounds = np.empty(n + 1, np.int64)
    bounds[0] = pos
    m = 0
    for k in range(1, n + 1):
        q = stop if k == n else max(pos + k * piece_bytes, bounds[m])
        while q < stop and buf[q - 1] != 10:
            q += 1
        if q > bounds[m]:
            m += 1
            bounds[m] = q
    return bounds[:m + 1]


@njit(cache=True, nogil=True)
def _count_newlines(buf, start, stop):
    """Number of ``\\n`` bytes in ``buf[start:stop]`` (an upper bound on the rows there)."""
    n = 0
    for i in range(start, stop):
        if buf[i] == 10:    # a branch, not a bool sum: 5x faster (numba vectorises it)
            n += 1
    return n


_POOL = None


def _parse_threads() -> int:
    if PARSE_THREADS is not None:
        return max(int(PARSE_THREADS), 1)
    import numba
    return max(int(numba.config.NUMBA_NUM_THREADS), 1)


def _pool(threads):
    """The module's thread pool (created on first use, grown when more threads are asked)."""
    global _POOL
    if _POOL is None or _POOL._max_workers < threads:
        from concurrent.futures import ThreadPoolExecutor
        _POOL = ThreadPoolExecutor(max_workers=threads, thread_name_prefix="scanreel-parse")
    return _POOL


_SINK_POOL = None


def _sink_pool():
    """One thread that runs the readers' sinks in order, beside the parsing (see :meth:`NumericText.read_rows`)."""
    global _SINK_POOL
    if _SINK_POOL is None:
        from concurrent.futures import ThreadPoolExecutor
        _SINK_POOL = ThreadPoolExecutor(max_workers=1, thread_name_prefix="scanreel-sink")
    return _SINK_POOL


def _looks_binary(head: bytes) -> bool:
    """True when a file's first bytes are not plain text (NUL or many control bytes)."""
    if not head:
        return False
    if b"\x00" in head:
        return True
    control = sum(1 for b in head if b < 32 and b not in (9, 10, 13))
    return control > len(head) // 100


class NumericText:
    """Sequential reader of numeric lines from a text file, one byte chunk in memory at a time.

    Parameters
    ----------
    path : str or Path
    format_name : str
        Used in messages ("PTS", "PTX", ...).
    start : int
        Byte offset to start at (e.g. after a PLY header).
    chunk_bytes : int
    decimal_comma : bool
        Read ``,`` as the decimal mark.
    progress : callable(fraction: float, message: str), optional
        Called with the fraction of the file read so far after every chunk
        (:mod:`addon.core.progress`).

    Attributes
    ----------
    line : int
        Number of lines consumed so far; the next line is ``line + 1`` (1-based, counted from
        ``first_line``).
    """

    def __init__(self, path, format_name, start=0, first_line=0, chunk_bytes=None,
                 decimal_comma=False, progress=None):
        self.path = str(path)
        self.progress = progress
        self.decimal_comma = bool(decimal_comma)
        self.format_name = format_name
        self.size = os.path.getsize(self.path)
        self.file = open(self.path, "rb")
        self.file.seek(start)
        self.buf = np.empty(chunk_bytes or CHUNK_BYTES, np.uint8)
        self.pos = 0
        self.end = 0
        self.eof = False
        self.line = first_line
        self._fill()
        if start == 0 and _looks_binary(self.buf[:min(self.end, 4096)].tobytes()):
            self.close()
            raise ScanFormatError(self.path, f"this is a binary file, not ASCII {format_name} text")
        if start == 0 and self.buf[:3].tobytes() == b"\xef\xbb\xbf":
            self.pos = 3  # UTF-8 byte-order mark written by some Windows tools

    def close(self):
        self.file.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False

    def _fill(self) -> bool:
        """Move the unparsed tail to the front and read more; False at end of file."""
        if self.eof:
            return False
        tail = self.end - self.pos
        if tail >= len(self.buf):
            # A single line longer than the whole buffer: grow it.
            self.buf = np.concatenate([self.buf, np.empty(len(self.buf), np.uint8)])
        if tail:
            self.buf[:tail] = self.buf[self.pos:self.end]
        view = memoryview(self.buf)[tail:]
        got = self.file.readinto(view)
        self.pos, self.end = 0, tail + got
        if self.progress is not None and self.size:
            self.progress(min(self.file.tell() / self.size, 1.0), f"reading {self.format_name}")
        if got == 0:
            self.eof = True
            # A last line without a newline is still waiting: one more parse, now final.
            return tail > 0
        return True

    def at_end(self) -> bool:
        """True when only blank lines remain."""
        while True:
            while self.pos < self.end and self.buf[self.pos] in (32, 9, 13, 10):
                if self.buf[self.pos] == 10:
                    self.line += 1
                self.pos += 1
            if self.pos < self.end:
                return False
            if not self._fill():
                return True

    def skip_comment_lines(self) -> int:
        """Skip lines starting with ``#`` or ``//`` (CloudCompare writes ``//X Y Z ...`` headers).

        Returns the number of lines skipped.
        """
        skipped = 0
        while not self.at_end():
            head = self.buf[self.pos:self.pos + 2].tobytes()
            if not (head.startswith(b"#") or head == b"//"):
                break
            while True:
                newline = np.flatnonzero(self.buf[self.pos:self.end] == 10)
                if len(newline):
                    self.pos += int(newline[0]) + 1
                    break
                self.pos = self.end
                if not self._fill():
                    break
            self.line += 1
            skipped += 1
        return skipped

    def _parse_pieces(self, out, n_cols):
        """Parse whole lines of the buffer on several threads into ``out`` (k, w) float64.

        Takes the pieces from ``self.pos`` on while their newline counts fit ``out``, parses them
        at once, and keeps the leading run of pieces that parsed cleanly, their rows moved
        together past any blank lines. Returns (pos after the kept pieces, rows, lines); the
        sequential parse goes on from there (and reports an error, if a piece had one).
        """
        threads = _parse_threads()
        piece = PIECE_BYTES
        if threads < 2 or self.end - self.pos < 2 * piece:
            return self.pos, 0, 0
        buf = self.buf
        bounds = _piece_bounds(buf, self.pos, self.end, piece)
        m = len(bounds) - 1
        if m < 2:
            return self.pos, 0, 0
        pool = _pool(threads)
        counts = list(pool.map(lambda k: _count_newlines(buf, bounds[k], bounds[k + 1]), range(m)))
        offsets = []
        room = len(out)
        used = 0
        for c in counts:
            if used + c > room:
                break
            offsets.append(used)
            used += c
        take = len(offsets)
        if take < 2:
            return self.pos, 0, 0
        decimal_comma = self.decimal_comma

        def parse(k):
            a, c = offsets[k], counts[k]
            # each piece ends just after a newline: the kernel without end-of-range tests
            return _parse_lines(buf, bounds[k], bounds[k + 1], False, out[a:a + c], c, n_cols,
                                decimal_comma)

        results = list(pool.map(parse, range(take)))
        pos, rows, lines = self.pos, 0, 0
        for k, (end, got, consumed, status, _, _) in enumerate(results):
            if status != OK or end != bounds[k + 1]:
                break
            if rows != offsets[k] and got:
                out[rows:rows + got] = out[offsets[k]:offsets[k] + got]
            rows += got
            lines += consumed
            pos = end
        return pos, rows, lines

    def _bad_line_text(self, pos) -> str:
        stop = pos
        limit = min(self.end, pos + 200)
        while stop < limit and self.buf[stop] != 10:
            stop += 1
        return self.buf[pos:stop].tobytes().decode("latin-1").strip()

    def read_rows(self, n_rows, n_cols=0, *, width=None, what="point", sink=None, block_rows=1 << 18):
        """Parse the next ``n_rows`` non-blank lines (fewer only at end of file).

        Parameters
        ----------
        n_rows : int
            Lines wanted; ``-1`` reads to the end of the file.
        n_cols : int
            Tokens every line must have, 0 to take the count of the first line.
        width : int, optional
            Columns to keep (default ``n_cols``, or 32 when detecting).
        what : str
            Name of a row in messages ("point", "header").
        sink : callable(block (k, width) float64, row0 int, n_cols int), optional
            Receives the parsed blocks one at a time instead of collecting them, so a caller can
            convert them into its final arrays and let each block go.
        block_rows : int
            Rows per block handed to ``sink``. With several parse threads the sink runs on its
            own thread, one block at a time and in order, while the next block is parsed (its
            copy into the final arrays was a fifth of a PTS read, on one core); its error, if
            any, is raised before any parse error of a later line, as a sequential read would.

        Returns
        -------
        values : (k, width) float64 or None
            The rows (None when ``sink`` is given).
        n_cols : int
            Tokens per line.
        """
        to_end = n_rows < 0
        if width is None:
            width = n_cols if n_cols else 32
        block_cap = block_rows if to_end else min(block_rows, max(n_rows, 1))
        overlap = sink is not None and _parse_threads() > 1 and (to_end or n_rows > block_cap)
        pending = []            # the sink call in flight (at most one)

        def drain():
            if pending:
                pending.pop().result()          # re-raises the sink's error

        def hand_over(block, row0, cols):
            if not overlap:
                sink(block, row0, cols)
                return
            drain()
            pending.append(_sink_pool().submit(sink, block, row0, cols))

        try:
            values, n_cols = self._read_rows(n_rows, n_cols, width, what, sink, hand_over,
                                             block_cap, overlap)
        except BaseException:
            # an error of the rows before (raised by the sink) comes first, as in a sequential read
            drain()
            raise
        drain()
        return values, n_cols

    def _read_rows(self, n_rows, n_cols, width, what, sink, hand_over, block_cap, overlap):
        """:meth:`read_rows`'s loop; ``hand_over`` passes full blocks to the sink."""
        to_end = n_rows < 0
        total = 0
        blocks = []
        out = np.empty((block_cap, width), np.float64)
        # the sink may still read the last block handed over: parse into the other buffer
        spare = np.empty_like(out) if overlap else None
        filled = 0
        while to_end or total < n_rows:
            want = block_cap - filled
            if not to_end:
                want = min(want, n_rows - total)
            if n_cols:
                # Whole pieces on several threads first; the sequential kernel below finishes the
                # chunk (its last piece, the unfinished line) and reports any error.
                pos, rows, lines = self._parse_pieces(out[filled:filled + want], n_cols)
                self.pos = pos
                self.line += lines
                filled += rows
                total += rows
                want -= rows
            # Until the column count is known, one line: then the pieces can start.
            single = n_cols == 0 and want > 1 and self.end - self.pos >= 2 * PIECE_BYTES
            pos, rows, lines, status, cols, bad_cols = _parse_block(
                self.buf, self.pos, self.end, self.eof, out[filled:], 1 if single else want, n_cols,
                self.decimal_comma)
            if status != OK:
                line = self.line + lines + 1
                text = self._bad_line_text(pos)
                if status == NON_FINITE:
                    msg = f"non-finite value (overflows float64) in {what} line {text!r}"
                elif status == BAD_TOKEN:
                    lower = text.lower()
                    if "nan" in lower or "inf" in lower:
                        msg = f"non-finite value (NaN or inf) in {what} line {text!r}"
                    else:
                        msg = f"non-numeric token in {what} line {text!r}"
                else:
                    msg = (f"{what} line has {bad_cols} values, expected {cols} like the lines before "
                           f"({text!r})")
                raise ScanFormatError(self.path, msg, line=line)
            if n_cols == 0 and rows:
                n_cols = cols
            self.pos = pos
            self.line += lines
            filled += rows
            total += rows
            if single and rows == 1:
                continue
            if filled == block_cap or (not to_end and total == n_rows):
                if sink is not None:
                    hand_over(out[:filled, :n_cols or width], total - filled, n_cols)
                    if overlap:
                        out, spare = spare, out
                else:
                    blocks.append(out[:filled])
                    out = np.empty((block_cap, width), np.float64)
                filled = 0
                continue
            if not self._fill():
                break
        if filled:
            if sink is not None:
                hand_over(out[:filled, :n_cols or width], total - filled, n_cols)
            else:
                blocks.append(out[:filled])
        if n_cols and width > n_cols:
            blocks = [b[:, :n_cols] for b in blocks]
        if sink is not None:
            return None, n_cols
        if not blocks:
            return np.empty((0, n_cols or width), np.float64), n_cols
        values = blocks[0] if len(blocks) == 1 else np.concatenate(blocks)
        return values, n_cols

    def read_line(self, n_cols=0, what="header"):
        """Parse one non-blank line; returns (values (k,) float64) or None at end of file."""
        values, _ = self.read_rows(1, n_cols, width=64 if n_cols == 0 else n_cols, what=what)
        if len(values) == 0:
            return None
        return values[0]


_PAIRS = np.frombuffer("".join("%02d" % k for k in range(100)).encode(), np.uint8).copy()


@njit(cache=True, nogil=True)
def _format_block(values, decimals, out):
    """Write rows of ``values`` as text: column j with ``decimals[j]`` digits after the point.

    Digits are produced two at a time from a 100-entry table (half the integer divisions).
    Returns the number of bytes written to ``out``, or -1 if a value is out of range
    (non-finite or too large for the int64 fixed-point path).
    """
    pairs = _PAIRS
    p = 0
    digits = np.empty(24, np.uint8)
    n_cols = values.shape[1]
    scales = np.empty(n_cols, np.int64)
    for j in range(n_cols):
        scales[j] = 1
        for _ in range(decimals[j]):
            scales[j] *= 10
    for i in range(values.shape[0]):
        for j in range(n_cols):
            x = values[i, j]
            d = decimals[j]
            scale = scales[j]
            if not abs(x) * scale < 9.0e18:  # also catches NaN and inf
                return -1
            # Split before scaling: |x| - floor(|x|) is exact, so only the fraction is rounded.
            ax = abs(x)
            whole_f = np.floor(ax)
            whole = np.int64(whole_f)
            frac = np.int64(np.rint((ax - whole_f) * scale))
            if frac >= scale:
                frac -= scale
                whole += 1
            if x < 0 and (whole != 0 or frac != 0):
                out[p] = 45
                p += 1
            # Integer part, least significant pair first into `digits`, then reversed.
            k = 0
            while whole >= 100:
                r = whole % 100
                whole //= 100
                digits[k] = pairs[2 * r + 1]
                digits[k + 1] = pairs[2 * r]
                k += 2
            if whole >= 10:
                digits[k] = pairs[2 * whole + 1]
                digits[k + 1] = pairs[2 * whole]
                k += 2
            else:
                digits[k] = 48 + whole
                k += 1
            for m in range(k - 1, -1, -1):
                out[p] = digits[m]
                p += 1
            if d > 0:
                out[p] = 46
                p += 1
                m = d
                while m >= 2:
                    r = frac % 100
                    frac //= 100
                    out[p + m - 1] = pairs[2 * r + 1]
                    out[p + m - 2] = pairs[2 * r]
                    m -= 2
                if m == 1:
                    out[p] = 48 + frac % 10
                p += d
            out[p] = 32 if j + 1 < n_cols else 10
            p += 1
    return p


def format_rows(values: np.ndarray, decimals) -> bytes:
    """Rows of ``values`` (k, c) as ASCII lines, column j fixed-point with ``decimals[j]`` digits.

    Matches ``"%.{d}f"`` except in exact-halfway rounding cases (last digit off by one) and for
    negative zero, which is written ``0``. Falls back to ``%``-formatting when a scaled value
    does not fit an int64 (beyond about 10^12 with 6 decimals). About 20x faster than Python formatting.
    """
    values = np.ascontiguousarray(values, dtype=np.float64)
    if values.ndim != 2:
        raise ValueError("format_rows needs a (k, c) array")
    decimals = np.asarray(decimals, dtype=np.int64)
    out = np.empty(values.size * (22 + int(decimals.max(initial=0))) + 1, np.uint8)
    n = _format_block(values, decimals, out)
    if n < 0:
        fmt = " ".join(f"%.{int(d)}f" for d in decimals) + "\n"
        return ((fmt * len(values)) % tuple(values.ravel().tolist())).encode("ascii")
    return out[:n].tobytes()
