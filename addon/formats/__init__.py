"""Scan file readers and writers: bytes <-> :class:`addon.core.scanset.ScanSet`. No bpy here.

``read(path, **options)`` picks the reader from the file extension and then applies the common
options (subsampling, crop box, maximum range); ``write(path, scan_set)`` writes binary PLY, PTS
or PTX. Format libraries (pye57, laspy) are imported only by the reader that needs them.
"""

from __future__ import annotations

from pathlib import Path

from .errors import ScanFormatError
from .filters import apply_options, recentre_offset

__all__ = ["ScanFormatError", "read", "write", "READERS", "WRITERS", "apply_options",
           "recentre_offset", "supported_extensions", "scan_file_problem", "read_bounds"]

#: extension -> (module, function)
READERS = {
    ".pts": ("pts", "read_pts"),
    ".ptx": ("ptx", "read_ptx"),
    ".e57": ("e57", "read_e57"),
    ".ply": ("ply", "read_ply"),
    ".conf": ("ply", "read_conf"),
    ".las": ("las", "read_las"),
    ".laz": ("las", "read_las"),
    ".xyz": ("xyz", "read_xyz"),
    ".txt": ("xyz", "read_xyz"),
    ".csv": ("xyz", "read_xyz"),
}

WRITERS = {
    ".ply": ("ply", "write_ply"),
    ".pts": ("pts", "write_pts"),
    ".ptx": ("ptx", "write_ptx"),
}

#: Options handled by :func:`apply_options` after reading (the rest go to the reader).
FILTER_OPTIONS = ("every_nth", "random_fraction", "voxel_size", "crop_min", "crop_max",
                  "max_range", "seed", "up_axis")


def supported_extensions() -> tuple[str, ...]:
    return tuple(READERS)


def _function(table, path, kind):
    from importlib import import_module

    ext = Path(path).suffix.lower()
    if ext not in table:
        known = " ".join(sorted(table))
        raise ScanFormatError(path, f"unknown {kind} extension {ext or '(none)'!r}; use one of {known}")
    module_name, func_name = table[ext]
    module = import_module(f".{module_name}", __name__)
    return getattr(module, func_name)


def read(path, **options):
    """Read a scan file into a :class:`~addon.core.scanset.ScanSet`.

    Parameters
    ----------
    path : str or Path
        ``.pts .ptx .e57 .ply .conf .las .laz .xyz .txt .csv``.
    every_nth : int, optional
        Keep every n-th point of each station (1 keeps all).
    random_fraction : float, optional
        Keep this fraction of the points, chosen at random with ``seed``.
    voxel_size : float, optional
        Keep one point (the first in file order) per cubic voxel of this edge length.
    crop_min, crop_max : (3,) float, optional
        Keep points inside this axis-aligned box of the common frame.
    max_range : float, optional
        Drop points farther than this from their station's scanner origin.
    seed : int, optional
        Random seed for ``random_fraction`` (default 0, so imports are repeatable).
    up_axis : str, optional
        The file axis that points up: "Z" (default, no change), "Y", "X", "-Z", "-Y", "-X",
        or "auto" (the axis the stations turn about, :func:`addon.core.up_axis.turntable_up_axis`:
        "Y" for the Stanford bunny's turntable; where they say nothing, for PLY and point lists,
        the side a compact object rests on, :func:`addon.core.up_axis.resting_up_axis`; PTX, E57,
        PTS and LAS come from levelled scanners and keep Z). Points, normals and station poses are turned
        so that it becomes +Z, before the crop box (which is in the turned frame).
    progress : callable(fraction: float, message: str), optional
        Called with the fraction done (0..1) while reading, for a progress bar
        (:mod:`addon.core.progress`); the last call has 1.0.
    **options
        Passed to the reader (e.g. ``columns=``/``delimiter=`` for XYZ, ``scans=`` for E57).
        An option that neither the filters nor this file's reader take is a ValueError naming
        it and the file (so a misspelling is never silently ignored).

    Returns
    -------
    ScanSet

    Raises
    ------
    ScanFormatError
        (a ValueError) for a missing, unreadable or malformed file; the message names the file
        and the line or element.
    ValueError
        For an unknown option.
    """
    path = str(path)
    if not Path(path).is_file():
        raise ScanFormatError(path, "file not found")
    filters = {k: options.pop(k) for k in FILTER_OPTIONS if k in options}
    reader = _function(READERS, path, "scan file")
    accepted = reader_options(reader)
    progress = options.get("progress")
    if progress is not None and "progress" not in accepted:
        options.pop("progress")          # a reader that reports nothing still gets the final 1.0
    unknown = sorted(set(options) - set(accepted))
    if unknown:
        valid = sorted(set(accepted) | set(FILTER_OPTIONS) | {"progress"})
        raise ValueError(f"{path}: unknown read option{'s' if len(unknown) > 1 else ''} "
                         f"{', '.join(map(repr, unknown))} for {Path(path).suffix.lower()} files; "
                         f"valid options: {', '.join(valid)}")
    scan_set = reader(path, **options)
    if progress is not None:
        progress(1.0, "read")
    kept = apply_options(scan_set, **filters)
    if kept.n_points == 0 and scan_set.n_points > 0:
        raise ScanFormatError(path, _emptied_message(scan_set, filters))
    return kept


