"""Camera paths: JSON flythrough definitions and their per-frame sampling, as flat arrays.

A path is a list of keyframes (frame, location, a look-at point or a rotation, lens, optional
focus distance and f-stop). :func:`sample_path` turns it into one row per film frame::

    frames (k,) int64, locations (k, 3) float64, rotations (k, 4) float64 (w, x, y, z),
    lens (k,) float64 mm, focus_distance (k,) float64 m (NaN: none), fstop (k,) float64 (NaN: none)

Coordinates are in the scan's common (registered) frame, metres, +Z up. The Blender layer
subtracts the scene's ``scanreel_offset`` before keying. Rotations use Blender's camera
convention: the camera looks down its local -Z with +Y up, so a quaternion maps camera space
to world space.

Locations and look-at targets follow a centripetal Catmull-Rom spline (alpha = 1/2), which
never forms cusps or self-intersections inside a segment (Yuksel, Schaefer & Keyser,
"Parameterization and applications of Catmull-Rom curves", CAD 2011), evaluated with the
Barry-Goldman pyramid. Given rotations are interpolated as normalised Catmull-Rom on
sign-aligned quaternions (no flips: consecutive quaternions always have a positive dot
product). The constant-speed option reparametrises the whole path by arc length, measured on
a dense polyline of the spline, so the camera covers equal distances in equal frames.

The JSON format is documented in ``camera_paths/README.md`` (schema version
:data:`SCHEMA_VERSION`). Parsing errors raise :class:`CameraPathError` (a ValueError) naming
the file, the line and the field.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .rotation import make_continuous, matrix_to_quaternions

SCHEMA_VERSION = 2
SCHEMA_VERSIONS = (1, 2)                 # version 1 files read unchanged (site coordinates only)
SCHEMA_KEY = "scanreel_camera_path"
SITE = "site"                            # coordinate spaces of schema 2, see resolve_path
BOUNDS = "bounds"
INTERPOLATIONS = ("CATMULL_ROM", "LINEAR", "CONSTANT")
WORLD_UP = np.array([0.0, 0.0, 1.0])
#: Blender's last frame (MAXFRAME in DNA_scene_types.h; the current frame may go to -MAXFRAME).
MAX_FRAME = 1048574

_KEY_FIELDS = {"frame", "location", "look_at", "rotation", "lens", "focus_distance", "fstop",
               "interpolation"}
_PATH_FIELDS = {SCHEMA_KEY, "name", "description", "fps", "frame_start", "frame_end",
                "interpolation", "constant_speed", "up", "lens", "fstop", "keyframes"}
_V2_KEY_FIELDS = {"space", "look_at_space"}
_V2_PATH_FIELDS = {"space"}


class CameraPathError(ValueError):
    """A camera path is invalid; the message names the file, the line and the field.

    Attributes
    ----------
    path : str or None
    line : int or None
        1-based line of the offending element in the JSON text, when known.
    """

    def __init__(self, message, path=None, line=None):
        self.path = None if path is None else str(path)
        self.line = line
        where = self.path or "camera path"
        if line is not None:
            where += f", line {line}"
        super().__init__(f"{where}: {message}")


@dataclass
class Keyframe:
    """One camera key. Exactly one of ``look_at`` and ``rotation`` is set."""

    frame: float
    location: np.ndarray                 # (3,) float64
    look_at: np.ndarray | None = None    # (3,) float64
    rotation: np.ndarray | None = None   # (4,) float64 unit quaternion (w, x, y, z)
    lens: float | None = None            # mm; None: the path's default
    focus_distance: float | None = None  # m; None: distance to look_at (if any)
    fstop: float | None = None
    interpolation: str | None = None     # for the segment that starts here
    space: str | None = None             # of ``location``; None: the path's space (schema 2)
    look_at_space: str | None = None     # of ``look_at``; None: the key's space


@dataclass
class CameraPath:
    """A parsed camera path (see ``camera_paths/README.md`` for the fields)."""

    keyframes: list[Keyframe]
    name: str = ""
    description: str = ""
    fps: float = 24.0
    frame_start: int | None = None       # None: first keyframe
    frame_end: int | None = None         # None: last keyframe
    interpolation: str = "CATMULL_ROM"
    constant_speed: bool = False
    up: np.ndarray = field(default_factory=lambda: WORLD_UP.copy())
    lens: float = 35.0
    fstop: float | None = None           # None: no depth of field unless a key sets one
    space: str = SITE                    # default coordinate space of the keys (schema 2)

    @property
    def is_resolved(self) -> bool:
        """True when every coordinate is in site (absolute) coordinates."""
        return self.space == SITE and all(k.space in (None, SITE) and k.look_at_space in (None, SITE)
                                          for k in self.keyframes)

    @property
    def frame_range(self) -> tuple[int, int]:
        start = self.frame_start if self.frame_start is not None else math.ceil(self.keyframes[0].frame)
        end = self.frame_end if self.frame_end is not None else math.floor(self.keyframes[-1].frame)
        return int(start), int(end)

    @property
    def use_dof(self) -> bool:
        return self.fstop is not None or any(k.fstop is not None for k in self.keyframes)


@dataclass
class CameraSamples:
    """A path sampled at every film frame (all arrays have k rows, one per frame)."""

    frames: np.ndarray          # (k,) int64
    locations: np.ndarray       # (k, 3) float64
    rotations: np.ndarray       # (k, 4) float64, unit, sign-continuous (w, x, y, z)
    lens: np.ndarray            # (k,) float64 mm
    focus_distance: np.ndarray  # (k,) float64 m, NaN where undefined
    fstop: np.ndarray           # (k,) float64, NaN where depth of field is off
    fps: float = 24.0

    @property
    def use_dof(self) -> bool:
        return bool(np.isfinite(self.fstop).any())


# --------------------------------------------------------------------------- JSON reading

def _line_of(text: str, index: int) -> int:
    return text.count("\n", 0, index) + 1


def _element_lines(text: str) -> tuple[dict, list]:
    """Lines of the top-level keys and of each keyframe object, for error messages.

    ``json`` keeps no positions, so this walks the (already valid) text once more with
    ``raw_decode``, which reports where each value ends.
    """
    decoder = json.JSONDecoder()
    ws = " \t\r\n"
    key_lines, keyframe_lines = {}, []
    i = len(text) - len(text.lstrip(ws))
    if not text.startswith("{", i):
        return key_lines, keyframe_lines
    i += 1
    while True:
        while i < len(text) and text[i] in ws + ",":
            i += 1
        if i >= len(text) or text[i] == "}":
            break
        key, i = decoder.raw_decode(text, i)
        while text[i] in ws + ":":
            i += 1
        key_lines[key] = _line_of(text, i)
        if key == "keyframes" and text[i] == "[":
            j = i + 1
            while True:
                while j < len(text) and text[j] in ws + ",":
                    j += 1
                if j >= len(text) or text[j] == "]":
                    break
                keyframe_lines.append(_line_of(text, j))
                _, j = decoder.raw_decode(text, j)
        _, i = decoder.raw_decode(text, i)
    return key_lines, keyframe_lines


def _vector(value, n, what, fail):
    if not isinstance(value, (list, tuple)) or len(value) != n or not all(
            isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
        fail(f"{what} must be a list of {n} numbers, got {json.dumps(value)[:60]}")
    out = np.asarray(value, np.float64)
    if not np.isfinite(out).all():
        fail(f"{what} must be finite")
    return out


def _number(value, what, fail, minimum=None, exclusive=True):
    # an integer too big for a float (10**400 is valid JSON) is no finite number either
    if (not isinstance(value, (int, float)) or isinstance(value, bool)
            or (isinstance(value, int) and abs(value) > 2 ** 1023) or not math.isfinite(value)):
        fail(f"{what} must be a number, got {json.dumps(value)[:60]}")
    if minimum is not None and (value <= minimum if exclusive else value < minimum):
        fail(f"{what} must be {'>' if exclusive else '>='} {minimum}, got {value}")
    return float(value)


def _space(value, what, fail):
    """A coordinate space: "site", "bounds", "station:NAME" or "marker:NAME"."""
    if isinstance(value, str):
        if value in (SITE, BOUNDS):
            return value
        kind, sep, name = value.partition(":")
        if sep and kind in ("station", "marker") and name.strip():
            return f"{kind}:{name.strip()}"
    fail(f"{what} must be \"site\", \"bounds\", \"station:NAME\" or \"marker:NAME\", "
         f"got {json.dumps(value)[:60]}")


def _interpolation(value, what, fail):
    if value not in INTERPOLATIONS:
        fail(f"{what} must be one of {', '.join(INTERPOLATIONS)}, got {json.dumps(value)}")
    return value


def parse_path(data: dict, path=None, text: str | None = None) -> CameraPath:
    """Validate a decoded JSON document and build a :class:`CameraPath`.

    Parameters
    ----------
    data : dict
        The decoded document.
    path : str or Path, optional
        File name for error messages.
    text : str, optional
        The JSON text, used only to name lines in error messages.

    Raises
    ------
    CameraPathError
        Naming the field (``keyframes[3].location``) and, when ``text`` is given, its line.
    """
    key_lines, keyframe_lines = _element_lines(text) if text else ({}, [])

    def failer(line):
        def fail(message):
            raise CameraPathError(message, path, line)
        return fail

    top = failer(1 if text else None)
    if not isinstance(data, dict):
        top("the document must be a JSON object")
    version = data.get(SCHEMA_KEY)
    if version is None:
        top(f"missing field {SCHEMA_KEY!r} (the schema version, {SCHEMA_VERSION})")
    if version not in SCHEMA_VERSIONS or isinstance(version, bool):
        failer(key_lines.get(SCHEMA_KEY))(
            f"field {SCHEMA_KEY!r}: unsupported schema version {version!r} "
            f"(this reader knows {', '.join(map(str, SCHEMA_VERSIONS))})")
    path_fields = _PATH_FIELDS | (_V2_PATH_FIELDS if version >= 2 else set())
    key_fields = _KEY_FIELDS | (_V2_KEY_FIELDS if version >= 2 else set())
    for key in data:
        if key not in path_fields:
            failer(key_lines.get(key))(f"unknown field {key!r} (known: {', '.join(sorted(path_fields))})")

    def top_field(key, convert, default):
        if key not in data:
            return default
        return convert(data[key], f"field {key!r}", failer(key_lines.get(key)))

    fps = top_field("fps", lambda v, w, f: _number(v, w, f, 0), 24.0)
    space = top_field("space", _space, SITE)
    interp = top_field("interpolation", _interpolation, "CATMULL_ROM")
    lens = top_field("lens", lambda v, w, f: _number(v, w, f, 0), 35.0)
    fstop = top_field("fstop", lambda v, w, f: _number(v, w, f, 0), None)
    up = top_field("up", lambda v, w, f: _vector(v, 3, w, f), WORLD_UP.copy())
    if np.linalg.norm(up) == 0:
        failer(key_lines.get("up"))("field 'up' must not be the zero vector")

    def frame_field(key):
        def convert(v, w, f):
            if not isinstance(v, int) or isinstance(v, bool):
                f(f"{w} must be an integer frame, got {json.dumps(v)}")
            return v
        return top_field(key, convert, None)

    frame_start, frame_end = frame_field("frame_start"), frame_field("frame_end")
    constant_speed = top_field("constant_speed", lambda v, w, f: v if isinstance(v, bool)
                               else f(f"{w} must be true or false"), False)
    for key in ("name", "description"):
        if key in data and not isinstance(data[key], str):
            failer(key_lines.get(key))(f"field {key!r} must be a string")

    raw_keys = data.get("keyframes")
    if not isinstance(raw_keys, list) or len(raw_keys) < 2:
        failer(key_lines.get("keyframes", 1 if text else None))(
            "field 'keyframes' must be a list of at least 2 keyframes")

    keyframes = []
    for k, raw in enumerate(raw_keys):
        fail = failer(keyframe_lines[k] if k < len(keyframe_lines) else key_lines.get("keyframes"))
        name = f"keyframes[{k}]"
        if not isinstance(raw, dict):
            fail(f"{name} must be an object")
        for key in raw:
            if key not in key_fields:
                fail(f"{name}: unknown field {key!r} (known: {', '.join(sorted(key_fields))})")
        for key in ("frame", "location"):
            if key not in raw:
                fail(f"{name}: missing field {key!r}")
        if ("look_at" in raw) == ("rotation" in raw):
            fail(f"{name}: give exactly one of 'look_at' and 'rotation'")
        key = Keyframe(frame=_number(raw["frame"], f"{name}.frame", fail),
                       location=_vector(raw["location"], 3, f"{name}.location", fail))
        if "space" in raw:
            key.space = _space(raw["space"], f"{name}.space", fail)
        if "look_at_space" in raw:
            key.look_at_space = _space(raw["look_at_space"], f"{name}.look_at_space", fail)
            if "look_at" not in raw:
                fail(f"{name}: 'look_at_space' needs a 'look_at'")
        if "look_at" in raw:
            key.look_at = _vector(raw["look_at"], 3, f"{name}.look_at", fail)
            own = key.space or space
            if (key.look_at_space or own) == own and np.linalg.norm(key.look_at - key.location) < 1e-9:
                fail(f"{name}.look_at coincides with its location")
        else:
            q = _vector(raw["rotation"], 4, f"{name}.rotation", fail)
            if np.linalg.norm(q) < 1e-9:
                fail(f"{name}.rotation must be a non-zero quaternion (w, x, y, z)")
            key.rotation = q / np.linalg.norm(q)
        if "lens" in raw:
            key.lens = _number(raw["lens"], f"{name}.lens", fail, 0)
        if "focus_distance" in raw:
            key.focus_distance = _number(raw["focus_distance"], f"{name}.focus_distance", fail, 0)
        if "fstop" in raw:
            key.fstop = _number(raw["fstop"], f"{name}.fstop", fail, 0)
        if "interpolation" in raw:
            key.interpolation = _interpolation(raw["interpolation"], f"{name}.interpolation", fail)
        if keyframes and key.frame <= keyframes[-1].frame:
            fail(f"{name}.frame {key.frame:g} must be greater than the previous keyframe's "
                 f"{keyframes[-1].frame:g}")
        keyframes.append(key)

    cp = CameraPath(keyframes=keyframes, name=data.get("name", ""),
                    description=data.get("description", ""), fps=fps, frame_start=frame_start,
                    frame_end=frame_end, interpolation=interp, constant_speed=constant_speed,
                    up=up / np.linalg.norm(up), lens=lens, fstop=fstop, space=space)
    start, end = cp.frame_range
    if end < start:
        failer(key_lines.get("frame_end", key_lines.get("keyframes")))(
            f"empty frame range {start}-{end}")
    # Blender's current frame stays within +-MAX_FRAME: frames past it would all render the
    # last one, and a range of 10**9 frames made every per-frame array gigabytes.
    if start < -MAX_FRAME or end > MAX_FRAME:
        key = "frame_start" if start < -MAX_FRAME else "frame_end"
        failer(key_lines.get(key, key_lines.get("keyframes")))(
            f"frame range {start}-{end} leaves Blender's frames {-MAX_FRAME}-{MAX_FRAME}")
    return cp


def read_path(path) -> CameraPath:
    """Read a camera path JSON file.

    Raises
    ------
    CameraPathError
        For a missing file, invalid JSON (with its line and column) or an invalid field.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise CameraPathError("file not found", path) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise CameraPathError(f"cannot read: {exc}", path) from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise CameraPathError(f"invalid JSON: {exc.msg} (column {exc.colno})", path, exc.lineno) from None
    except (ValueError, RecursionError) as exc:
        # an integer of more than 4300 digits, or arrays nested thousands deep
        raise CameraPathError(f"invalid JSON: {str(exc)[:120]}", path) from None
    return parse_path(data, path, text)


