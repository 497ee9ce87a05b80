"""The scan-object contract: how a :class:`~addon.core.scanset.ScanSet` lives in Blender.

One scan station is a vertex-only mesh object. Its vertices are the common-frame positions
minus a round recentring offset (survey coordinates do not survive float32); the offset and the
station's pose travel in custom properties, the per-point data in point attributes:

=========================  =========  =======================================================
custom property            value      meaning
=========================  =========  =======================================================
``scanreel_offset``        3 floats   common frame = Blender world + offset (also on the scene)
``scanreel_source``        str        the file the points came from
``scanreel_station``       str        station name (comma-joined for a merged object)
``scanreel_pose``          16 floats  station pose, row-major (4, 4), local -> common frame
``scanreel_origin``        3 floats   scanner position in the common frame
``scanreel_grid_shape``    2 ints     (rows, columns) of a structured scan's range image
``scanreel_crs_wkt``       str        the file's coordinate system as WKT (LAS/LAZ, PLY)
``scanreel_crs_epsg``      int        its EPSG code, when the file gives one
``scanreel_unit_scale``    3 floats   metres per file unit (x, y, z) when the import converted
                                      feet to metres; export divides by it to write file units
=========================  =========  =======================================================

Point attributes: ``Col`` (byte colour), ``intensity`` (float), ``scan_normal`` (vector),
``grid_index`` (int, with ``scanreel_grid_shape``), ``station`` (int, merged objects only),
``classification`` and ``return_number`` (int, LAS/LAZ).

A file with one station (or merged into one) becomes one object named after the file; several
stations become one object each, parented to an empty named after the file. A PLY with faces
becomes a mesh with those faces.

:func:`build_scan_objects` and :func:`scan_set_from_objects` are the two directions of the
contract; :func:`add_points_display` shows a scan object as spheres (one shared Geometry Nodes
group, :func:`points_node_group`), for the importer and the film alike.
"""

from __future__ import annotations

import bpy
import numpy as np

from . import mesh_bridge

# custom properties of scan objects (and of the scene: OFFSET)
OFFSET = "scanreel_offset"
SOURCE = "scanreel_source"
STATION = "scanreel_station"
POSE = "scanreel_pose"
ORIGIN = "scanreel_origin"
GRID_SHAPE = "scanreel_grid_shape"
CRS_WKT = "scanreel_crs_wkt"
CRS_EPSG = "scanreel_crs_epsg"
UNIT_SCALE = "scanreel_unit_scale"
#: what an object made from a scan object (its mesh) keeps of the scan's properties
CARRIED = (OFFSET, SOURCE, STATION, POSE, ORIGIN, CRS_WKT, CRS_EPSG, UNIT_SCALE)

# point attributes besides mesh_bridge.COLOR_ATTRIBUTE ("Col")
INTENSITY_ATTRIBUTE = "intensity"
NORMAL_ATTRIBUTE = "scan_normal"
GRID_ATTRIBUTE = "grid_index"
STATION_ATTRIBUTE = "station"

# "show as points"
POINTS_GROUP = "ScanReel Points"
POINTS_MODIFIER = "ScanReel Points"
POINTS_MATERIAL = "ScanReel Point Color"
#: tag of our node group: 2 has a Material input; 1 (importer before it) baked the material in
POINTS_VERSION_KEY = "scanreel_points_version"
POINTS_VERSION = 2
#: the film's name for the same group before both shared this module (same sockets, untagged)
OLD_FILM_POINTS_GROUP = "ScanReel Mesh to Points"
_POINTS_MATERIAL_KEY = "scanreel_point_material"


# --------------------------------------------------------------------------------------------
# Custom properties


def get_offset(id_block, default=None):
    """``scanreel_offset`` of an object or scene as (3,) float64, or ``default`` if it has none."""
    value = id_block.get(OFFSET) if id_block is not None else None
    return default if value is None else np.asarray(list(value), np.float64)


def set_offset(id_block, offset) -> None:
    id_block[OFFSET] = [float(v) for v in offset]


def set_scan_properties(obj, scan_set, scan, offset) -> None:
    """Write the contract's custom properties of one station (``scan`` None: only offset, source)."""
    set_offset(obj, offset)
    obj[SOURCE] = str(scan_set.source)
    metadata = scan_set.metadata or {}
    if metadata.get("crs_wkt"):
        obj[CRS_WKT] = str(metadata["crs_wkt"])
    if metadata.get("crs_epsg"):
        obj[CRS_EPSG] = int(metadata["crs_epsg"])
    if metadata.get("converted_to_metres"):
        obj[UNIT_SCALE] = [float(v) for v in metadata["unit_scale"]]
    if scan is None:
        return
    obj[STATION] = scan.name
    obj[POSE] = [float(v) for v in np.asarray(scan.pose, np.float64).ravel()]
    obj[ORIGIN] = [float(v) for v in np.asarray(scan.origin, np.float64)]
    if scan.grid_shape is not None and scan.grid_index is not None:
        obj[GRID_SHAPE] = [int(scan.grid_shape[0]), int(scan.grid_shape[1])]


