"""The tiled site job as a command: read a scan (or stream the demo), mesh and simplify it in
spatial tiles with :mod:`addon.core.tiles` (on a Dask cluster with ``--scheduler``), write a PLY.

It lives here, not in ``addon.core``, because it reads and writes files: the core stays pure.
"""

import shutil
import time
from pathlib import Path

from ..core.tiles import (MANIFEST, DEFAULT_MARGIN, SeamReport, TileStore, TileWriter, control_grid, run_tiled,
                          seam_check, source_stat, split_demo, split_scan_set)


def split_file(path, folder, tile_size: float, margin: float = DEFAULT_MARGIN, **options) -> TileStore:
    """Spill a scan file into tiles (:class:`addon.core.tiles.TileWriter`).

    PTS, PTX, ASCII tables, LAS/LAZ and E57 are streamed (:func:`addon.formats.stream.stream_scan`):
    the file is never whole in memory, so peak memory is a parse block plus the writer's
    per-chunk sort, whatever the file's size (E57: its largest scan). Other formats are read
    whole and split. The tiles differ from a split of the same scan in memory only in where the
    grid starts (on multiples of ``tile_size``: the extent is known only at the end); global
    point indices are the file's point order either way.
    """
    from .stream import STREAMED, stream_scan

    if Path(path).suffix.lower() not in STREAMED:
        from . import read

        scan_set = read(path, **options)
        return split_scan_set(scan_set, folder, tile_size, margin)
    writer = TileWriter(folder, None, margin, str(path), tile_size=tile_size)
    transform = stream_scan(path, writer.add, **options)
    return writer.close(intensity_transform=transform)


def _up_axis_of(up_axis) -> str:
    """The name a tile store records for ``up_axis`` (None and "auto" on a levelled scan: Z)."""
    return "Z" if up_axis is None or str(up_axis).lower() == "auto" else str(up_axis).upper()


def _split_of(folder: Path, source: str, up_axis: str = "Z") -> TileStore | None:
    """The complete tile store in ``folder`` when it was split from the file ``source`` as it is
    now (same path, size and modification time) with the same up axis; None otherwise. A split
    that stopped part way has no manifest (it is written last), so it is never taken for a
    whole one."""
    if not (folder / MANIFEST).is_file() or not Path(source).is_file():
        return None
    try:
        store = TileStore(folder)
    except (ValueError, OSError, KeyError):
        return None
    m = store.manifest
    if m.get("source") != str(source) or m.get("source_stat") != source_stat(source):
        return None
    if m.get("up_axis", "Z") != up_axis:
        return None
    return store


def check_seams(mesh_path, store_folder, band_width: float | None = None,
                control: bool = False) -> SeamReport | tuple[SeamReport, SeamReport]:
    """The seam check (:func:`addon.core.tiles.seam_check`) of a tiled mesh file (.ply) against the
    grid of the tile folder it was made from; with ``control`` also against the lines midway
    between the borders (:func:`addon.core.tiles.control_grid`, same band width): (borders, control)."""
    from .ply import read_ply

    grid = TileStore(store_folder).grid
    mesh = read_ply(mesh_path, convert_units=False)
    if mesh.triangles is None or len(mesh.triangles) == 0:
        raise ValueError(f"{mesh_path}: no faces to check")
    report = seam_check(mesh.positions, mesh.triangles, grid, band_width)
    if not control:
        return report
    return report, seam_check(mesh.positions, mesh.triangles, control_grid(grid), report.band_width)


def _seam_lines(borders: SeamReport, control: SeamReport) -> list[str]:
    return (["seams: along the tile borders"] + borders.lines()
            + ["control: along the lines midway between them (no tile was cut there)"] + control.lines())