def path_to_dict(cp: CameraPath) -> dict:
    """The JSON document of a path (inverse of :func:`parse_path`)."""
    # Paths in site coordinates stay version 1, which older readers understand.
    v2 = cp.space != SITE or any(k.space is not None or k.look_at_space is not None for k in cp.keyframes)
    doc = {SCHEMA_KEY: SCHEMA_VERSION if v2 else 1, "name": cp.name, "fps": cp.fps}
    if cp.space != SITE:
        doc["space"] = cp.space
    if cp.description:
        doc["description"] = cp.description
    start, end = cp.frame_range
    doc.update(frame_start=start, frame_end=end, interpolation=cp.interpolation,
               constant_speed=cp.constant_speed, lens=cp.lens)
    if not np.allclose(cp.up, WORLD_UP):
        doc["up"] = [float(v) for v in cp.up]
    if cp.fstop is not None:
        doc["fstop"] = cp.fstop
    keys = []
    for k in cp.keyframes:
        frame = int(k.frame) if float(k.frame).is_integer() else float(k.frame)
        entry = {"frame": frame, "location": [round(float(v), 6) for v in k.location]}
        if k.look_at is not None:
            entry["look_at"] = [round(float(v), 6) for v in k.look_at]
        else:
            entry["rotation"] = [round(float(v), 8) for v in k.rotation]
        for name in ("lens", "focus_distance", "fstop", "interpolation", "space", "look_at_space"):
            value = getattr(k, name)
            if value is not None:
                entry[name] = round(value, 6) if isinstance(value, float) else value
        keys.append(entry)
    doc["keyframes"] = keys
    return doc


