"""Atomic file writes: a file appears under its final name complete, or not at all.

Every writer in ScanReel (scan and mesh files, the demo cache, camera-path JSON, film frames,
contact sheets, film metadata) goes through one of these two context managers:

* :func:`atomic_open` opens a temporary file for the caller to write into;
* :func:`atomic_path` hands out a temporary *path* for writers that open the file themselves
  (pye57, Blender's ``render.render(write_still=True)``, ffmpeg).

The procedure is the same for both: write to a temporary name **in the same folder** (so the final
rename never crosses file systems), flush and ``fsync`` it, then ``os.replace`` it onto the final
name (atomic on POSIX and Windows, replacing any old file). If the block raises (any exception,
``KeyboardInterrupt`` included), the temporary file is removed and the final name is untouched.

The temporary name is ``.{stem}.part-{pid}{suffix}``: hidden, unique per process (two processes
writing the same file do not clobber each other's partial file), and with the final suffix kept,
so tools that pick a format by extension (Blender's image writer, ffmpeg) still see it. Cleaning
up after a killed process is the caller's business: :func:`partial_paths` lists such leftovers.
"""

from __future__ import annotations

import contextlib
import os
from pathlib import Path


def temporary_path(path) -> Path:
    """The temporary name :func:`atomic_open` and :func:`atomic_path` use for ``path``."""
    path = Path(path)
    return path.with_name(f".{path.stem}.part-{os.getpid()}{path.suffix}")


def partial_paths(path) -> list[Path]:
    """Temporary files left next to ``path`` by writers of any process (e.g. a killed render)."""
    path = Path(path)
    return sorted(path.parent.glob(f".{path.stem}.part-*{path.suffix}"))


@contextlib.contextmanager
def _replacing(path, sync_written_file: bool):
    """Yield the temporary path; on success (optionally fsync it and) rename it onto ``path``."""
    path = Path(path)
    tmp = temporary_path(path)
    try:
        yield tmp
        if not tmp.is_file():
            raise FileNotFoundError(f"{path}: the writer did not produce {tmp.name}")
        if sync_written_file:
            with open(tmp, "rb") as f:
                os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


@contextlib.contextmanager
def atomic_path(path):
    """Context manager yielding a temporary path (str) to write; renamed onto ``path`` on success.

    Parameters
    ----------
    path : str or Path
        Final name. Its folder must exist.

    Raises
    ------
    FileNotFoundError
        When the block finishes without having written the temporary file.
    """
    with _replacing(path, sync_written_file=True) as tmp:
        yield str(tmp)


@contextlib.contextmanager
def atomic_open(path, mode: str = "wb", encoding: str | None = None):
    """Context manager yielding a file object open on a temporary name; see the module docstring.

    Parameters
    ----------
    path : str or Path
        Final name. Its folder must exist.
    mode : {"wb", "w"}
        Binary or text.
    encoding : str, optional
        For text mode (default UTF-8).
    """
    if mode not in ("wb", "w"):
        raise ValueError(f"atomic_open mode must be 'wb' or 'w', got {mode!r}")
    if mode == "w" and encoding is None:
        encoding = "utf-8"
    with _replacing(path, sync_written_file=False) as tmp:
        with open(tmp, mode, encoding=encoding) as f:
            yield f
            f.flush()
            os.fsync(f.fileno())


def write_bytes(path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically."""
    with atomic_open(path, "wb") as f:
        f.write(data)


def write_text(path, text: str, encoding: str = "utf-8") -> None:
    """Write ``text`` to ``path`` atomically."""
    with atomic_open(path, "w", encoding=encoding) as f:
        f.write(text)
