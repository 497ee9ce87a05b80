"""Numpy arrays <-> Blender meshes, one ``foreach_set``/``foreach_get`` per attribute.

Meshes are built through the generic attribute API (``position``, ``.corner_vert``), which is
about 90x faster than ``loops.foreach_set('vertex_index')`` and works on 4.2 and 5.x alike.
Positions reaching Blender are float32: callers recentre survey coordinates first and keep the
offset (see ``addon.blender.ops_import``).

:class:`DataTransaction` makes multi-datablock operations all-or-nothing: every ID created
inside it is removed again if the block raises, so a bad file never leaves half an import.
"""

from __future__ import annotations

import numpy as np

import bpy

COLOR_ATTRIBUTE = "Col"


class DataTransaction:
    """Track datablocks created in a ``with`` block and remove them all if it raises.

    Usage::

        with DataTransaction() as tx:
            mesh = tx.add(bpy.data.meshes.new("scan"))
            obj = tx.add(bpy.data.objects.new("scan", mesh))
            ...                      # an exception here removes obj and mesh again
    """

    def __init__(self):
        self.created = []

    def add(self, id_block):
        self.created.append(id_block)
        return id_block

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        if exc_type is not None:
            self.rollback()
        return False

    def rollback(self):
        alive = []
        for id_block in self.created:
            try:
                id_block.name  # raises ReferenceError once removed
                alive.append(id_block)
            except ReferenceError:
                pass
        if alive:
            bpy.data.batch_remove(alive)
        self.created.clear()


def new_mesh(name: str, positions: np.ndarray, triangles: np.ndarray | None = None,
             point_attributes: dict | None = None) -> bpy.types.Mesh:
    """Create a mesh datablock from arrays.

    Parameters
    ----------
    name : str
    positions : (n, 3) float
        Vertex coordinates, already recentred (stored as float32).
    triangles : (m, 3) int or None
        Vertex indices, counter-clockwise. None gives a vertex-only mesh (a point cloud).
    point_attributes : dict of name -> array, optional
        Per-vertex data, see :func:`set_point_attribute`.

    Returns
    -------
    bpy.types.Mesh
        Not linked to any object; the caller owns it (wrap in a :class:`DataTransaction`).
    """
    positions = np.ascontiguousarray(positions, dtype=np.float32).reshape(-1, 3)
    mesh = bpy.data.meshes.new(name)
    try:
        if len(positions):
            # an empty mesh has no 'position' attribute yet (KeyError: 'position')
            mesh.vertices.add(len(positions))
            mesh.attributes["position"].data.foreach_set("vector", positions.ravel())
        if triangles is not None and len(triangles):
            corners = np.ascontiguousarray(triangles, dtype=np.int32).ravel()
            n_tris = len(corners) // 3
            mesh.loops.add(len(corners))
            mesh.polygons.add(n_tris)
            mesh.attributes[".corner_vert"].data.foreach_set("value", corners)
            mesh.polygons.foreach_set("loop_start", np.arange(0, len(corners), 3, dtype=np.int32))
        mesh.update(calc_edges=triangles is not None and len(triangles) > 0)
        for attr_name, values in (point_attributes or {}).items():
            set_point_attribute(mesh, attr_name, values)
    except Exception:
        bpy.data.meshes.remove(mesh)
        raise
    return mesh