def path_to_json(cp: CameraPath) -> str:
    """The JSON text of a path, one keyframe per line (what :func:`read_path` reads back).

    Writing it to a file is :func:`addon.formats.camera_path_file.write_path` (atomic).
    """
    doc = path_to_dict(cp)
    keys = doc.pop("keyframes")
    head = json.dumps(doc, indent=2)[:-2]
    body = ",\n".join("    " + json.dumps(k) for k in keys)
    return f"{head},\n  \"keyframes\": [\n{body}\n  ]\n}}\n"


# --------------------------------------------------------------------------- relative coordinates

@dataclass
class SiteFrame:
    """What relative coordinates of schema 2 refer to, in the site (common) frame.

    lo, hi : (3,) float64, the scan's bounding box ("bounds": the unit cube maps onto it)
    stations : dict name -> (3,) float64 scanner origin ("station:NAME": offsets from it)
    markers : dict name -> (3,) float64 point ("marker:NAME": offsets from it)
    """

    lo: np.ndarray
    hi: np.ndarray
    stations: dict = field(default_factory=dict)
    markers: dict = field(default_factory=dict)

    def to_site(self, space: str, points: np.ndarray, what: str = "") -> np.ndarray:
        """(k, 3) coordinates in ``space`` -> site coordinates."""
        points = np.asarray(points, np.float64)
        if space == SITE:
            return points
        if space == BOUNDS:
            lo, hi = np.asarray(self.lo, np.float64), np.asarray(self.hi, np.float64)
            return lo + points * (hi - lo)
        kind, _, name = space.partition(":")
        table = self.stations if kind == "station" else self.markers
        if name not in table:
            known = ", ".join(sorted(table)) or "none"
            raise CameraPathError(f"{what}: no {kind} named {name!r} in this scan (known: {known})")
        return np.asarray(table[name], np.float64) + points

    def from_site(self, space: str, points: np.ndarray) -> np.ndarray:
        """Inverse of :meth:`to_site` (degenerate box axes map to 0.5)."""
        points = np.asarray(points, np.float64)
        if space == SITE:
            return points
        if space == BOUNDS:
            lo, hi = np.asarray(self.lo, np.float64), np.asarray(self.hi, np.float64)
            size = hi - lo
            return np.where(size > 0, (points - lo) / np.where(size > 0, size, 1.0), 0.5)
        return points - self.to_site(space, np.zeros(3))


