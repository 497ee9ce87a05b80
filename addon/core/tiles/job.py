"""The tiled job: mesh, cut and simplify one tile (:func:`process_tile`), stitch the tiles' results
(:func:`stitch`) and the whole job on one machine with resume (:func:`run_tiled`).

A tile's result file carries its job's fingerprint (:func:`job_fingerprint`), so a resumed job
reuses only the results that the same job on the same tiles made.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import time
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .store import DEFAULT_MARGIN, MANIFEST, TileStore, split_scan_set, tile_name

#: Width of the seam band in rings of faces around the border vertices: the tiles leave the
#: border strip dense, and the seam pass needs room on both sides to bring it to the target.
SEAM_RINGS = 3
#: With ``final="global"`` (the default) each tile simplifies only to this multiple of the target
#: ratio, and :func:`stitch` makes the last collapses over the stitched mesh at once: the collapses
#: that decide where detail stays then compete for one budget by error, as in memory. With every
#: tile at the ratio itself (``final="seam"``) flat tiles keep as many faces as detailed ones.
#: 300 k demo, 8 m tiles, 10 %, RMS against the theatre: in memory 8.24 mm, global 9.09 mm
#: (53.7 s), seam 11.19 mm (84.5 s; the tiles simplify further). The price is memory: that pass
#: holds this multiple of the output in the simplifier.
GLOBAL_FACTOR = 2.0


@dataclass
class TileResult:
    """One tile's simplified mesh (see :func:`process_tile`); arrays as in the result file."""

    key: tuple
    n_points: int
    n_meshed: int
    n_faces: int
    n_locked: int
    seconds: float
    path: str
    host: str = ""
    notes: list = field(default_factory=list)


def result_path(store_folder, key, out_folder=None) -> Path:
    return Path(out_folder or Path(store_folder) / "results") / f"{tile_name(key)}.npz"


def job_fingerprint(store_folder, target_ratio: float, mesh_options: dict | None, method: str,
                    final: str) -> str:
    """What makes a tile's result: the tile store (its manifest) and the job's settings, as text.

    A result file carries it, so a resumed job reuses only results that the same job on the
    same tiles made; any other file is made again.
    """
    manifest = (Path(store_folder) / MANIFEST).read_bytes()
    return json.dumps({"store": hashlib.sha256(manifest).hexdigest(), "ratio": float(target_ratio),
                       "method": method, "final": final,
                       "mesh_options": sorted((str(k), repr(v)) for k, v in (mesh_options or {}).items())},
                      sort_keys=True)


def load_result(store_folder, key, fingerprint: str, out_folder=None) -> "TileResult | None":
    """The tile's result file when it exists, is whole and was made by the job ``fingerprint``
    describes (:func:`job_fingerprint`); None otherwise (the tile must be made again)."""
    path = result_path(store_folder, key, out_folder)
    if not path.is_file():
        return None
    try:
        with np.load(path) as f:
            if "job" not in f.files or str(f["job"]) != fingerprint:
                return None
            n_faces, n_locked = len(f["triangles"]), int(f["border"].sum())
            return TileResult((int(key[0]), int(key[1])), int(f["n_points"]), int(f["n_meshed"]),
                              n_faces, n_locked, float(f["seconds"]), str(path), "", ["reused"])
    except (OSError, ValueError, KeyError, zipfile.BadZipFile):   # a torn or foreign file
        return None