def station_pose(obj) -> tuple[np.ndarray, np.ndarray, bool]:
    """The station's pose (4, 4) and origin (3,) in the common frame, float64, following the
    object's world matrix (a scan moved after import moves its station), and whether that
    matrix is not the identity."""
    pose = np.asarray(obj.get(POSE, np.eye(4).ravel()), np.float64).reshape(4, 4)
    origin = np.asarray(obj.get(ORIGIN, pose[:3, 3]), np.float64)
    matrix = np.array(obj.matrix_world, np.float64)
    moved = not np.allclose(matrix, np.eye(4))
    if moved:
        pose = matrix @ pose
        origin = matrix[:3, :3] @ origin + matrix[:3, 3]
    return pose, origin, moved


# --------------------------------------------------------------------------------------------
# Point attributes


def read_point_attributes(mesh, skip=()) -> dict:
    """Every per-vertex attribute of ``mesh`` as arrays (see :func:`mesh_bridge.get_point_attribute`),
    but ``position``, Blender's internal ``.``-names and ``skip``. ``{name: (n,) or (n, 3)}``."""
    attributes = {}
    for attr in mesh.attributes:
        name = attr.name
        if attr.domain != 'POINT' or name == "position" or name.startswith(".") or name in skip:
            continue
        values = mesh_bridge.get_point_attribute(mesh, name)
        if values is not None:
            attributes[name] = values
    return attributes


def _scan_point_attributes(scan_set, sl, grid_index=None) -> dict:
    attributes = {}
    if scan_set.colors is not None:
        attributes[mesh_bridge.COLOR_ATTRIBUTE] = scan_set.colors[sl]
    if scan_set.intensity is not None:
        attributes[INTENSITY_ATTRIBUTE] = np.asarray(scan_set.intensity[sl], np.float32)
    if scan_set.normals is not None:
        attributes[NORMAL_ATTRIBUTE] = np.asarray(scan_set.normals[sl], np.float32)
    if grid_index is not None:
        attributes[GRID_ATTRIBUTE] = np.asarray(grid_index, np.int32)
    # int32: mesh_bridge would take uint8 arrays for colours
    for name, values in (scan_set.point_attributes or {}).items():
        attributes[name] = np.asarray(values[sl], np.int32)
    return attributes


# --------------------------------------------------------------------------------------------
# ScanSet <-> objects


def build_scan_objects(scan_set, name, tx, *, offset, per_station=True, as_points=False,
                       point_radius=None):
    """Create (but do not link) the empty and mesh objects of one scan set.

    Parameters
    ----------
    scan_set : ScanSet
        Positions (n, 3) float64 in the common frame.
    name : str
        Name of the empty.
    tx : mesh_bridge.DataTransaction
        Owns every datablock made here.
    offset : (3,) float
        Recentring offset subtracted from the positions (stored as ``scanreel_offset``).
    per_station : bool
        One object per station, or one merged object with a ``station`` attribute.
    as_points, point_radius
        Show the objects as spheres (:func:`add_points_display`); radius None or 0 is half the
        estimated point spacing.

    Returns
    -------
    root : bpy.types.Object or None
        The empty the station objects are parented to, or None when the scan set makes one
        object (one station, or ``per_station`` off): that object then carries ``name``.
    objects : list of bpy.types.Object
    """
    from ..core.spacing import POINT_RADIUS_PER_SPACING, estimate_spacing
    from ..formats.filters import recentred_float32

    offset = np.asarray(offset, np.float64)
    scans = scan_set.scans
    if not scans:
        from ..core.scanset import Scan
        scans = [Scan(name, np.eye(4), np.zeros(3), 0, scan_set.n_points)]
    root = None
    if per_station and len(scans) > 1:
        root = tx.add(bpy.data.objects.new(name, None))
        root.empty_display_type = 'PLAIN_AXES'
        set_scan_properties(root, scan_set, None, offset)
        groups = [(scan.name, scan.slice, [scan]) for scan in scans]
    else:
        # One object, named after the file (as Blender's importers name theirs).
        groups = [(name, slice(0, scan_set.n_points), scans)]
    objects = []
    for obj_name, sl, members in groups:
        local = recentred_float32(scan_set.positions[sl], offset)
        grid = members[0].grid_index if len(members) == 1 else None
        attributes = _scan_point_attributes(scan_set, sl, grid)
        if len(members) > 1:
            station = np.repeat(np.arange(len(members), dtype=np.int32), [m.n_points for m in members])
            attributes[STATION_ATTRIBUTE] = station
        # Faces index the whole scan set, so they go on an object that holds all of it.
        triangles = scan_set.triangles if len(groups) == 1 else None
        mesh = tx.add(mesh_bridge.new_mesh(obj_name, local, triangles, attributes))
        obj = tx.add(bpy.data.objects.new(obj_name, mesh))
        set_scan_properties(obj, scan_set, members[0], offset)
        if len(members) > 1:
            obj[STATION] = ",".join(m.name for m in members)
            obj.pop(GRID_SHAPE, None)
        obj.parent = root
        objects.append(obj)
    if as_points:
        radius = point_radius
        if not radius:
            radius = POINT_RADIUS_PER_SPACING * estimate_spacing(scan_set.positions, scan_set.scans) or 0.005
        material = point_colour_material(tx)
        for obj in objects:
            add_points_display(obj, radius, material, tx)
            # Also on the mesh, so a modifier-less view (or convert to points) keeps the material.
            obj.data.materials.append(material)
    return root, objects