def resolve_path(cp: CameraPath, site: SiteFrame) -> CameraPath:
    """The path with every location and look-at in site coordinates (a new path; ``cp`` is kept).

    Raises
    ------
    CameraPathError
        When a key names a station or marker the scan does not have.
    """
    keys = []
    for i, k in enumerate(cp.keyframes):
        own = k.space or cp.space
        what = f"{cp.name or 'camera path'}: keyframes[{i}]"
        loc = site.to_site(own, k.location, what)
        look = None if k.look_at is None else site.to_site(k.look_at_space or own, k.look_at, what)
        if look is not None and np.linalg.norm(look - loc) < 1e-9:
            raise CameraPathError(f"{what}: look_at coincides with its location on this scan")
        keys.append(Keyframe(frame=k.frame, location=loc, look_at=look, rotation=k.rotation,
                             lens=k.lens, focus_distance=k.focus_distance, fstop=k.fstop,
                             interpolation=k.interpolation))
    return CameraPath(keyframes=keys, name=cp.name, description=cp.description, fps=cp.fps,
                      frame_start=cp.frame_start, frame_end=cp.frame_end,
                      interpolation=cp.interpolation, constant_speed=cp.constant_speed,
                      up=cp.up.copy(), lens=cp.lens, fstop=cp.fstop, space=SITE)


