"""Coordinate systems of georeferenced scans: linear units and EPSG codes from OGC WKT or GeoTIFF keys.

LAS/LAZ files name their coordinate system either as WKT (VLR 2112; WKT1 as written by GDAL and
ESRI, or WKT2) or as GeoTIFF keys (VLRs 34735-34737). Survey data in North America is often in
feet: international feet (0.3048 m) or US survey feet (1200/3937 m). Blender works in metres, so
:func:`convert_to_metres` scales x, y by the horizontal unit and z by the vertical unit (the
horizontal one when the file names none, as LAS readers such as PDAL assume).

The WKT is parsed into a small tree of ``(KEYWORD, [arguments])`` nodes; only units and
authority codes are read from it. No reprojection is done (that needs PROJ).

References: OGC 01-009 (WKT1), OGC 18-010r7 (WKT2:2019), OGC 19-008r4 (GeoTIFF 1.1: key and
unit codes), ASPRS LAS 1.4 R15 section 2.5 (coordinate reference system VLRs).
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

#: GeoTIFF / EPSG linear unit codes -> (name, metres per unit).
LINEAR_UNITS = {
    9001: ("metre", 1.0),
    9002: ("foot", 0.3048),
    9003: ("US survey foot", 1200.0 / 3937.0),
    9005: ("Clarke's foot", 0.3047972654),
    9036: ("kilometre", 1000.0),
}
#: GeoTIFF keys read here.
PROJECTED_CS_TYPE, PROJ_LINEAR_UNITS, PROJ_LINEAR_UNIT_SIZE = 3072, 3076, 3077
GEOGRAPHIC_TYPE, VERTICAL_CS_TYPE, VERTICAL_UNITS = 2048, 4096, 4099
USER_DEFINED = 32767

_PROJECTED = ("PROJCS", "PROJCRS", "PROJECTEDCRS")
_VERTICAL = ("VERT_CS", "VERTCRS", "VERTICALCRS")
_UNIT = ("UNIT", "LENGTHUNIT")
_AUTHORITY = ("AUTHORITY", "ID")
_TOKEN = re.compile(r'\s*(?:"((?:[^"]|"")*)"|([\[\](),])|([^\s\[\](),"]+))')


@dataclass
class CoordinateSystem:
    """What a scan file says about its coordinate system.

    horizontal, vertical : (name, metres per unit) or None
        Linear units of x/y and of z; None when unknown or angular (geographic x/y in degrees).
    vertical_assumed : bool
        The file names no vertical unit and ``vertical`` is the horizontal one.
    wkt : str or None
        The coordinate system as WKT, as found in the file.
    epsg : int or None
        EPSG code of the whole system (or of its projected part) when the file gives one.
    """

    horizontal: tuple | None = None
    vertical: tuple | None = None
    vertical_assumed: bool = False
    wkt: str | None = None
    epsg: int | None = None

    def as_metadata(self) -> dict:
        return {"crs_wkt": self.wkt, "crs_epsg": self.epsg,
                "horizontal_unit": self.horizontal, "vertical_unit": self.vertical,
                "vertical_unit_assumed": self.vertical_assumed}


def parse_wkt(text: str):
    """Parse WKT into nested ``(KEYWORD, [args])`` tuples; args are str, float or nodes.

    Raises ValueError on text that is not WKT (unbalanced brackets, stray symbols).
    """
    text = text.strip().rstrip("\x00").strip()
    tokens = []
    pos = 0
    while pos < len(text):
        m = _TOKEN.match(text, pos)
        if not m or m.end() == pos:
            raise ValueError(f"not WKT near {text[pos:pos + 20]!r}")
        pos = m.end()
        if m.group(1) is not None:
            tokens.append(("str", m.group(1).replace('""', '"')))
        elif m.group(2) is not None:
            tokens.append(("sym", m.group(2)))
        else:
            tokens.append(("word", m.group(3)))
    if not tokens:
        raise ValueError("empty WKT")

    def node(i):
        kind, word = tokens[i]
        if kind != "word":
            raise ValueError(f"WKT: expected a keyword, found {word!r}")
        if i + 1 >= len(tokens) or tokens[i + 1][1] not in ("[", "("):
            try:
                return float(word), i + 1
            except ValueError:
                return word, i + 1
        args = []
        i += 2
        while True:
            if i >= len(tokens):
                raise ValueError("WKT: missing closing bracket")
            kind, value = tokens[i]
            if kind == "sym" and value in "])":
                return (word.upper(), args), i + 1
            if kind == "sym" and value == ",":
                i += 1
            elif kind == "str":
                args.append(value)
                i += 1
            elif kind == "word":
                child, i = node(i)
                args.append(child)
            else:
                raise ValueError(f"WKT: unexpected {value!r}")

    root, end = node(0)
    if end != len(tokens) or not isinstance(root, tuple):
        raise ValueError("WKT: text after the coordinate system")
    return root


def _children(node, keywords):
    return [a for a in node[1] if isinstance(a, tuple) and a[0] in keywords]


def _find(node, keywords):
    """First node (depth first, the node itself included) whose keyword is in ``keywords``."""
    if node[0] in keywords:
        return node
    for child in node[1]:
        if isinstance(child, tuple) and (found := _find(child, keywords)) is not None:
            return found
    return None


def _linear_unit(node):
    """(name, metres) of a CRS node: its own UNIT, else the unit of its first AXIS (WKT2)."""
    units = _children(node, _UNIT)
    if not units:
        for axis in _children(node, ("AXIS",)):
            units = _children(axis, _UNIT)
            if units:
                break
    if not units:
        return None
    args = units[0][1]
    if len(args) < 2 or not isinstance(args[0], str) or not isinstance(args[1], float):
        return None
    return args[0], args[1]


def _epsg(node):
    for auth in _children(node, _AUTHORITY):
        args = auth[1]
        if len(args) >= 2 and str(args[0]).upper() == "EPSG":
            try:
                return int(float(args[1]))
            except ValueError:
                return None
    return None


def from_wkt(wkt: str) -> CoordinateSystem:
    """Units and EPSG code from WKT1 or WKT2 text (see :class:`CoordinateSystem`)."""
    root = parse_wkt(wkt)
    projected = _find(root, _PROJECTED)
    vertical_node = _find(root, _VERTICAL)
    horizontal = _linear_unit(projected) if projected is not None else None
    vertical = _linear_unit(vertical_node) if vertical_node is not None else None
    epsg = _epsg(root)
    if epsg is None and projected is not None and vertical_node is None:
        epsg = _epsg(projected)
    cs = CoordinateSystem(horizontal, vertical, False, wkt.strip().rstrip("\x00"), epsg)
    return _assume_vertical(cs)


def from_geokeys(keys: dict, doubles=()) -> CoordinateSystem:
    """Units and EPSG code from GeoTIFF keys.

    keys : {key id: value} with SHORT values (``tiff_tag_location`` 0) or, for double-valued keys,
    the index into ``doubles`` (the GeoDoubleParams values).
    """
    cs = CoordinateSystem()
    code = keys.get(PROJ_LINEAR_UNITS)
    if code in LINEAR_UNITS:
        cs.horizontal = LINEAR_UNITS[code]
    elif code == USER_DEFINED and PROJ_LINEAR_UNIT_SIZE in keys:
        cs.horizontal = ("user-defined unit", float(doubles[keys[PROJ_LINEAR_UNIT_SIZE]]))
    code = keys.get(VERTICAL_UNITS)
    if code in LINEAR_UNITS:
        cs.vertical = LINEAR_UNITS[code]
    projected = keys.get(PROJECTED_CS_TYPE)
    if projected and projected != USER_DEFINED:
        cs.epsg = int(projected)
    elif keys.get(GEOGRAPHIC_TYPE) not in (None, USER_DEFINED) and PROJECTED_CS_TYPE not in keys:
        cs.epsg = int(keys[GEOGRAPHIC_TYPE])
    return _assume_vertical(cs)


def _assume_vertical(cs):
    if cs.vertical is None and cs.horizontal is not None:
        cs.vertical, cs.vertical_assumed = cs.horizontal, True
    return cs


def convert_to_metres(positions: np.ndarray, cs: CoordinateSystem) -> bool:
    """Scale (n, 3) float64 ``positions`` in place from the file's units to metres.

    Returns True if anything was scaled (a unit other than the metre is known for x/y or z).
    """
    done = False
    if cs.horizontal is not None and cs.horizontal[1] != 1.0:
        positions[:, :2] *= cs.horizontal[1]
        done = True
    if cs.vertical is not None and cs.vertical[1] != 1.0:
        positions[:, 2] *= cs.vertical[1]
        done = True
    return done


def unit_scale(cs: CoordinateSystem) -> tuple[float, float, float]:
    """Metres per file unit along x, y, z (1 where the unit is unknown)."""
    h = cs.horizontal[1] if cs.horizontal is not None else 1.0
    v = cs.vertical[1] if cs.vertical is not None else 1.0
    return (h, h, v)