def scan_set_from_objects(objects, source=None):
    """Collect mesh objects back into a ScanSet in common-frame float64 coordinates.

    Vertices go through each object's world matrix (float64) and get ``scanreel_offset`` added
    back; every object becomes one station whose pose and origin follow the world matrix too
    (:func:`station_pose`) and that keeps its grid when it has ``scanreel_grid_shape`` and a
    ``grid_index`` attribute. ``Col``, ``intensity`` and ``scan_normal`` come along when every
    object has them.

    Parameters
    ----------
    objects : list of bpy.types.Object
        Mesh objects (their faces are ignored).
    source : str, optional
        The scan set's source; default the objects' names, comma-joined.
    """
    from ..core.scanset import Scan, ScanSet

    positions, colors, intensities, normals, scans = [], [], [], [], []
    cursor = 0
    for obj in objects:
        mesh = obj.data
        local = mesh_bridge.mesh_positions(mesh)
        matrix = np.array(obj.matrix_world, dtype=np.float64)
        world = local @ matrix[:3, :3].T + matrix[:3, 3]
        positions.append(world + get_offset(obj, np.zeros(3)))
        colors.append(mesh_bridge.get_point_attribute(mesh, mesh_bridge.COLOR_ATTRIBUTE))
        intensities.append(mesh_bridge.get_point_attribute(mesh, INTENSITY_ATTRIBUTE))
        normals.append(mesh_bridge.get_point_attribute(mesh, NORMAL_ATTRIBUTE))
        n = len(local)
        pose, origin, _ = station_pose(obj)
        grid_shape = obj.get(GRID_SHAPE)
        grid_index = mesh_bridge.get_point_attribute(mesh, GRID_ATTRIBUTE)
        if grid_shape is None or grid_index is None:
            grid_shape = grid_index = None
        else:
            grid_shape = (int(grid_shape[0]), int(grid_shape[1]))
            grid_index = grid_index.astype(np.int64)
        scans.append(Scan(str(obj.get(STATION, obj.name)), pose, origin, cursor, cursor + n,
                          grid_shape, grid_index))
        cursor += n

    def join(parts):
        return None if any(p is None for p in parts) else np.concatenate(parts)

    # The first object with a coordinate system gives it to the set (an export writes it back).
    metadata = {}
    for obj in objects:
        if obj.get(CRS_WKT) or obj.get(CRS_EPSG):
            metadata = {"crs_wkt": obj.get(CRS_WKT), "crs_epsg": obj.get(CRS_EPSG)}
            if obj.get(UNIT_SCALE) is not None:
                metadata["unit_scale"] = tuple(float(v) for v in obj[UNIT_SCALE])
            break
    return ScanSet(np.concatenate(positions), join(colors), join(intensities), join(normals), scans,
                   ",".join(o.name for o in objects) if source is None else source, metadata)


# --------------------------------------------------------------------------------------------
# Show as points


def socket_id(group, name: str) -> str:
    """Identifier of the group input called ``name`` (the key of its value on a modifier)."""
    return next(item.identifier for item in group.interface.items_tree
                if getattr(item, "in_out", None) == 'INPUT' and item.name == name)


def _has_inputs(group, names) -> bool:
    inputs = {item.name for item in group.interface.items_tree
              if getattr(item, "in_out", None) == 'INPUT'}
    return set(names) <= inputs


def _upgrade_version_1(group) -> None:
    """Give the importer's old group (material baked into Set Material) the Material input; its
    default is the old material, so modifiers saved before keep their colour."""
    material = group.get("scanreel_material")
    socket = group.interface.new_socket("Material", in_out='INPUT', socket_type='NodeSocketMaterial')
    socket.default_value = material
    group_in = next(n for n in group.nodes if n.type == 'GROUP_INPUT')
    set_material = next(n for n in group.nodes if n.type == 'SET_MATERIAL')
    group.links.new(group_in.outputs["Material"], set_material.inputs["Material"])
    if material is not None:
        material[_POINTS_MATERIAL_KEY] = 1  # reused by point_colour_material
    group[POINTS_VERSION_KEY] = POINTS_VERSION