def main(argv=None) -> int:
    """``python -m addon.formats.tiled INPUT OUTPUT.ply --tile-size M [--ratio R] [--scheduler ...]``."""
    import argparse

    parser = argparse.ArgumentParser(
        prog="python -m addon.formats.tiled",
        description="Mesh and simplify a scan too large for memory, in spatial tiles (optionally on a Dask cluster)")
    parser.add_argument("input", help="a scan file (.ptx .e57 .pts .las ...), a tile folder made "
                        "earlier, or demo:N for the demo theatre at N points (streamed)")
    parser.add_argument("output", help="the mesh, .ply; with demo:N INPUT and a .ptx OUTPUT, the demo "
                        "scan is written as a PTX file instead (streamed, for a scan too large for memory)")
    parser.add_argument("--tile-size", type=float, default=8.0, help="tile edge in metres (default 8)")
    parser.add_argument("--margin", type=float, default=DEFAULT_MARGIN,
                        help=f"overlap margin in metres (default {DEFAULT_MARGIN:g})")
    parser.add_argument("--ratio", type=float, default=0.1, help="fraction of the faces kept (default 0.1)")
    parser.add_argument("--work", default=None, help="folder for the tiles and results (default: "
                        "OUTPUT's folder/OUTPUT.tiles; must be on a disk every worker sees)")
    parser.add_argument("--scheduler", default=None, help="tcp://HOST:PORT or local:N: run the tiles "
                        "as Dask tasks")
    parser.add_argument("--final", choices=("global", "seam"), default="global",
                        help="global (default): the tiles simplify to twice the ratio and the stitched "
                        "mesh to the ratio, one error budget for the whole scan (the in-memory "
                        "quality; the simplifier then holds twice the output); seam: each tile to the "
                        "ratio and only the seam band after (memory bounded by one tile)")
    parser.add_argument("--up-axis", default="Z", choices=("Z", "Y", "X", "-Z", "-Y", "-X", "auto"),
                        help="the file axis that points up, turned to Z (default Z, as levelled "
                        "scanners write; auto guesses a turntable's axis for files read whole)")
    parser.add_argument("--keep", action="store_true", help="keep the tile folder")
    parser.add_argument("--resume", action="store_true",
                        help="go on with a job that stopped part way: reuse the tile folder (when it "
                        "was split from this same file) and every tile result this same job made")
    parser.add_argument("--check-seams", action="store_true",
                        help="after the job, compare open and non-manifold edges, doubled faces and the "
                        "face density along the tile borders with the rest of the mesh")
    parser.add_argument("--only-check", action="store_true",
                        help="make nothing: check the seams of OUTPUT (made earlier) against the grid "
                        "of INPUT, its tile folder")
    parser.add_argument("--band", type=float, default=None,
                        help="half-width of the seam check's border band in metres (default: three "
                        "median edge lengths)")
    args = parser.parse_args(argv)
    if args.only_check:
        try:
            reports = check_seams(args.output, args.input, args.band, control=True)
        except (ValueError, OSError) as exc:
            print(f"error: {exc}", file=__import__("sys").stderr)
            return 1
        print("\n".join(_seam_lines(*reports)))
        return 0
    if args.scheduler and args.final != "global":
        parser.error("--final seam runs on one machine only (the cluster tasks use the global final pass)")
    if not 0.0 < args.ratio <= 1.0:
        parser.error(f"--ratio must be in (0, 1], got {args.ratio}")
    output = Path(args.output)
    if output.suffix.lower() == ".ptx" and args.input.startswith("demo:"):
        # the demo written as a scan file, streamed (a 100 M-point scan never in memory)
        from ..core.tiles import stream_demo
        from .ptx import write_ptx_chunks

        t0 = time.perf_counter()
        n = write_ptx_chunks(output, stream_demo(int(float(args.input[5:]))))
        print(f"{output}: {n:,} points of the demo theatre ({time.perf_counter() - t0:.1f} s)")
        return 0
    if output.suffix.lower() != ".ply":
        parser.error(f"output must be a .ply file (or .ptx for a demo:N input), got {output}")
    work = Path(args.work) if args.work else output.with_name(output.name + ".tiles")
    t0 = time.perf_counter()
    try:
        if Path(args.input).is_dir():
            store = TileStore(args.input)
            made = False
        elif args.resume and _split_of(work / "tiles", args.input, _up_axis_of(args.up_axis)) is not None:
            store = _split_of(work / "tiles", args.input, _up_axis_of(args.up_axis))
            made = True
            print(f"{work / 'tiles'}: the split of {args.input} made earlier, reused", flush=True)
        else:
            if work.exists():
                shutil.rmtree(work)
            if args.input.startswith("demo:"):
                store = split_demo(int(float(args.input[5:])), work / "tiles", args.tile_size, args.margin)
            else:
                store = split_file(args.input, work / "tiles", args.tile_size, args.margin,
                                   up_axis=args.up_axis)
            made = True
        print(f"split {store.n_points:,} points into {len(store.counts)} tiles "
              f"({time.perf_counter() - t0:.1f} s)", flush=True)
        if args.scheduler:
            from ..core.tiles_dask import run_tiled_on_cluster

            mesh = run_tiled_on_cluster(store, work, args.scheduler, args.ratio,
                                        progress=lambda m: print(m, flush=True))
        else:
            mesh = run_tiled(store, work, args.tile_size, args.ratio, args.margin, keep=True,
                             progress=lambda m: print(m, flush=True), final=args.final, resume=args.resume)
    except ValueError as exc:
        print(f"error: {exc}", file=__import__("sys").stderr)
        if not Path(args.input).is_dir():
            shutil.rmtree(work, ignore_errors=True)     # nothing half-made is left
        return 1
    from .ply import write_ply_mesh

    output.parent.mkdir(parents=True, exist_ok=True)
    write_ply_mesh(output, mesh.positions, mesh.triangles, vertex_colors=mesh.attributes.get("colors"),
                   comment=f"ScanReel tiled mesh of {args.input}")
    if made and not args.keep:
        shutil.rmtree(work, ignore_errors=True)
    print(f"{output}: {mesh.n_meshed:,} meshed -> {len(mesh.triangles):,} faces, "
          f"{mesh.n_seam_faces:,} in the seam band, {mesh.duplicates} duplicate and "
          f"{mesh.conflicts} conflicting border faces dropped ({time.perf_counter() - t0:.1f} s)")
    if args.check_seams:
        borders = seam_check(mesh.positions, mesh.triangles, store.grid, args.band)
        control = seam_check(mesh.positions, mesh.triangles, control_grid(store.grid), borders.band_width)
        print("\n".join(_seam_lines(borders, control)))
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
