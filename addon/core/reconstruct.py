"""Scan -> mesh -> simplified mesh: the one chain the film, the Mesh and the Simplify operators
share.

:func:`reconstruct` triangulates a scan set (:func:`addon.core.scanmesh.mesh_scan_set`), carries
the per-point attributes onto the vertices through ``birth_vertex``, and (when ``target_ratio``
< 1) simplifies the mesh with the quadric cost (:func:`addon.core.simplify.simplify`), carrying
the attributes again. Pure numpy: no bpy.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np


@dataclass
class Reconstruction:
    """A mesh made from a scan set.

    positions : (n, 3) float64, common frame (the scan set's coordinates)
    triangles : (m, 3) int32
    birth_vertex : (n,) int32, index in ``scan_set.positions`` of each vertex
    attributes : dict ``colors`` (n, 3) / ``intensity`` (n,) when the scan set has them
    n_meshed : triangles before simplification
    """

    positions: np.ndarray
    triangles: np.ndarray
    birth_vertex: np.ndarray
    attributes: dict = field(default_factory=dict)
    n_meshed: int = 0
    mesh_seconds: float = 0.0
    simplify_seconds: float = 0.0


#: fewer triangles than this per point: the mesher could not surface the scan (a format test
#: file's single scan line, scattered fragments); a film then shows the points as well
SURFACE_TRIANGLES_PER_POINT = 0.25


def surfaced(rec: Reconstruction, n_points: int) -> bool:
    """Whether the mesh covers the scan: at least :data:`SURFACE_TRIANGLES_PER_POINT` triangles
    (before simplification) per point. A surface through ``n`` grid points has about ``2 n``."""
    return rec.n_meshed >= SURFACE_TRIANGLES_PER_POINT * max(int(n_points), 1)


def scan_attributes(scan_set) -> dict:
    """The scan set's per-point attributes that a mesh carries: ``colors``, ``intensity``."""
    attrs = {}
    if scan_set.colors is not None:
        attrs["colors"] = scan_set.colors
    if scan_set.intensity is not None:
        attrs["intensity"] = scan_set.intensity
    return attrs


def reconstruct(scan_set, target_ratio: float = 1.0, name: str = "scan", method: str = "quadric",
                mesh_options: dict | None = None, progress=None) -> Reconstruction:
    """Mesh a scan set and (when ``target_ratio`` < 1) simplify the mesh.

    Parameters
    ----------
    scan_set : ScanSet
        Not modified.
    target_ratio : float
        Fraction of the triangles kept by the simplification; 1 keeps the raw mesh.
    name : str
        Names the data in messages and errors.
    method : str
        Simplification cost (see :func:`addon.core.simplify.simplify`).
    mesh_options : dict or None
        Keyword arguments for :func:`addon.core.scanmesh.mesh_scan_set`.
    progress : callable(str) or None
        Gets one line after meshing and one after simplifying.

    Returns
    -------
    Reconstruction
    """
    from .scanmesh import mesh_scan_set
    from .simplify import simplify

    if not 0.0 < target_ratio <= 1.0:
        raise ValueError(f"{name}: target ratio must be in (0, 1], got {target_ratio}")
    say = progress or (lambda message: None)
    t0 = time.perf_counter()
    positions, triangles, birth = mesh_scan_set(scan_set, **(mesh_options or {}))[:3]
    mesh_seconds = time.perf_counter() - t0
    say(f"meshed {name}: {len(triangles):,} triangles ({mesh_seconds:.1f} s)")
    attrs = {k: v[birth] for k, v in scan_attributes(scan_set).items()}
    n_meshed = len(triangles)
    simplify_seconds = 0.0
    if target_ratio < 1.0:
        t0 = time.perf_counter()
        from . import warmup

        # a script that started the simplifier's compile in a child process before reading
        # (render/movie.py does) waits for it here, so this call loads the kernels from numba's
        # cache instead of compiling them again; nothing to wait for otherwise
        warmup.wait_for_background(timeout=600)
        positions, triangles, birth2 = simplify(positions, triangles, target_ratio=target_ratio,
                                                method=method, attributes=dict(attrs), what=name)[:3]
        attrs = {k: v[birth2] for k, v in attrs.items()}
        birth = birth[birth2]
        simplify_seconds = time.perf_counter() - t0
        say(f"simplified {name}: {n_meshed:,} -> {len(triangles):,} triangles ({simplify_seconds:.1f} s)")
    return Reconstruction(positions, triangles, np.asarray(birth, np.int32), attrs, n_meshed,
                          mesh_seconds, simplify_seconds)