def process_tile(store_folder, key, target_ratio: float = 1.0, mesh_options: dict | None = None,
                 out_folder=None, method: str = "quadric", final: str = "global") -> TileResult:
    """Mesh, cut and simplify one tile; write its result file atomically and describe it.

    ``final`` is :func:`stitch`'s: with ``"global"`` the tile is simplified to
    ``GLOBAL_FACTOR * target_ratio`` only (the stitched mesh gets the rest), with ``"seam"`` to
    ``target_ratio``.

    The result (``out_folder/tile_IX_IY.npz``, default ``store_folder/results``) holds
    ``positions`` (n, 3) float64, ``triangles`` (m, 3) int32, ``gid`` (n,) int64 (global scan
    point each vertex continues), ``border`` (n,) bool (the locked cut vertices), ``colors``
    (n, 3) uint8 / ``intensity`` (n,) float32 when the scan has them, and ``n_meshed`` (faces
    of the cell before simplification). Deterministic: the same tile gives the same file on any
    machine, so a task that is lost and redone elsewhere gives the same result.
    """
    from ..scanmesh import mesh_scan_set
    from ..simplify import simplify

    t0 = time.perf_counter()
    given_ratio = target_ratio
    store = TileStore(store_folder)
    key = (int(key[0]), int(key[1]))
    scan_set, gid = store.scan_set(key)
    notes = []
    options = dict(mesh_options or {})
    options.setdefault("fuse", store.manifest["fuse"])
    # stitch() keys vertices by the scan point they continue: the fusion's crease points
    # (new vertices born of a scan point) would merge with that point, so tiles keep every
    # vertex a scan point
    options.setdefault("split_creases", False)
    empty = (np.zeros((0, 3)), np.zeros((0, 3), np.int32), np.zeros(0, np.int32))
    try:
        positions, triangles, birth = mesh_scan_set(scan_set, **options)[:3]
    except ValueError as exc:      # a tile of sky or a handful of points: nothing to mesh
        notes.append(str(exc))
        positions, triangles, birth = empty
    raw = scan_set.positions[birth]
    triangles = np.asarray(triangles, np.int64)
    if len(triangles):
        centroid = (raw[triangles[:, 0], :2] + raw[triangles[:, 1], :2] + raw[triangles[:, 2], :2]) / 3.0
        ix, iy = store.grid.cell_of(centroid)
        keep = (ix == key[0]) & (iy == key[1])
    else:
        keep = np.zeros(0, bool)
    used_kept = np.zeros(len(positions), bool)
    used_kept[triangles[keep].ravel()] = True
    used_cut = np.zeros(len(positions), bool)
    used_cut[triangles[~keep].ravel()] = True
    border = used_kept & used_cut
    # compact to the cell's own triangles
    used = np.flatnonzero(used_kept)
    renumber = np.full(len(positions), -1, np.int64)
    renumber[used] = np.arange(len(used))
    tri = renumber[triangles[keep]].astype(np.int32)
    pos, birth, border = positions[used], birth[used], border[used]
    attrs = {}
    if scan_set.colors is not None:
        attrs["colors"] = scan_set.colors[birth]
    if scan_set.intensity is not None:
        attrs["intensity"] = scan_set.intensity[birth]
    n_meshed = len(tri)
    if final not in ("global", "seam"):
        raise ValueError(f"final must be 'global' or 'seam', got {final!r}")
    if final == "global":
        target_ratio = min(1.0, GLOBAL_FACTOR * target_ratio)
    if target_ratio < 1.0 and n_meshed >= 8 and not border.all():
        # the faces at the cut keep their density until the seam pass: the interior alone gets
        # the ratio, or it would pay for the locked strip and end coarser than the in-memory mesh
        n_touch = int(border[tri].any(axis=1).sum())
        target = int(round(target_ratio * (n_meshed - n_touch))) + n_touch
        pos, tri, b2 = simplify(pos, tri, target_count=min(target, n_meshed), method=method,
                                attributes={k: v for k, v in attrs.items() if k == "colors"},
                                locked=border, what=f"{scan_set.source}")[:3]
        birth, border = birth[b2], border[b2]
        attrs = {k: v[b2] for k, v in attrs.items()}
    out = result_path(store_folder, key, out_folder)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.stem}.{os.getpid()}.tmp.npz")
    seconds = time.perf_counter() - t0
    np.savez(tmp, positions=np.asarray(pos, np.float64), triangles=np.asarray(tri, np.int32),
             gid=gid[birth].astype(np.int64), border=border, n_meshed=np.int64(n_meshed),
             n_points=np.int64(scan_set.n_points), seconds=np.float64(seconds),
             job=np.str_(job_fingerprint(store_folder, given_ratio, mesh_options, method, final)), **attrs)
    os.replace(tmp, out)
    import socket

    return TileResult(key, scan_set.n_points, n_meshed, len(tri), int(border.sum()),
                      seconds, str(out), socket.gethostname(), notes)


