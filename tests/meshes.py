"""Mesh files the tests and benchmarks read that the product's readers do not cover yet.

``addon.formats.ply`` reads points only (range scans); the Stanford bunny's reference mesh also
has a face element, read here for the simplification tests and benchmark.
"""

import numpy as np


def read_ascii_ply(path):
    """Vertices (n, 3) float64 and triangles (m, 3) int32 of an ASCII PLY whose vertex rows
    start with x y z and whose faces are ``3 i j k`` (the bunny's ``bun_zipper*.ply``)."""
    with open(path, "rb") as f:
        n_vertices = n_faces = 0
        while True:
            line = f.readline().decode().strip()
            if line.startswith("element vertex"):
                n_vertices = int(line.split()[2])
            elif line.startswith("element face"):
                n_faces = int(line.split()[2])
            elif line == "end_header":
                break
        verts = np.loadtxt(f, max_rows=n_vertices)[:, :3]
        faces = np.loadtxt(f, max_rows=n_faces, dtype=np.int64)[:, 1:4]
    return verts, faces.astype(np.int32)
