"""The look of a film: scan materials (Principled BSDF reading ``Col`` and ``intensity``), points
as Geometry Nodes point clouds, the world (environment map or sky), sun and area lights, and
colour management (AgX)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

import bpy

from ...core import camera_path as cpath
from ..mesh_bridge import COLOR_ATTRIBUTE, DataTransaction
from ..scan_objects import add_points_display
from .options import FilmError, FilmOptions

WORLD_NAME = "ScanReel World"
LIGHT_TAG = "scanreel_light"              # custom property on the lights the film adds

# --------------------------------------------------------------------------- materials

def _new_tree(idblock):
    if bpy.app.version < (5, 0, 0):
        idblock.use_nodes = True      # 5.0 warns on any use_nodes access; it always has nodes
    return idblock.node_tree


def scan_material(has_color: bool, has_intensity: bool, tx: DataTransaction | None = None):
    """The Principled BSDF material for scan data, one per (colour, intensity) combination.

    Reused when it already exists in the file, so re-running a setup adds nothing.
    """
    name = "ScanReel Scan" + (" Col" if has_color else "") + (" Intensity" if has_intensity else "")
    mat = bpy.data.materials.get(name)
    if mat is not None:
        return mat
    mat = bpy.data.materials.new(name)
    if tx is not None:
        tx.add(mat)
    nt = _new_tree(mat)
    nodes, links = nt.nodes, nt.links
    bsdf = next((n for n in nodes if n.type == 'BSDF_PRINCIPLED'), None) or nodes.new("ShaderNodeBsdfPrincipled")
    out = next((n for n in nodes if n.type == 'OUTPUT_MATERIAL'), None) or nodes.new("ShaderNodeOutputMaterial")
    links.new(bsdf.outputs["BSDF"], out.inputs["Surface"])
    bsdf.inputs["Roughness"].default_value = 0.8
    bsdf.inputs["Base Color"].default_value = (0.6, 0.6, 0.6, 1.0)
    if has_color:
        col = nodes.new("ShaderNodeAttribute")
        col.attribute_type = 'GEOMETRY'
        col.attribute_name = COLOR_ATTRIBUTE
        col.location = (-500, 200)
        links.new(col.outputs["Color"], bsdf.inputs["Base Color"])
    if has_intensity:
        inten = nodes.new("ShaderNodeAttribute")
        inten.attribute_type = 'GEOMETRY'
        inten.attribute_name = "intensity"
        inten.location = (-700, -100)
        # Strong returns come from smooth or retro-reflective surfaces: rougher when weak.
        rough = nodes.new("ShaderNodeMapRange")
        rough.inputs["To Min"].default_value = 0.9
        rough.inputs["To Max"].default_value = 0.35
        rough.location = (-450, -150)
        links.new(inten.outputs["Fac"], rough.inputs["Value"])
        links.new(rough.outputs["Result"], bsdf.inputs["Roughness"])
        if not has_color:
            ramp = nodes.new("ShaderNodeValToRGB")
            ramp.color_ramp.elements[0].color = (0.02, 0.02, 0.02, 1.0)
            ramp.color_ramp.elements[1].color = (0.8, 0.8, 0.8, 1.0)
            ramp.location = (-450, 250)
            links.new(inten.outputs["Fac"], ramp.inputs["Fac"])
            links.new(ramp.outputs["Color"], bsdf.inputs["Base Color"])
    return mat


def _has_attribute(obj, name):
    data = obj.data
    return data is not None and hasattr(data, "attributes") and name in data.attributes


def setup_points(obj, radius: float, tx: DataTransaction | None = None) -> None:
    """Render a vertex-only scan object as a Cycles point cloud of ``radius`` metres."""
    mat = scan_material(_has_attribute(obj, COLOR_ATTRIBUTE), _has_attribute(obj, "intensity"), tx)
    if obj.type == 'POINTCLOUD':
        if "radius" not in obj.data.attributes:
            obj.data.attributes.new("radius", 'FLOAT', 'POINT')
        obj.data.attributes["radius"].data.foreach_set("value", np.full(len(obj.data.points), radius, np.float32))
        obj.data.materials.clear()
        obj.data.materials.append(mat)
        return
    add_points_display(obj, radius, mat, tx)


def setup_mesh(obj, tx: DataTransaction | None = None) -> None:
    """Smooth-shade a mesh and give it the scan material (keeps materials it already has)."""
    mesh = obj.data
    if hasattr(mesh, "shade_smooth"):
        mesh.shade_smooth()
    else:                                     # before 4.1
        mesh.polygons.foreach_set("use_smooth", np.ones(len(mesh.polygons), bool))
    if not len(mesh.materials) or all(m is None for m in mesh.materials):
        mesh.materials.clear()
        mesh.materials.append(scan_material(_has_attribute(obj, COLOR_ATTRIBUTE),
                                            _has_attribute(obj, "intensity"), tx))


# --------------------------------------------------------------------------- world and lights

def _sun_direction(elevation, azimuth):
    el, az = math.radians(elevation), math.radians(azimuth)
    return np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])


def setup_world(scene, options: FilmOptions, tx: DataTransaction | None = None):
    """World lighting: the environment map if given, else a Hosek-Wilkie sky matching the sun.

    Reuses the file's "ScanReel World" (its nodes are rebuilt), so a second setup adds nothing.
    """
    world = bpy.data.worlds.get(WORLD_NAME)
    if world is None:
        world = bpy.data.worlds.new(WORLD_NAME)
        if tx is not None:
            tx.add(world)
    nt = _new_tree(world)
    nodes, links = nt.nodes, nt.links
    for n in list(nodes):
        nodes.remove(n)
    out = nodes.new("ShaderNodeOutputWorld")
    bg = nodes.new("ShaderNodeBackground")
    bg.inputs["Strength"].default_value = options.environment_strength
    links.new(bg.outputs["Background"], out.inputs["Surface"])
    if options.environment is not None:
        img = bpy.data.images.load(str(Path(options.environment).resolve()), check_existing=True)
        if tx is not None:
            tx.add(img)
        if img.size[0] == 0:                  # loading is lazy: size forces it
            raise FilmError(f"{options.environment}: cannot read this environment map")
        env = nodes.new("ShaderNodeTexEnvironment")
        env.image = img
        coord = nodes.new("ShaderNodeTexCoord")
        mapping = nodes.new("ShaderNodeMapping")
        mapping.inputs["Rotation"].default_value[2] = math.radians(options.sun_azimuth)
        links.new(coord.outputs["Generated"], mapping.inputs["Vector"])
        links.new(mapping.outputs["Vector"], env.inputs["Vector"])
        links.new(env.outputs["Color"], bg.inputs["Color"])
    else:
        sky = nodes.new("ShaderNodeTexSky")
        sky.sky_type = 'HOSEK_WILKIE'
        sky.sun_direction = tuple(_sun_direction(options.sun_elevation, options.sun_azimuth))
        sky.turbidity = 2.5
        links.new(sky.outputs["Color"], bg.inputs["Color"])
        # The analytic sky is bright (a clear noon); scale it to a pleasant fill.
        bg.inputs["Strength"].default_value = 0.3 * options.environment_strength
    scene.world = world
    return world


def remove_film_lights() -> int:
    """Remove the lights an earlier setup made (objects tagged ``scanreel_light``, and their light
    data when nothing else uses it), so their names are free again; returns how many."""
    gone = 0
    for obj in [o for o in bpy.data.objects if o.get(LIGHT_TAG)]:
        data = obj.data
        bpy.data.objects.remove(obj)
        if data is not None and data.users == 0:
            bpy.data.lights.remove(data)
        gone += 1
    return gone


def add_lights(scene, bounds, options: FilmOptions, collection, tx: DataTransaction | None = None):
    """A sun (when its strength > 0) and rectangle area lights just under the top of ``bounds``.

    The lights of an earlier setup are replaced, not added to (no ``ScanReel Sun.001``).
    """
    remove_film_lights()
    lights = []
    if options.sun_strength > 0:
        sun = bpy.data.lights.new("ScanReel Sun", 'SUN')
        sun.energy = options.sun_strength
        sun.angle = math.radians(0.53)
        obj = bpy.data.objects.new("ScanReel Sun", sun)
        obj[LIGHT_TAG] = True
        for idb in (sun, obj):
            tx and tx.add(idb)
        d = _sun_direction(options.sun_elevation, options.sun_azimuth)
        # A sun shines along its local -Z: rotate -Z onto -d.
        q = cpath.look_at_quaternions(np.zeros((1, 3)), -d[None])[0]
        obj.rotation_mode = 'QUATERNION'
        obj.rotation_quaternion = q
        collection.objects.link(obj)
        lights.append(obj)
    if options.area_lights and options.area_power > 0:
        lo, hi = bounds
        size = hi - lo
        long_axis = 0 if size[0] >= size[1] else 1
        n = 2 if size[long_axis] > 1.5 * size[1 - long_axis] else 1
        for k in range(n):
            centre = (lo + hi) / 2
            if n == 2:
                centre[long_axis] = lo[long_axis] + size[long_axis] * (0.27 + 0.46 * k)
            centre[2] = lo[2] + 0.85 * size[2]
            light = bpy.data.lights.new(f"ScanReel Area {k + 1}", 'AREA')
            light.shape = 'RECTANGLE'
            sx = max(0.4 * size[0] / (n if long_axis == 0 else 1), 0.1)
            sy = max(0.4 * size[1] / (n if long_axis == 1 else 1), 0.1)
            light.size, light.size_y = float(sx), float(sy)
            light.energy = float(options.area_power * sx * sy)
            obj = bpy.data.objects.new(light.name, light)
            obj[LIGHT_TAG] = True
            for idb in (light, obj):
                tx and tx.add(idb)
            obj.location = centre            # area lights point down (-Z) by default
            collection.objects.link(obj)
            lights.append(obj)
    return lights


def setup_color_management(scene, options: FilmOptions) -> None:
    vs = scene.view_settings
    for transform in ("AgX", "Filmic", "Standard"):
        try:
            vs.view_transform = transform
            break
        except TypeError:
            continue
    vs.look = 'None'
    vs.exposure = options.exposure
    vs.gamma = 1.0
