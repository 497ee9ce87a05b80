"""Mesh files that the film imports with Blender's own importers, by suffix. No bpy here:
``render/movie.py`` asks whether an input is a mesh before bpy loads (a film of meshes starts
no simplifier compile), and ``addon/blender/film/inputs.py`` runs the importer named here.
A ``.ply`` is a mesh only when it has faces (:func:`addon.formats.ply.ply_has_faces`)."""

#: suffix -> (bpy.ops category, operator name) of Blender's importer
MESH_IMPORTERS = {
    ".obj": ("wm", "obj_import"),
    ".stl": ("wm", "stl_import"),
    ".glb": ("import_scene", "gltf"),
    ".gltf": ("import_scene", "gltf"),
}