@dataclass
class TiledMesh:
    """The stitched mesh; arrays as :class:`addon.core.reconstruct.Reconstruction`.

    birth_vertex : (n,) int64, global index of the input point each vertex continues.
    duplicates : faces that two tiles both made (dropped).
    conflicts : faces dropped where two tiles meshed a border edge differently
        (:func:`_resolve_conflicts`).
    """

    positions: np.ndarray
    triangles: np.ndarray
    birth_vertex: np.ndarray
    attributes: dict
    n_meshed: int
    n_seam_faces: int = 0
    duplicates: int = 0
    conflicts: int = 0
    tiles: list = field(default_factory=list)
    seconds: dict = field(default_factory=dict)


def stitch(paths, target_ratio: float = 1.0, method: str = "quadric", seam: bool = True,
           final: str = "global") -> TiledMesh:
    """Merge the tiles' result files into one mesh and simplify it to ``target_ratio``.

    Vertices with the same global index are one vertex (the locked border vertices two tiles
    share); a face two tiles both made is kept once. With ``target_ratio`` < 1:

    * ``final="global"`` (tiles from :func:`process_tile` with the same ``final``): the whole
      stitched mesh is simplified to ``target_ratio`` of all the meshed faces, borders free
      (peak memory: the simplifier on ``GLOBAL_FACTOR`` times the output);
    * ``final="seam"`` (and ``seam``): only the faces within ``SEAM_RINGS`` rings of a border
      vertex are simplified, every other vertex locked, towards ``target_ratio`` of all the
      meshed faces (peak memory: the band).
    """
    from ..simplify import simplify

    if final not in ("global", "seam"):
        raise ValueError(f"final must be 'global' or 'seam', got {final!r}")
    t0 = time.perf_counter()
    parts = [dict(np.load(p)) for p in paths]
    parts = [p for p in parts if len(p["triangles"])]
    tile_of_face = np.concatenate([np.full(len(p["triangles"]), k, np.int32) for k, p in enumerate(parts)]) \
        if parts else np.zeros(0, np.int32)
    n_meshed = int(sum(int(p["n_meshed"]) for p in parts))
    if not parts:
        raise ValueError("tiled mesh: no tile gave a triangle")
    gid_all = np.concatenate([p["gid"] for p in parts])
    border_all = np.concatenate([p["border"] for p in parts]).astype(bool)
    # Tiles share a vertex by the scan point it continues, but only a point some tile locked at
    # its cut: inside a tile the simplifier splits a vertex where fans touch into one copy per
    # fan, all continuing the same scan point, and merging those back would make the edges
    # their fans came to share non-manifold
    shared = np.isin(gid_all, gid_all[border_all])
    keys = np.where(shared, gid_all, -1 - np.arange(len(gid_all), dtype=np.int64))
    _, first, inverse = np.unique(keys, return_index=True, return_inverse=True)
    gids = gid_all[first]
    offsets = np.cumsum([0] + [len(p["gid"]) for p in parts])
    triangles = np.concatenate([inverse[p["triangles"].astype(np.int64) + o]
                                for p, o in zip(parts, offsets[:-1])])
    positions = np.concatenate([p["positions"] for p in parts])[first]
    border = np.zeros(len(gids), bool)
    border[inverse[border_all]] = True
    attributes = {}
    for name in ("colors", "intensity"):
        if all(name in p for p in parts):
            attributes[name] = np.concatenate([p[name] for p in parts])[first]
    del parts, gid_all, inverse
    # a face both tiles made is kept once, the first tile's, whichever way each tile wound it: the
    # 100 M-point run kept 13 faces twice with opposite windings (the same three vertices, all
    # but one within 5 mm of a border line), which a key up to rotation only took for two faces;
    # a surface mesh has no use for a face and its reverse (a double layer of no thickness)
    canon = np.sort(triangles, axis=1)
    order = np.lexsort((canon[:, 2], canon[:, 1], canon[:, 0]))    # stable: the first tile first
    sorted_canon = canon[order]
    repeat = np.zeros(len(order), bool)
    repeat[1:] = (sorted_canon[1:] == sorted_canon[:-1]).all(axis=1)
    del sorted_canon, canon
    unique_rows = np.sort(order[~repeat])        # the first of each repeated face stays
    duplicates = len(triangles) - len(unique_rows)
    triangles = triangles[unique_rows].astype(np.int32)
    triangles, conflicts = _resolve_conflicts(triangles, tile_of_face[unique_rows])
    seconds = {"merge": time.perf_counter() - t0}
    n_seam = 0
    if final == "global" and target_ratio < 1.0:
        t1 = time.perf_counter()
        target = int(round(target_ratio * n_meshed))
        if target < len(triangles) and len(triangles) >= 8:
            sub_attrs = {"colors": attributes["colors"]} if "colors" in attributes else None
            positions, triangles, b2 = simplify(positions, triangles, target_count=target, method=method,
                                                attributes=sub_attrs, what="tiled mesh")[:3]
            gids = gids[b2]
            attributes = {k: v[b2] for k, v in attributes.items()}
        seconds["global"] = time.perf_counter() - t1
    elif final == "seam" and seam and target_ratio < 1.0 and border.any():
        t1 = time.perf_counter()
        # the band: faces within SEAM_RINGS rings of a border vertex
        ring = border.copy()
        for _ in range(SEAM_RINGS):
            band = ring[triangles].any(axis=1)
            ring[triangles[band].ravel()] = True
        band = ring[triangles].any(axis=1)
        outside = np.zeros(len(positions), bool)
        outside[triangles[~band].ravel()] = True
        band_tri = triangles[band]
        used = np.unique(band_tri.ravel())
        renumber = np.full(len(positions), -1, np.int64)
        renumber[used] = np.arange(len(used))
        sub_tri = renumber[band_tri].astype(np.int32)
        # the simplifier sees only the band: a collapse into a vertex with faces outside it
        # could break the link condition there, so the band vertices next to those are locked too
        fixed = outside[used]
        near_fixed = np.zeros(len(used), bool)
        near_fixed[sub_tri[fixed[sub_tri].any(axis=1)].ravel()] = True
        n_seam = len(sub_tri)
        # the band's share of the target: what is left of the budget once the tiles are counted
        target = int(round(target_ratio * n_meshed)) - int((~band).sum())
        target = min(len(sub_tri), max(target, int(round(target_ratio * len(sub_tri)))))
        if target < len(sub_tri) and len(sub_tri) >= 8 and not near_fixed.all():
            sub_attrs = {"colors": attributes["colors"][used]} if "colors" in attributes else None
            p2, t2, b2 = simplify(positions[used], sub_tri, target_count=target, method=method,
                                  attributes=sub_attrs, locked=near_fixed, what="tile seams",
                                  # the band's rim loops are not holes: the faces outside fill them
                                  close_holes=0)[:3]
            keep_out = triangles[~band]
            # the seam's vertices continue old ones: outside vertices are locked, so they survive;
            # the first vertex continuing an old one takes its place, further copies (a vertex
            # split where fans touch) are appended
            old = used[b2]
            _, first_copy = np.unique(old, return_index=True)
            extra = np.ones(len(old), bool)
            extra[first_copy] = False
            n_old = len(positions)
            slot = old.copy()
            slot[extra] = n_old + np.arange(int(extra.sum()))
            alive = np.zeros(n_old + int(extra.sum()), bool)
            alive[keep_out.ravel()] = True
            alive[slot] = True
            new_index = np.full(len(alive), -1, np.int64)
            new_index[np.flatnonzero(alive)] = np.arange(int(alive.sum()))
            seam_positions = np.concatenate([positions, p2[extra]])
            seam_positions[slot] = p2
            triangles = np.concatenate([new_index[keep_out], new_index[slot][t2]]).astype(np.int32)
            positions = seam_positions[alive]
            gids = np.concatenate([gids, gids[old[extra]]])[alive]
            attributes = {k: np.concatenate([v, v[old[extra]]])[alive] for k, v in attributes.items()}
        seconds["seam"] = time.perf_counter() - t1
    return TiledMesh(positions, triangles, gids, attributes, n_meshed, n_seam, duplicates,
                     conflicts, seconds=seconds)