def path_bounds(cp: CameraPath, site: SiteFrame | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Bounding box (lo, hi) of a path's sampled camera locations, in site coordinates."""
    if not cp.is_resolved:
        if site is None:
            raise CameraPathError(f"path {cp.name!r} is relative to the scan: give its site")
        cp = resolve_path(cp, site)
    loc = sample_path(cp).locations
    return loc.min(0), loc.max(0)


def outside_fraction(cp: CameraPath, site: SiteFrame, grow: float = 2.0) -> float:
    """Fraction of the path's frames whose camera lies outside the site's bounding box grown by
    ``grow`` times its diagonal on every side (a path written for another site is mostly out)."""
    resolved = cp if cp.is_resolved else resolve_path(cp, site)
    loc = sample_path(resolved).locations
    lo, hi = np.asarray(site.lo, np.float64), np.asarray(site.hi, np.float64)
    pad = grow * float(np.linalg.norm(hi - lo))
    out = ((loc < lo - pad) | (loc > hi + pad)).any(1)
    return float(out.mean()) if len(out) else 0.0


# --------------------------------------------------------------------------- rotations

#: A look-at camera's roll (turn about its view axis) faster than this, in degrees per frame,
#: is a flip, not motion: a camera passing over its target turns its "keep +Y up" right vector
#: by up to 180 degrees in one frame. Keyed motion stays below it (a steep fast pan: ~25).
SUDDEN_ROLL_PER_FRAME = 45.0
#: After a flip the camera rolls back to "+Y up" at this rate, in degrees per frame.
MAX_ROLL_PER_FRAME = 5.0


def _roll_angles(forward, previous, wanted):
    """Signed angles about ``forward`` from ``previous`` (carried onto the new view plane) to
    ``wanted``; rows (k, 3). Also returns the carried vectors (unit, or 0 where undefined)."""
    carried = previous - np.einsum("ij,ij->i", previous, forward)[:, None] * forward
    norm = np.linalg.norm(carried, axis=1, keepdims=True)
    carried = np.divide(carried, norm, out=np.zeros_like(carried), where=norm > 1e-9)
    sin = np.einsum("ij,ij->i", np.cross(carried, wanted), forward)
    cos = np.einsum("ij,ij->i", carried, wanted)
    return np.arctan2(sin, cos), carried


def _limit_roll(forward, right, frames=None):
    """Limit how fast ``right`` (k, 3; unit, modified) turns about the view axis.

    Where the wanted "+Y up" right vector turns by more than SUDDEN_ROLL_PER_FRAME per frame
    step (``frames`` (k,) gives the steps; default 1), the previous right vector is carried
    onto the new view plane (parallel transport) instead and turned towards the wanted one by
    at most MAX_ROLL_PER_FRAME per frame until it has caught up. Ordinary shots never reach
    the threshold and keep their level horizon exactly; over a target the camera turns
    smoothly instead of flipping. Sequential only from a flip until it has caught up.
    """
    k = len(right)
    if k < 2:
        return
    steps = np.ones(k - 1) if frames is None else np.maximum(np.abs(np.diff(
        np.asarray(frames, np.float64))), 1e-9)
    limit = np.radians(MAX_ROLL_PER_FRAME) * steps
    sudden = np.radians(SUDDEN_ROLL_PER_FRAME) * steps
    angle, _ = _roll_angles(forward[1:], right[:-1], right[1:])
    i = 1
    while True:
        jumps = np.flatnonzero(np.abs(angle[i - 1:]) > sudden[i - 1:])
        if not len(jumps):
            return
        i += int(jumps[0])
        while i < k:
            (a,), (carried,) = _roll_angles(forward[i:i + 1], right[i - 1:i], right[i:i + 1])
            if not carried.any():
                break
            if abs(a) <= limit[i - 1]:
                # caught up: this frame keeps its wanted right; later frames are ordinary again
                break
            turn = np.sign(a) * limit[i - 1]
            f = forward[i]
            right[i] = carried * np.cos(turn) + np.cross(f, carried) * np.sin(turn)
            i += 1
        if i >= k - 1:
            return
        angle[i:], _ = _roll_angles(forward[i + 1:], right[i:-1], right[i + 1:])
        i += 1


def look_at_quaternions(locations: np.ndarray, targets: np.ndarray, up=WORLD_UP,
                        frames=None) -> np.ndarray:
    """Camera rotations that look from ``locations`` at ``targets``, +Y as close to ``up`` as possible.

    Parameters
    ----------
    locations, targets : (k, 3) float64
    up : (3,) float64
        World up. Where a view direction is (nearly) parallel to it, the previous frame's
        camera up is used instead, so a camera passing the zenith keeps its roll.
    frames : (k,) float, optional
        The frame of each row: after a flip the roll turns by at most
        :data:`MAX_ROLL_PER_FRAME` degrees per frame (a camera passing over its target turns smoothly instead of flipping 180
        degrees in one frame; see :data:`SUDDEN_ROLL_PER_FRAME`). Default: consecutive frames.

    Returns
    -------
    (k, 4) float64 unit quaternions (w, x, y, z), sign-continuous.
    """
    locations = np.asarray(locations, np.float64).reshape(-1, 3)
    forward = np.asarray(targets, np.float64).reshape(-1, 3) - locations
    norms = np.linalg.norm(forward, axis=1, keepdims=True)
    if (norms < 1e-12).any():
        raise ValueError("a look-at target coincides with the camera location")
    forward /= norms
    up = np.broadcast_to(np.asarray(up, np.float64), forward.shape).copy()
    right = np.cross(forward, up)
    rn = np.linalg.norm(right, axis=1)
    bad = rn < 1e-6
    if bad.any():
        # Looking straight along up: borrow the neighbouring frame's up (sequential, rare).
        for i in np.flatnonzero(bad):
            j = i - 1 if i > 0 else next((j for j in range(len(bad)) if not bad[j]), None)
            fallback = np.array([0.0, 1.0, 0.0]) if j is None else np.cross(
                right[j] / max(np.linalg.norm(right[j]), 1e-12), forward[j])
            right[i] = np.cross(forward[i], fallback)
            if np.linalg.norm(right[i]) < 1e-6:
                right[i] = np.cross(forward[i], [1.0, 0.0, 0.0])
        rn = np.linalg.norm(right, axis=1)
    right /= rn[:, None]
    _limit_roll(forward, right, frames)
    cam_up = np.cross(right, forward)
    # Columns are the camera axes in world space: +X right, +Y up, +Z backwards.
    matrices = np.stack([right, cam_up, -forward], axis=2)
    return make_continuous(matrix_to_quaternions(matrices))


# --------------------------------------------------------------------------- splines

def catmull_rom(points: np.ndarray, segment: np.ndarray, u: np.ndarray, alpha: float = 0.5) -> np.ndarray:
    """Evaluate a Catmull-Rom spline through ``points``.

    Parameters
    ----------
    points : (n, d) float64, n >= 2
        Control points; the curve passes through every one.
    segment : (k,) int64 in [0, n - 2]
        Segment of each evaluation: between ``points[s]`` and ``points[s + 1]``.
    u : (k,) float64 in [0, 1]
        Position inside the segment.
    alpha : float
        0 uniform, 0.5 centripetal (no cusps), 1 chordal.

    Returns
    -------
    (k, d) float64. End segments use mirrored phantom points (zero curvature at the ends).
    """
    p = np.asarray(points, np.float64)
    if p.ndim == 1:
        p = p[:, None]
    padded = np.concatenate([2 * p[:1] - p[1:2], p, 2 * p[-1:] - p[-2:-1]])
    if alpha == 0:
        t = np.arange(len(padded), dtype=np.float64)
    else:
        d = np.linalg.norm(np.diff(padded, axis=0), axis=1) ** alpha
        d = np.maximum(d, 1e-6 * max(d.max(initial=0.0), 1e-9))
        t = np.concatenate([[0.0], np.cumsum(d)])
    s = np.asarray(segment, np.int64) + 1          # index of the segment start in padded
    p0, p1, p2, p3 = padded[s - 1], padded[s], padded[s + 1], padded[s + 2]
    t0, t1, t2, t3 = (t[s + i - 1][:, None] for i in range(4))
    tt = t1 + np.asarray(u, np.float64)[:, None] * (t2 - t1)
    # Barry-Goldman pyramid: three linear blends, then two, then one.
    a1 = ((t1 - tt) * p0 + (tt - t0) * p1) / (t1 - t0)
    a2 = ((t2 - tt) * p1 + (tt - t1) * p2) / (t2 - t1)
    a3 = ((t3 - tt) * p2 + (tt - t2) * p3) / (t3 - t2)
    b1 = ((t2 - tt) * a1 + (tt - t0) * a2) / (t2 - t0)
    b2 = ((t3 - tt) * a2 + (tt - t1) * a3) / (t3 - t1)
    return ((t2 - tt) * b1 + (tt - t1) * b2) / (t2 - t1)


def _interpolate(values: np.ndarray, segment: np.ndarray, u: np.ndarray, modes: np.ndarray,
                 alpha: float) -> np.ndarray:
    """Per-segment interpolation of key values: CATMULL_ROM, LINEAR or CONSTANT (hold)."""
    values = np.asarray(values, np.float64)
    v2 = values if values.ndim == 2 else values[:, None]
    out = catmull_rom(v2, segment, u, alpha) if len(v2) >= 2 else np.repeat(v2, len(u), 0)
    lin = modes[segment] == 1
    out[lin] = v2[segment[lin]] + u[lin, None] * (v2[segment[lin] + 1] - v2[segment[lin]])
    hold = modes[segment] == 2
    out[hold] = v2[segment[hold]]
    return out if values.ndim == 2 else out[:, 0]


def _segments_at(key_frames: np.ndarray, frames: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Segment index and in-segment position of each frame (clamped to the keyed range)."""
    f = np.clip(frames, key_frames[0], key_frames[-1])
    seg = np.clip(np.searchsorted(key_frames, f, side="right") - 1, 0, len(key_frames) - 2)
    u = (f - key_frames[seg]) / (key_frames[seg + 1] - key_frames[seg])
    return seg, np.clip(u, 0.0, 1.0)


def sample_path(cp: CameraPath, frames: np.ndarray | None = None, alpha: float = 0.5) -> CameraSamples:
    """Sample a camera path at film frames.

    Parameters
    ----------
    cp : CameraPath
    frames : (k,) int or float, optional
        Frames to evaluate; default every frame of ``cp.frame_range``. Frames outside the
        keyed range hold the first / last key.
    alpha : float
        Catmull-Rom parametrisation (0.5: centripetal).

    Returns
    -------
    CameraSamples
        With ``constant_speed`` the location moves at constant speed between the first and
        last keyframe frames; targets, rotations and lens follow the same reparametrisation
        so the view stays tied to the place, not to the time.
    """
    if not cp.is_resolved:
        raise CameraPathError(f"path {cp.name!r} has coordinates relative to the scan (space "
                              f"{cp.space!r}); resolve it against the scan first (resolve_path)")
    keys = cp.keyframes
    if frames is None:
        start, end = cp.frame_range
        frames = np.arange(start, end + 1, dtype=np.int64)
    frames = np.asarray(frames)
    kf = np.array([k.frame for k in keys], np.float64)
    modes = np.array([INTERPOLATIONS.index(k.interpolation or cp.interpolation) for k in keys], np.int64)
    locs = np.array([k.location for k in keys])

    seg, u = _segments_at(kf, frames.astype(np.float64))
    if cp.constant_speed:
        seg, u = _constant_speed(locs, kf, modes, frames.astype(np.float64), alpha)

    locations = _interpolate(locs, seg, u, modes, alpha)

    if all(k.look_at is not None for k in keys):
        targets = _interpolate(np.array([k.look_at for k in keys]), seg, u, modes, alpha)
        rotations = look_at_quaternions(locations, targets, cp.up, frames)
        auto_focus = np.linalg.norm(targets - locations, axis=1)
    else:
        # Mixed or rotation keys: turn look-at keys into rotations, then blend quaternions.
        key_q = np.empty((len(keys), 4))
        for i, k in enumerate(keys):
            key_q[i] = k.rotation if k.rotation is not None else \
                look_at_quaternions(k.location[None], k.look_at[None], cp.up)[0]
        key_q = make_continuous(key_q)
        rotations = _interpolate(key_q, seg, u, modes, alpha)
        rotations /= np.linalg.norm(rotations, axis=1, keepdims=True)
        rotations = make_continuous(rotations)
        auto_focus = np.full(len(frames), np.nan)
    key_focus = np.array([k.focus_distance if k.focus_distance is not None
                          else np.linalg.norm(k.look_at - k.location) if k.look_at is not None
                          else np.nan for k in keys])
    has_explicit = any(k.focus_distance is not None for k in keys)
    if has_explicit or (np.isnan(auto_focus).all() and np.isfinite(key_focus).any()):
        # Keys without a focus of their own borrow it from their neighbours.
        idx = np.arange(len(keys))
        known = np.isfinite(key_focus)
        filled = np.interp(idx, idx[known], key_focus[known])
        focus = _interpolate(filled, seg, u, np.where(modes == 2, 2, 1), alpha)
    else:
        focus = auto_focus
    lens = _interpolate(np.array([k.lens if k.lens is not None else cp.lens for k in keys]),
                        seg, u, np.where(modes == 2, 2, 1), alpha)
    if cp.use_dof:
        default = cp.fstop if cp.fstop is not None else next(k.fstop for k in keys if k.fstop is not None)
        fkeys = np.array([k.fstop if k.fstop is not None else default for k in keys])
        fstop = _interpolate(fkeys, seg, u, np.where(modes == 2, 2, 1), alpha)
    else:
        fstop = np.full(len(frames), np.nan)
    return CameraSamples(frames=frames.astype(np.int64) if np.all(frames == np.round(frames)) else frames,
                         locations=locations, rotations=rotations, lens=np.maximum(lens, 1.0),
                         focus_distance=focus, fstop=fstop, fps=cp.fps)


def _constant_speed(locs, kf, modes, frames, alpha, density=64):
    """(segment, u) per frame so that equal frame steps cover equal arc length.

    The spline is measured on ``density`` samples per segment; arc length is then mapped
    linearly onto the frames between the first and last keyframe.
    """
    n_seg = len(locs) - 1
    grid_u = np.linspace(0.0, 1.0, density + 1)
    seg_d = np.repeat(np.arange(n_seg), density + 1)
    u_d = np.tile(grid_u, n_seg)
    pts = _interpolate(locs, seg_d, u_d, modes, alpha)
    steps = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    steps[density::density + 1] = 0.0   # the duplicated point where segments meet
    arc = np.concatenate([[0.0], np.cumsum(steps)])
    total = arc[-1]
    if total <= 0:
        return _segments_at(kf, frames)
    f = np.clip(frames, kf[0], kf[-1])
    wanted = (f - kf[0]) / (kf[-1] - kf[0]) * total
    # Sub-sample position by linear interpolation inside the dense polyline.
    j = np.clip(np.searchsorted(arc, wanted, side="right") - 1, 0, len(arc) - 2)
    span = arc[j + 1] - arc[j]
    frac = np.where(span > 0, (wanted - arc[j]) / np.where(span > 0, span, 1), 0.0)
    seg = seg_d[j]
    u = u_d[j] + frac * np.where(seg_d[j + 1] == seg, u_d[j + 1] - u_d[j], 0.0)
    return seg, np.clip(u, 0.0, 1.0)


# --------------------------------------------------------------------------- from samples

def path_from_samples(frames, locations, rotations, lens, focus_distance=None, fstop=None,
                      fps=24.0, name="", interpolation="LINEAR") -> CameraPath:
    """A rotation-keyed path from per-frame arrays (used to export a Blender camera's animation).

    Parameters
    ----------
    frames : (k,) int
    locations : (k, 3) float64, common frame
    rotations : (k, 4) float64 quaternions (w, x, y, z)
    lens : (k,) float64 mm
    focus_distance, fstop : (k,) float64 or None
        Written only where depth of field is used (``fstop`` not None).
    """
    rotations = make_continuous(rotations)
    keys = []
    for i, f in enumerate(np.asarray(frames)):
        keys.append(Keyframe(frame=float(f), location=np.asarray(locations[i], np.float64),
                             rotation=rotations[i], lens=float(lens[i]),
                             focus_distance=None if focus_distance is None else float(focus_distance[i]),
                             fstop=None if fstop is None else float(fstop[i])))
    frames = np.asarray(frames)
    return CameraPath(keyframes=keys, name=name, fps=float(fps), frame_start=int(frames[0]),
                      frame_end=int(frames[-1]), interpolation=interpolation,
                      lens=float(np.asarray(lens)[0]))