def _emptied_message(scan_set, filters) -> str:
    """Why the options left no point: which option, and where the points are (file units)."""
    import numpy as np

    lo, hi = scan_set.positions.min(axis=0), scan_set.positions.max(axis=0)
    span = f"the points lie in {np.round(lo, 3).tolist()} .. {np.round(hi, 3).tolist()} (file units)"
    which = []
    if filters.get("crop_min") is not None or filters.get("crop_max") is not None:
        which.append(f"the crop box {list(filters.get('crop_min') or ())} .. "
                     f"{list(filters.get('crop_max') or ())}")
    if filters.get("max_range") is not None:
        which.append(f"the maximum range {filters['max_range']:g} from each scanner")
    reason = " and ".join(which) or "the subsampling options"
    return f"{reason} removed all {scan_set.n_points:,} points; {span}"



#: extensions that other programs (and Blender's own importers) use for things that are not scans
AMBIGUOUS_EXTENSIONS = (".ply", ".txt", ".csv")


def scan_file_problem(path) -> str | None:
    """Why ``path`` is not a scan that :func:`read` should take, or None if it looks like one.

    Only ``.ply``, ``.txt`` and ``.csv`` are looked into (their header or first lines, at most
    64 KiB): a PLY with faces is a mesh (Blender's own PLY importer's file), a text file whose first
    rows are not 3 or more numbers is not a point list. Every other supported extension is a scan.
    Used by drag and drop, which must leave other files to Blender's importers.
    """
    ext = Path(path).suffix.lower()
    if ext not in READERS:
        return f"{Path(path).name}: not a scan file ScanReel reads"
    if ext not in AMBIGUOUS_EXTENSIONS:
        return None
    try:
        if ext == ".ply":
            from .ply import _read_header
            elements = _read_header(str(path))[1]
            faces = [e for e in elements if e.name == "face" and e.count > 0]
            return f"{Path(path).name}: a mesh (it has faces), not a scan" if faces else None
        with open(path, "rb") as f:
            head = f.read(1 << 16)
    except (OSError, ValueError) as exc:
        return str(exc)
    import re

    lines = head.decode("latin-1").splitlines()
    if len(head) == 1 << 16:
        lines = lines[:-1]                  # the last line may be cut off
    rows = [r.strip() for r in lines if r.strip() and not r.strip().startswith(("#", "//"))][:6]
    numeric = [r for r in rows
               if sum(1 for t in re.split(r"[\s,;]+", r) if _is_number(t)) >= 3
               and all(_is_number(t) for t in re.split(r"[\s,;]+", r) if t)]
    # A header line may come first; the other sampled rows must all be numbers.
    if not numeric or len(numeric) < len(rows) - 1:
        return f"{Path(path).name}: not a point list (its first lines are not rows of x y z numbers)"
    return None


def _is_number(token: str) -> bool:
    try:
        float(token)
        return True
    except ValueError:
        return False


def read_bounds(path, convert_units=True):
    """The scan's bounding box ``(lo, hi)`` ((3,) float64 each) from the file's header alone, in
    the units :func:`read` gives, or None where the format keeps no bounds (only LAS/LAZ do)."""
    if Path(path).suffix.lower() not in (".las", ".laz"):
        return None
    try:
        import laspy
        import numpy as np

        from . import georef
        from .las import coordinate_system

        with laspy.open(str(path)) as reader:
            lo = np.asarray(reader.header.mins, np.float64)
            hi = np.asarray(reader.header.maxs, np.float64)
            cs = coordinate_system(str(path), list(reader.header.vlrs))
    except Exception:  # a bad file is reported by read(), not here
        return None
    if convert_units:
        scale = np.asarray(georef.unit_scale(cs))
        lo, hi = lo * scale, hi * scale
    return lo, hi


def reader_options(reader) -> tuple[str, ...]:
    """Names of the keyword options a reader function takes (everything after ``path``)."""
    import inspect

    return tuple(name for name, p in inspect.signature(reader).parameters.items()
                 if p.kind is inspect.Parameter.KEYWORD_ONLY)


def write(path, scan_set, **options):
    """Write a scan set as binary PLY (``.ply``), PTS (``.pts``) or PTX (``.ptx``).

    ``options`` go to the writer (``offset=`` adds a recentring offset back in float64 for PLY
    and PTS). The target is written under a temporary name and renamed when complete.
    """
    writer = _function(WRITERS, str(path), "export")
    writer(str(path), scan_set, **options)