def _resolve_conflicts(triangles, tile_of_face):
    """Drop the faces by which two tiles meshed one border edge differently.

    Tiles estimate some per-station figures (beam spacing, noise, the angular grid) from their
    own points, so now and then two tiles cut the triangles along their border differently and
    an edge gets faces from both sides beyond the two a manifold allows. At every edge with more
    than two faces only the faces of the lowest-numbered tile there stay. Returns the kept
    triangles and the number dropped.
    """
    m = len(triangles)
    if m == 0:
        return triangles, 0
    e = np.concatenate([triangles[:, [0, 1]], triangles[:, [1, 2]], triangles[:, [2, 0]]]).astype(np.int64)
    e.sort(axis=1)
    code = e[:, 0] * (int(e.max()) + 1) + e[:, 1]
    face = np.tile(np.arange(m), 3)
    order = np.argsort(code, kind="stable")
    code, face = code[order], face[order]
    starts = np.flatnonzero(np.r_[True, code[1:] != code[:-1]])
    counts = np.diff(np.r_[starts, len(code)])
    bad = np.flatnonzero(counts > 2)
    if len(bad) == 0:
        return triangles, 0
    drop = np.zeros(m, bool)
    for g in bad:
        faces = face[starts[g]:starts[g] + counts[g]]
        tiles = tile_of_face[faces]
        drop[faces[tiles != tiles.min()]] = True
    return triangles[~drop], int(drop.sum())