def points_node_group(tx=None):
    """The one Geometry Nodes group of "show as points": Mesh to Points (vertices) with
    ``Radius`` and ``Material`` inputs, then Set Material. Made once per file; a file saved
    before this module keeps its group (the importer's is given the Material input, the film's
    ``"ScanReel Mesh to Points"`` is renamed), so old modifiers go on working."""
    groups = [g for g in bpy.data.node_groups if g.bl_idname == 'GeometryNodeTree']
    for group in groups:
        if group.get(POINTS_VERSION_KEY) == POINTS_VERSION:
            return group
    for group in groups:
        if group.get(POINTS_VERSION_KEY) == 1 and _has_inputs(group, ("Geometry", "Radius")):
            _upgrade_version_1(group)
            return group
    old = bpy.data.node_groups.get(OLD_FILM_POINTS_GROUP)
    if old is not None and _has_inputs(old, ("Geometry", "Radius", "Material")):
        if POINTS_GROUP not in bpy.data.node_groups:
            old.name = POINTS_GROUP
        old[POINTS_VERSION_KEY] = POINTS_VERSION
        return old

    group = bpy.data.node_groups.new(POINTS_GROUP, 'GeometryNodeTree')
    if tx is not None:
        tx.add(group)
    group.interface.new_socket("Geometry", in_out='INPUT', socket_type='NodeSocketGeometry')
    radius = group.interface.new_socket("Radius", in_out='INPUT', socket_type='NodeSocketFloat')
    radius.default_value, radius.min_value = 0.005, 0.0
    group.interface.new_socket("Material", in_out='INPUT', socket_type='NodeSocketMaterial')
    group.interface.new_socket("Geometry", in_out='OUTPUT', socket_type='NodeSocketGeometry')
    nodes, links = group.nodes, group.links
    group_in, group_out = nodes.new("NodeGroupInput"), nodes.new("NodeGroupOutput")
    to_points = nodes.new("GeometryNodeMeshToPoints")
    to_points.mode = 'VERTICES'
    set_material = nodes.new("GeometryNodeSetMaterial")
    links.new(group_in.outputs["Geometry"], to_points.inputs["Mesh"])
    links.new(group_in.outputs["Radius"], to_points.inputs["Radius"])
    links.new(to_points.outputs["Points"], set_material.inputs["Geometry"])
    links.new(group_in.outputs["Material"], set_material.inputs["Material"])
    links.new(set_material.outputs["Geometry"], group_out.inputs["Geometry"])
    group_in.location, to_points.location = (-400, 0), (-150, 0)
    set_material.location, group_out.location = (100, 0), (350, 0)
    group[POINTS_VERSION_KEY] = POINTS_VERSION
    return group


def point_colour_material(tx=None):
    """The importer's point material: Principled BSDF whose base colour is the ``Col`` attribute."""
    for material in bpy.data.materials:
        if material.get(_POINTS_MATERIAL_KEY) == 1:
            return material
    material = bpy.data.materials.new(POINTS_MATERIAL)
    if tx is not None:
        tx.add(material)
    if bpy.app.version < (5, 0, 0):
        material.use_nodes = True
    nodes = material.node_tree.nodes
    bsdf = next((n for n in nodes if n.type == 'BSDF_PRINCIPLED'), None) or nodes.new("ShaderNodeBsdfPrincipled")
    attribute = nodes.new("ShaderNodeAttribute")
    attribute.attribute_type = 'GEOMETRY'
    attribute.attribute_name = mesh_bridge.COLOR_ATTRIBUTE
    attribute.location = (bsdf.location.x - 250, bsdf.location.y)
    material.node_tree.links.new(attribute.outputs["Color"], bsdf.inputs["Base Color"])
    material.diffuse_color = (0.8, 0.8, 0.8, 1.0)
    material[_POINTS_MATERIAL_KEY] = 1
    return material


def add_points_display(obj, radius: float, material, tx=None):
    """Show the vertices of mesh ``obj`` as spheres of ``radius`` with ``material``: the
    ``"ScanReel Points"`` Geometry Nodes modifier (made, or updated when it is there)."""
    group = points_node_group(tx)
    modifier = obj.modifiers.get(POINTS_MODIFIER) or obj.modifiers.new(POINTS_MODIFIER, 'NODES')
    modifier.node_group = group
    modifier[socket_id(group, "Radius")] = float(radius)
    modifier[socket_id(group, "Material")] = material
    return modifier