def set_point_attribute(mesh: bpy.types.Mesh, name: str, values: np.ndarray) -> None:
    """Store one per-vertex attribute.

    ``values`` may be (n, 3) uint8 sRGB colours (stored as a byte colour attribute and made
    the active and render colour), (n, 3)/(n, 4) float colours when ``name == "Col"``,
    (n,) float (FLOAT), (n,) int (INT) or (n, 3) float (FLOAT_VECTOR).
    """
    values = np.asarray(values)
    n = len(mesh.vertices)
    if len(values) != n:
        raise ValueError(f"attribute {name!r} has {len(values)} values for {n} vertices")
    if name in mesh.attributes:
        mesh.attributes.remove(mesh.attributes[name])
    if values.dtype == np.uint8 or name == COLOR_ATTRIBUTE:
        rgba = np.ones((n, 4), np.float32)
        rgba[:, :values.shape[1]] = values / 255.0 if values.dtype == np.uint8 else values
        attr = mesh.color_attributes.new(name, 'BYTE_COLOR', 'POINT')
        # color_srgb stores the bytes as given; "color" would treat them as linear.
        attr.data.foreach_set("color_srgb", rgba.ravel())
        mesh.color_attributes.active_color = attr
        mesh.color_attributes.render_color_index = mesh.color_attributes.active_color_index
    elif values.ndim == 1 and np.issubdtype(values.dtype, np.integer):
        attr = mesh.attributes.new(name, 'INT', 'POINT')
        attr.data.foreach_set("value", np.ascontiguousarray(values, dtype=np.int32))
    elif values.ndim == 1:
        attr = mesh.attributes.new(name, 'FLOAT', 'POINT')
        attr.data.foreach_set("value", np.ascontiguousarray(values, dtype=np.float32))
    elif values.ndim == 2 and values.shape[1] == 3:
        attr = mesh.attributes.new(name, 'FLOAT_VECTOR', 'POINT')
        attr.data.foreach_set("vector", np.ascontiguousarray(values, dtype=np.float32).ravel())
    else:
        raise ValueError(f"attribute {name!r}: unsupported shape {values.shape} / dtype {values.dtype}")


def get_point_attribute(mesh: bpy.types.Mesh, name: str) -> np.ndarray | None:
    """Read a per-vertex attribute back: colours as (n, 3) uint8, others as stored. None if absent."""
    attr = mesh.attributes.get(name)
    if attr is None or attr.domain != 'POINT':
        return None
    n = len(attr.data)
    if attr.data_type in ('BYTE_COLOR', 'FLOAT_COLOR'):
        rgba = np.empty(n * 4, np.float32)
        attr.data.foreach_get("color_srgb", rgba)
        return np.round(rgba.reshape(n, 4)[:, :3] * 255.0).clip(0, 255).astype(np.uint8)
    if attr.data_type == 'FLOAT':
        out = np.empty(n, np.float32)
        attr.data.foreach_get("value", out)
        return out
    if attr.data_type == 'INT':
        out = np.empty(n, np.int32)
        attr.data.foreach_get("value", out)
        return out
    if attr.data_type == 'FLOAT_VECTOR':
        out = np.empty(n * 3, np.float32)
        attr.data.foreach_get("vector", out)
        return out.reshape(n, 3)
    return None


def mesh_positions(mesh: bpy.types.Mesh) -> np.ndarray:
    """Vertex coordinates as (n, 3) float64 (object space, as stored)."""
    out = np.empty(len(mesh.vertices) * 3, np.float32)
    mesh.attributes["position"].data.foreach_get("vector", out)
    return out.reshape(-1, 3).astype(np.float64)


def mesh_triangles(mesh: bpy.types.Mesh) -> tuple[np.ndarray, bool]:
    """Faces as triangles.

    Returns
    -------
    triangles : (m, 3) int32
        The polygons themselves when all are triangles, else Blender's loop triangulation.
    was_triangulated : bool
        True when some polygon had more than three corners and had to be split.
    """
    n_polys = len(mesh.polygons)
    if n_polys == 0:
        return np.zeros((0, 3), np.int32), False
    totals = np.empty(n_polys, np.int32)
    mesh.polygons.foreach_get("loop_total", totals)
    if (totals == 3).all():
        corners = np.empty(len(mesh.loops), np.int32)
        mesh.attributes[".corner_vert"].data.foreach_get("value", corners)
        starts = np.empty(n_polys, np.int32)
        mesh.polygons.foreach_get("loop_start", starts)
        return corners[starts[:, None] + np.arange(3)], False
    mesh.calc_loop_triangles()
    tris = np.empty(len(mesh.loop_triangles) * 3, np.int32)
    mesh.loop_triangles.foreach_get("vertices", tris)
    return tris.reshape(-1, 3), True


def new_object(name: str, data, collection=None, tx: DataTransaction | None = None):
    """Create an object for ``data`` and link it to ``collection`` (default: the scene's)."""
    obj = bpy.data.objects.new(name, data)
    if tx is not None:
        tx.add(obj)
    (collection or bpy.context.scene.collection).objects.link(obj)
    return obj