def run_tiled(source, output_folder, tile_size: float, target_ratio: float = 1.0,
              margin: float = DEFAULT_MARGIN, mesh_options: dict | None = None, method: str = "quadric",
              progress=None, keep: bool = False, final: str = "global", resume: bool = False) -> TiledMesh:
    """The whole tiled job on this machine: split (unless ``source`` is a TileStore), tiles, stitch.

    source : ScanSet or TileStore. ``output_folder`` holds the tiles and results (removed
    afterwards unless ``keep``, or when ``source`` is a store made elsewhere).
    final : "global" or "seam", see :func:`stitch`.
    progress : callable(str) or None, one line per tile.
    resume : reuse the result files in ``output_folder/results`` that this same job made on
        these tiles (:func:`load_result`): a job stopped part way (a closed laptop, a killed
        process) goes on where it stopped. The results are deterministic, so the mesh is the
        same as an uninterrupted run's.
    """
    say = progress or (lambda message: None)
    t0 = time.perf_counter()
    folder = Path(output_folder)
    made = not isinstance(source, TileStore)
    store = split_scan_set(source, folder / "tiles", tile_size, margin) if made else source
    split_seconds = time.perf_counter() - t0
    results = []
    fingerprint = job_fingerprint(store.folder, target_ratio, mesh_options, method, final) if resume else ""
    for k, key in enumerate(store.keys()):
        r = load_result(store.folder, key, fingerprint, folder / "results") if resume else None
        reused = r is not None
        if r is None:
            r = process_tile(store.folder, key, target_ratio, mesh_options, folder / "results", method, final)
        results.append(r)
        say(f"tile {k + 1}/{len(store.counts)} {tile_name(key)}: {r.n_points:,} points -> "
            f"{r.n_meshed:,} -> {r.n_faces:,} faces "
            + (f"(reused, made in {r.seconds:.1f} s)" if reused else f"({r.seconds:.1f} s)"))
    mesh = stitch([r.path for r in results], target_ratio, method, final=final)
    mesh.tiles = results
    mesh.seconds["split"] = split_seconds
    mesh.seconds["tiles"] = sum(r.seconds for r in results)
    if made and not keep:
        shutil.rmtree(folder / "tiles", ignore_errors=True)
    if not keep:
        shutil.rmtree(folder / "results", ignore_errors=True)
    return mesh
