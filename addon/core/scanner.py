"""Terrestrial laser scanner simulator: panoramic range images of a triangle mesh.

A station sits at ``origin`` with its local frame turned by ``yaw`` about z. It fires one pulse per
cell of a (rows, columns) grid: column ``j`` is azimuth ``az0 + j * step_az`` (counter-clockwise
about local +z from local +x), row ``i`` is elevation ``el0 + i * step_el`` (row 0 lowest, as in
PTX). Each pulse is ray cast against the ground-truth triangles through a uniform grid
(:func:`addon.core.spatial_grid.build_grid`; Amanatides & Woo 1987 3D-DDA, Möller & Trumbore 1997
ray/triangle test) in a small numba kernel, parallel over pulses. Everything after the cast is numpy over flat arrays:

* range noise, Gaussian along the ray, ``sigma(r) = sigma_0 + (sigma_25 - sigma_0) * r / 25``
  (linear in range; default 2 mm at 0 m and 20 mm at 25 m, the seed paper's HDS 3000 setting);
* returns outside ``[min_range, max_range]`` are lost;
* dropouts: the return survives with probability ``1 - exp(-(s / dropout_signal)^2)``, where
  the received signal is ``s = reflectivity * |cos(incidence)| * 25 / r`` (default
  ``dropout_signal`` 0.08). Dark, far or grazing surfaces (the seed paper's chairs) lose points:
  the seats (reflectivity 0.02) lose about a quarter of their points, walls 0.04 %;
* intensity ``reflectivity * (0.6 + 0.4 |cos(incidence)|) / (1 + (r / 150)^2)`` plus 1 % noise,
  clipped to 0..1. Other surfaces stay below 0.7 (+ noise), so marker spheres (reflectivity 1; found by
  :func:`addon.core.register.find_markers`)
  stand out above 0.8 wherever they face the scanner;
* colour: the material's sRGB colour under a soft overhead light (ambient 0.45 + 0.55 Lambert),
  with 3 % multiplicative and 3-level additive noise, as the scanner's camera would see it.

Rays that hit nothing (open sky) and lost returns are simply absent from the scan; each kept
point records its grid cell ``row * columns + column`` so PTX can write the gaps as ``0 0 0``.
The result is a :class:`~addon.core.scanset.ScanSet` in the common frame with one structured
:class:`~addon.core.scanset.Scan` per station (pose = yaw about z, then the origin), plus the
noise-free hits for tests and accuracy scoring. Deterministic for a given ``seed``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
from numba import njit, prange

from .mesh import check_positions, check_triangles
from .scanset import Scan, ScanSet
from .spatial_grid import TriangleGrid, build_grid


@dataclass(frozen=True)
class Station:
    """A scanner set-up: ``name``, ``origin`` (3,) in metres (common frame) and ``yaw`` in degrees."""

    name: str
    origin: tuple
    yaw: float = 0.0

    def pose(self) -> np.ndarray:
        """(4, 4) float64 local -> common: rotation by ``yaw`` about z, then the origin."""
        a = math.radians(self.yaw)
        pose = np.eye(4)
        pose[:2, :2] = [[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]]
        pose[:3, 3] = self.origin
        return pose


@dataclass(frozen=True)
class ScannerSettings:
    """Scanner parameters (angles in degrees, distances in metres).

    ``step`` is the angular step of both azimuth and elevation unless ``step_elevation`` is set.
    Azimuth covers ``azimuth_range`` (half-open: 0..360 gives no duplicate column), elevation the
    closed ``elevation_range`` (HDS 3000: 360 x 270 degrees; below -50 the tripod hides the floor).
    """

    step: float = 0.2
    step_elevation: float | None = None
    azimuth_range: tuple = (0.0, 360.0)
    elevation_range: tuple = (-50.0, 90.0)
    min_range: float = 1.0
    max_range: float = 100.0
    sigma_0: float = 0.002
    sigma_25: float = 0.020
    dropout_signal: float = 0.08
    intensity_noise: float = 0.01
    color_noise: float = 0.03

    def grid(self):
        """Azimuths (columns,) and elevations (rows,) in radians."""
        step_el = self.step if self.step_elevation is None else self.step_elevation
        if not (0.001 <= self.step <= 45 and 0.001 <= step_el <= 45):
            raise ValueError(f"angular step must be in [0.001, 45] degrees, got {self.step}, {step_el}")
        a0, a1 = self.azimuth_range
        e0, e1 = self.elevation_range
        if not (a0 < a1 <= a0 + 360):
            raise ValueError(f"azimuth range must be increasing and at most 360 degrees, got {a0}..{a1}")
        if not (-90 <= e0 < e1 <= 90):
            raise ValueError(f"elevation range must be increasing within -90..90 degrees, got {e0}..{e1}")
        if not (0 <= self.min_range < self.max_range):
            raise ValueError(f"range limits must satisfy 0 <= min < max, got {self.min_range}..{self.max_range}")
        if self.sigma_0 < 0 or self.sigma_25 < 0:
            raise ValueError("range noise sigma must be >= 0")
        n_az = max(1, int(round((a1 - a0) / self.step)))
        n_el = max(1, int(math.floor((e1 - e0) / step_el + 1e-9)) + 1)
        azimuths = np.radians(a0 + self.step * np.arange(n_az))
        elevations = np.radians(e0 + step_el * np.arange(n_el))
        return azimuths, elevations

    def sigma(self, ranges):
        """Range noise standard deviation (metres) at ``ranges`` (metres)."""
        return self.sigma_0 + (self.sigma_25 - self.sigma_0) * np.asarray(ranges) / 25.0


def step_for_points(n_points_per_station: int, azimuth_range=(0.0, 360.0),
                    elevation_range=(-50.0, 90.0)) -> float:
    """Angular step (degrees) whose grid has about ``n_points_per_station`` cells."""
    if n_points_per_station < 4:
        raise ValueError(f"need at least 4 points per station, got {n_points_per_station}")
    area = (azimuth_range[1] - azimuth_range[0]) * (elevation_range[1] - elevation_range[0])
    return math.sqrt(area / n_points_per_station)


# --------------------------------------------------------------------------------------------
# Ray casting through the triangle grid (addon.core.spatial_grid)


@njit(cache=True, parallel=True)
def _cast(origin, rotation, azimuths, elevations, t_min, t_max, v0, e1, e2, lo, cell, dims,
          cell_start, cell_items, out_t, out_tri):
    """Cast one ray per (elevation row, azimuth column); results in column-major order.

    Ray ``k = column * rows + row`` (PTX line order). ``out_t`` (k,) float64 gets the hit
    distance (inf: none), ``out_tri`` (k,) int32 the triangle (-1: none). Directions are unit
    vectors ``rotation @ (cos el cos az, cos el sin az, sin el)``.
    """
    n_rows = elevations.shape[0]
    n_cols = azimuths.shape[0]
    for k in prange(n_rows * n_cols):
        col = k // n_rows
        row = k - col * n_rows
        ce = math.cos(elevations[row])
        lx = ce * math.cos(azimuths[col])
        ly = ce * math.sin(azimuths[col])
        lz = math.sin(elevations[row])
        d0 = rotation[0, 0] * lx + rotation[0, 1] * ly + rotation[0, 2] * lz
        d1 = rotation[1, 0] * lx + rotation[1, 1] * ly + rotation[1, 2] * lz
        d2 = rotation[2, 0] * lx + rotation[2, 1] * ly + rotation[2, 2] * lz
        t, tri = _trace(origin[0], origin[1], origin[2], d0, d1, d2, t_min, t_max, v0, e1, e2,
                        lo, cell, dims, cell_start, cell_items)
        out_t[k] = t
        out_tri[k] = tri


@njit(cache=True, inline="always")
def _trace(o0, o1, o2, d0, d1, d2, t_min, t_max, v0, e1, e2, lo, cell, dims, cell_start, cell_items):
    """Nearest hit of one ray with t in (t_min, t_max): (t, triangle) or (inf, -1)."""
    inf = math.inf
    # Clip the ray to the grid box (slab test).
    t0 = t_min
    t1 = t_max
    o = (o0, o1, o2)
    d = (d0, d1, d2)
    for a in range(3):
        lo_a = lo[a]
        hi_a = lo[a] + dims[a] * cell
        if abs(d[a]) < 1e-300:
            if o[a] < lo_a or o[a] > hi_a:
                return inf, -1
        else:
            ta = (lo_a - o[a]) / d[a]
            tb = (hi_a - o[a]) / d[a]
            if ta > tb:
                ta, tb = tb, ta
            if ta > t0:
                t0 = ta
            if tb < t1:
                t1 = tb
    if t0 > t1:
        return inf, -1
    # Starting cell and DDA state per axis.
    ix = min(max(int((o0 + d0 * t0 - lo[0]) / cell), 0), dims[0] - 1)
    iy = min(max(int((o1 + d1 * t0 - lo[1]) / cell), 0), dims[1] - 1)
    iz = min(max(int((o2 + d2 * t0 - lo[2]) / cell), 0), dims[2] - 1)
    sx = 1 if d0 > 0 else -1
    sy = 1 if d1 > 0 else -1
    sz = 1 if d2 > 0 else -1
    nx = inf if d0 == 0 else (lo[0] + (ix + (sx > 0)) * cell - o0) / d0
    ny = inf if d1 == 0 else (lo[1] + (iy + (sy > 0)) * cell - o1) / d1
    nz = inf if d2 == 0 else (lo[2] + (iz + (sz > 0)) * cell - o2) / d2
    dx = inf if d0 == 0 else cell / abs(d0)
    dy = inf if d1 == 0 else cell / abs(d1)
    dz = inf if d2 == 0 else cell / abs(d2)
    best_t = t1
    best_tri = -1
    while True:
        c = (ix * dims[1] + iy) * dims[2] + iz
        for p in range(cell_start[c], cell_start[c + 1]):
            tri = cell_items[p]
            # Möller-Trumbore, two-sided.
            a0 = e1[tri, 0]
            a1 = e1[tri, 1]
            a2 = e1[tri, 2]
            b0 = e2[tri, 0]
            b1 = e2[tri, 1]
            b2 = e2[tri, 2]
            p0 = d1 * b2 - d2 * b1
            p1 = d2 * b0 - d0 * b2
            p2 = d0 * b1 - d1 * b0
            det = a0 * p0 + a1 * p1 + a2 * p2
            if abs(det) < 1e-18:
                continue
            inv = 1.0 / det
            s0 = o0 - v0[tri, 0]
            s1 = o1 - v0[tri, 1]
            s2 = o2 - v0[tri, 2]
            u = (s0 * p0 + s1 * p1 + s2 * p2) * inv
            if u < 0.0 or u > 1.0:
                continue
            q0 = s1 * a2 - s2 * a1
            q1 = s2 * a0 - s0 * a2
            q2 = s0 * a1 - s1 * a0
            v = (d0 * q0 + d1 * q1 + d2 * q2) * inv
            if v < 0.0 or u + v > 1.0:
                continue
            t = (b0 * q0 + b1 * q1 + b2 * q2) * inv
            if t > t_min and t < best_t:
                best_t = t
                best_tri = tri
        # A hit inside this cell cannot be beaten by later cells.
        exit_t = min(nx, ny, nz)
        if best_tri >= 0 and best_t <= exit_t:
            break
        if exit_t > t1:
            break
        if nx <= ny and nx <= nz:
            ix += sx
            if ix < 0 or ix >= dims[0]:
                break
            nx += dx
        elif ny <= nz:
            iy += sy
            if iy < 0 or iy >= dims[1]:
                break
            ny += dy
        else:
            iz += sz
            if iz < 0 or iz >= dims[2]:
                break
            nz += dz
    if best_tri < 0:
        return inf, -1
    return best_t, best_tri


def cast_rays(grid: TriangleGrid, origin, rotation, azimuths, elevations, t_min=1e-6, t_max=1e30):
    """Cast a station's panorama of rays.

    Parameters
    ----------
    grid : TriangleGrid
    origin : (3,) float
        Ray origin (common frame).
    rotation : (3, 3) float
        Local -> common rotation applied to the local directions.
    azimuths : (columns,) float, elevations : (rows,) float
        Radians.
    t_min, t_max : float
        Only hits with ``t_min < t < t_max`` count.

    Returns
    -------
    t : (columns * rows,) float64
        Hit distance along the unit ray, ``inf`` for no hit, in column-major (PTX) order
        ``k = column * rows + row``.
    triangle : (columns * rows,) int32
        Hit triangle, -1 for none.
    """
    azimuths = np.ascontiguousarray(azimuths, dtype=np.float64)
    elevations = np.ascontiguousarray(elevations, dtype=np.float64)
    n = len(azimuths) * len(elevations)
    out_t = np.empty(n, np.float64)
    out_tri = np.empty(n, np.int32)
    _cast(np.asarray(origin, dtype=np.float64), np.ascontiguousarray(rotation, dtype=np.float64),
          azimuths, elevations, float(t_min), float(t_max), grid.v0, grid.e1, grid.e2, grid.lo,
          grid.cell, grid.dims, grid.cell_start, grid.cell_items, out_t, out_tri)
    return out_t, out_tri


# --------------------------------------------------------------------------------------------
# The simulator


@dataclass
class Simulation:
    """A simulated multi-station scan and its ground truth.

    Attributes
    ----------
    scan_set : ScanSet
        Measured points (common frame), colours (n, 3) uint8, intensity (n,) float32, one
        structured Scan per station in station order.
    true_positions : (n, 3) float64
        Noise-free hit of each point's pulse on the ground-truth mesh.
    triangle_ids : (n,) int32
        Ground-truth triangle each pulse hit.
    stations : list of Station
    settings : ScannerSettings
    timings : dict
        Seconds spent per phase (``grid``, ``cast``, ``points``).
    """

    scan_set: ScanSet
    true_positions: np.ndarray
    triangle_ids: np.ndarray
    stations: list
    settings: ScannerSettings
    timings: dict = field(default_factory=dict)


def simulate_scans(positions, triangles, reflectivity, colors, stations, settings=None, *,
                   seed: int = 0, light=(0.3, -0.2, 1.0), progress=None, grid=None,
                   source: str = "simulated") -> Simulation:
    """Scan a triangle mesh from several stations.

    Parameters
    ----------
    positions : (n, 3) float
        Ground-truth vertices (common frame, metres).
    triangles : (m, 3) int
        Ground-truth triangles.
    reflectivity : (m,) float
        Laser reflectivity 0..1 per triangle.
    colors : (m, 3) uint8
        sRGB colour per triangle.
    stations : sequence of Station
    settings : ScannerSettings, optional
    seed : int
        Seeds the noise and dropouts (station ``k`` uses the stream ``(seed, k)``).
    light : (3,) float
        Direction towards the light used to shade colours.
    progress : callable(fraction: float, message: str), optional
        Called after each block of columns (:mod:`addon.core.progress`).
    grid : TriangleGrid, optional
        A grid already built over the same triangles (saves its build time).

    Returns
    -------
    Simulation
    """
    settings = settings or ScannerSettings()
    azimuths, elevations = settings.grid()
    positions = check_positions(positions, "scanned mesh")
    triangles = check_triangles(triangles, len(positions), "scanned mesh").astype(np.int64)
    if len(triangles) == 0:
        raise ValueError("scanned mesh: cannot scan zero triangles")
    reflectivity = np.asarray(reflectivity, dtype=np.float64)
    colors = np.asarray(colors)
    if reflectivity.shape != (len(triangles),) or colors.shape != (len(triangles), 3):
        raise ValueError(f"need one reflectivity and one colour per triangle ({len(triangles)}), got "
                         f"{reflectivity.shape} and {colors.shape}")
    if not stations:
        raise ValueError("need at least one scanner station")
    for station in stations:
        if not np.isfinite(np.asarray(station.origin, dtype=np.float64)).all() or len(station.origin) != 3:
            raise ValueError(f"station {station.name!r}: origin must be 3 finite numbers, got {station.origin}")
    names = [s.name for s in stations]
    if len(set(names)) != len(names):
        raise ValueError(f"station names must be unique, got {names}")
    timings = {"grid": 0.0, "cast": 0.0, "points": 0.0}
    t = time.perf_counter()
    if grid is None:
        grid = build_grid(positions, triangles)
    timings["grid"] = time.perf_counter() - t
    normals = np.cross(grid.e1, grid.e2)
    normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-300)
    light = np.asarray(light, dtype=np.float64)
    light = light / np.linalg.norm(light)
    shade = 0.45 + 0.55 * np.abs(normals @ light)                   # two-sided soft light
    base_rgb = colors.astype(np.float32) * shade[:, None].astype(np.float32)

    n_rows, n_cols = len(elevations), len(azimuths)
    block = max(1, 400_000 // n_rows)                               # columns per progress step
    n_steps = len(stations) * math.ceil(n_cols / block)
    parts, truths, tri_ids, scans = [], [], [], []
    cursor = 0
    step = 0
    for k, station in enumerate(stations):
        pose = station.pose()
        origin = pose[:3, 3]
        rng = np.random.default_rng([seed, k])
        station_parts = []
        for c0 in range(0, n_cols, block):
            t = time.perf_counter()
            hit_t, hit_tri = cast_rays(grid, origin, pose[:3, :3], azimuths[c0:c0 + block], elevations,
                                       t_min=1e-6, t_max=settings.max_range + 1.0)
            timings["cast"] += time.perf_counter() - t
            t = time.perf_counter()
            station_parts.append(_returns(hit_t, hit_tri, c0, n_rows, n_cols, origin, pose, azimuths,
                                          elevations, normals, reflectivity, base_rgb, settings, rng))
            timings["points"] += time.perf_counter() - t
            step += 1
            if progress is not None:
                progress(step / n_steps, f"station {station.name}: {min(c0 + block, n_cols)}/{n_cols} columns")
        joined = [np.concatenate(a) for a in zip(*station_parts)]
        measured, truth, tri, rgb, intensity, cells = joined
        parts.append((measured, rgb, intensity))
        truths.append(truth)
        tri_ids.append(tri)
        scans.append(Scan(station.name, pose, origin.copy(), cursor, cursor + len(measured),
                          (n_rows, n_cols), cells))
        cursor += len(measured)
    scan_set = ScanSet(np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts]),
                       np.concatenate([p[2] for p in parts]), None, scans, source,
                       {"simulator": "scanreel", "seed": seed, "angular_step_deg": settings.step,
                        "sigma_0_m": settings.sigma_0, "sigma_25_m": settings.sigma_25})
    scan_set.validate()
    return Simulation(scan_set, np.concatenate(truths), np.concatenate(tri_ids), list(stations),
                      settings, timings)


def _returns(hit_t, hit_tri, c0, n_rows, n_cols, origin, pose, azimuths, elevations, normals,
             reflectivity, base_rgb, settings, rng):
    """Turn one block of cast results into measured points (all numpy, no per-point Python)."""
    k = np.flatnonzero((hit_tri >= 0) & (hit_t >= settings.min_range) & (hit_t <= settings.max_range))
    col = k // n_rows + c0
    row = k % n_rows
    ranges = hit_t[k]
    tri = hit_tri[k]
    ce = np.cos(elevations[row])
    local = np.stack([ce * np.cos(azimuths[col]), ce * np.sin(azimuths[col]), np.sin(elevations[row])], 1)
    directions = local @ pose[:3, :3].T
    cos_i = np.abs(np.einsum("ij,ij->i", directions, normals[tri]))
    refl = reflectivity[tri]
    # Received signal falls with reflectivity, incidence and range; weak returns are lost.
    signal = refl * cos_i * (25.0 / np.maximum(ranges, 1e-9))
    survive = rng.random(len(k)) < -np.expm1(-(signal / settings.dropout_signal) ** 2)
    noise = rng.standard_normal(len(k)) * settings.sigma(ranges)
    intensity_noise = rng.standard_normal(len(k)) * settings.intensity_noise
    color_gain = 1.0 + settings.color_noise * rng.standard_normal(len(k))
    color_add = rng.integers(-3, 4, size=(len(k), 3), dtype=np.int8)
    keep = survive
    ranges, tri, directions = ranges[keep], tri[keep], directions[keep]
    truth = origin + directions * ranges[:, None]
    measured = origin + directions * (ranges + noise[keep])[:, None]
    intensity = refl[keep] * (0.6 + 0.4 * cos_i[keep]) / (1.0 + (ranges / 150.0) ** 2)
    intensity = np.clip(intensity + intensity_noise[keep], 0.0, 1.0).astype(np.float32)
    rgb = base_rgb[tri] * color_gain[keep, None].astype(np.float32) + color_add[keep]
    rgb = np.clip(np.rint(rgb), 0, 255).astype(np.uint8)
    cells = (row[keep] * n_cols + col[keep]).astype(np.int64)
    return measured, truth, tri.astype(np.int32), rgb, intensity, cells
