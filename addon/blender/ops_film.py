"""Film sub-panel of the ScanReel sidebar, its settings and operators.

The operators only convert settings into a :class:`.film.FilmOptions` and call the :mod:`.film` package
(the same code ``render/movie.py`` runs): load a JSON camera path onto a camera, export a
camera's animation to JSON, dress the scene for the film, and render it.
"""

import bpy
from bpy.app.translations import pgettext_rpt as rpt_
from bpy.props import BoolProperty, EnumProperty, FloatProperty, IntProperty, StringProperty
from bpy_extras.io_utils import ExportHelper, ImportHelper

from .ops_common import begin_modal, cancelled, end_modal, finished, set_status
from .panels import ScanReelSubPanelMixin, split_layout

ENGINE_ITEMS = (
    ('CYCLES', "Cycles", "Path tracing on the CPU; renders scan points as real point clouds"),
    ('EEVEE', "EEVEE", "Rasteriser; fast with a GPU, slow on a CPU-only machine"),
    ('WORKBENCH', "Workbench", "Quick solid-shaded previews"),
)
FORMAT_ITEMS = (
    ('PNG', "PNG Frames", "8-bit PNG frames"),
    ('EXR', "Multilayer EXR", "Beauty, depth and normal passes with camera matrices in the header"),
    ('MP4', "MP4 Movie", "PNG frames, then an H.264 movie through FFMPEG"),
)
DEVICE_ITEMS = (
    ('AUTO', "Automatic", "The GPU backend set in Preferences > System, else the first of OptiX, CUDA, "
                          "HIP, Metal, oneAPI with a device, else the CPU"),
    ('CPU', "CPU", "Render on the CPU"),
    ('GPU', "GPU", "Render on a GPU (an error without one)"),
    ('OPTIX', "OptiX", "NVIDIA RTX (OptiX)"),
    ('CUDA', "CUDA", "NVIDIA (CUDA)"),
    ('HIP', "HIP", "AMD (HIP)"),
    ('METAL', "Metal", "Apple (Metal)"),
    ('ONEAPI', "oneAPI", "Intel (oneAPI)"),
)
SHOT_ITEMS = (
    ('AUTO', "Automatic", "Pick the shot from the data: walkthrough, turntable, flyover, tracking or orbit"),
    ('ORBIT', "Orbit", "Round the scan's center, the whole scan in frame"),
    ('TURNTABLE', "Turntable", "A full turn at a low angle round an object"),
    ('WALKTHROUGH', "Walkthrough", "From scanner station to scanner station"),
    ('FLYOVER', "Flyover", "A forward flight over aerial or terrain data"),
    ('TRACKING', "Tracking", "Along a long, thin scan (a scan line, a road), a short stretch at a time"),
)
MODE_ITEMS = (
    ('POINTS', "Points", "Render scan points as point clouds"),
    ('MESH', "Mesh", "Render meshes only"),
    ('BOTH', "Both", "Render points and meshes together"),
)


class FilmSettings(bpy.types.PropertyGroup):
    __slots__ = ()

    camera_path: StringProperty(name="Camera Path", description="Camera path JSON file (camera_paths/ format)",
                                default="", subtype='FILE_PATH')
    engine: EnumProperty(name="Engine", description="Render engine for the film", items=ENGINE_ITEMS,
                         default='CYCLES')
    device: EnumProperty(name="Device", description="Cycles render device", items=DEVICE_ITEMS,
                         default='AUTO')
    shot: EnumProperty(name="Shot", description="Camera path that Frame Scan generates", items=SHOT_ITEMS,
                       default='AUTO')
    use_frame_range: BoolProperty(name="Frame Range", description="Render only the frames from Start "
                                  "to End of the path", default=False)
    frame_start: IntProperty(name="Start", description="First frame to render", default=1, min=-1048574,
                             max=1048574)
    frame_end: IntProperty(name="End", description="Last frame to render", default=250, min=-1048574,
                           max=1048574)
    samples: IntProperty(name="Samples", description="Samples per pixel", default=64, min=1, max=65536,
                         soft_max=1024)
    resolution_x: IntProperty(name="Width", description="Frame width in pixels", default=1280, min=4,
                              max=16384, subtype='PIXEL')
    resolution_y: IntProperty(name="Height", description="Frame height in pixels", default=720, min=4,
                              max=16384, subtype='PIXEL')
    denoise: BoolProperty(name="Denoise", description="OpenImageDenoise on the CPU (Cycles)", default=False)
    output: StringProperty(name="Output", description="Folder for the frames, contact sheet and movie",
                           default="//film", subtype='DIR_PATH')
    file_format: EnumProperty(name="Format", description="What to write", items=FORMAT_ITEMS, default='PNG')
    mode: EnumProperty(name="Show", description="Which scan objects the film shows", items=MODE_ITEMS,
                       default='BOTH')
    exposure: FloatProperty(name="Exposure", description="Exposure in stops (AgX view transform)",
                            default=0.0, min=-10.0, max=10.0, soft_min=-4.0, soft_max=4.0)
    environment: StringProperty(name="Environment", description="HDR/EXR environment map; empty for a "
                                "procedural sky", default="", subtype='FILE_PATH')
    sun_strength: FloatProperty(name="Sun", description="Sun strength (0 for no sun)", default=3.0,
                                min=0.0, max=1000.0, soft_max=20.0)
    area_lights: BoolProperty(name="Area Lights", description="Rectangle lights under the top of the scene",
                              default=True)
    # W per m² of light: Blender has no unit for it (unit='POWER' would show plain watts)
    area_power: FloatProperty(name="Area Power", description="Power of the area lights in watts "
                              "per square metre of light (a light's power grows with its size)",
                              default=40.0, min=0.0, max=10000.0, soft_max=500.0)
    point_radius: FloatProperty(name="Point Radius", description="Point radius; 0 measures it from "
                                "the point spacing", default=0.0, min=0.0, max=10.0, soft_max=0.1,
                                subtype='DISTANCE', unit='LENGTH')
    scheduler: StringProperty(name="Scheduler", description="Dask scheduler that renders the frames "
                              "(tcp://HOST:8786, or local:N for N processes on this machine); empty "
                              "renders here. Needs Dask in Blender's Python and an output folder the "
                              "workers share", default="")


def options_from_settings(settings, scene):
    """Plain :class:`FilmOptions` from the panel settings (paths made absolute)."""
    from pathlib import Path

    from . import preferences
    from .film import FilmOptions

    env = bpy.path.abspath(settings.environment) if settings.environment else None
    return FilmOptions(
        engine=settings.engine, samples=settings.samples,
        resolution=(settings.resolution_x, settings.resolution_y), denoise=settings.denoise,
        output=Path(bpy.path.abspath(settings.output)) if settings.output else Path(),
        format=settings.file_format.lower(),
        mode=settings.mode.lower(), exposure=settings.exposure, environment=Path(env) if env else None,
        sun_strength=settings.sun_strength, area_lights=settings.area_lights,
        area_power=settings.area_power, point_radius=settings.point_radius or None,
        frames=(settings.frame_start, settings.frame_end) if settings.use_frame_range else None,
        # the add-on preferences give the defaults a film's own settings did not change
        device=settings.device if settings.is_property_set("device") else preferences.render_device(),
        threads=preferences.render_threads())


def _active_camera(context):
    obj = context.active_object
    if obj is not None and obj.type == 'CAMERA':
        return obj
    return None


class OBJECT_OT_scanreel_camera_path_load(bpy.types.Operator, ImportHelper):
    """Key a camera along a JSON camera path (the active camera, or a new scene camera)"""

    bl_idname = "object.scanreel_camera_path_load"
    bl_label = "Load Camera Path"
    bl_options = {'REGISTER', 'UNDO'}

    filename_ext = ".json"
    filter_glob: StringProperty(default="*.json", options={'HIDDEN'})

    def execute(self, context):
        from ..core import camera_path as cpath
        from . import film
        from .mesh_bridge import DataTransaction

        scene = context.scene
        try:
            path = cpath.read_path(self.filepath)
            with DataTransaction() as tx:
                cam = _active_camera(context)
                if cam is None:
                    cam = film.ensure_camera(scene, tx=tx) if scene.camera is None else scene.camera
                samples = film.apply_path(scene, cam, path)
        except ValueError as exc:
            return cancelled(self, exc)
        scene.scanreel.film.camera_path = self.filepath
        warning = path_fit_warning(scene, path)
        if warning:
            self.report({'WARNING'}, warning)
        return finished(self, rpt_("{:s}: {:d} frames from {:s}").format(
            cam.name, len(samples.frames), path.name or self.filepath))


def path_fit_warning(scene, path) -> str:
    """A warning when most of ``path`` lies away from the scene's scan (written for another site),
    or comes too close to it; "" when it fits or the scene has no scan."""
    from ..core import camera_path as cpath
    from ..core import shots
    from . import film

    points, meshes = film.film_objects(scene)
    if not points and not meshes:
        return ""
    frame = film.scene_site_frame(scene)
    resolved = film.resolve_for_scene(scene, path)
    out = cpath.outside_fraction(resolved, frame)
    if out > 0:
        return (f"{path.name or 'camera path'}: the camera is far outside the scan's bounds in "
                f"{100 * out:.0f} % of the frames (a path for another site?); try Frame Scan")
    report = shots.check_clearance(resolved, film.scene_site(scene))
    return "" if report.ok else report.message(path.name or "camera path")


def generate_shot(scene, shot="AUTO", objects=None):
    """Generate ``shot`` for the scene's scan (or ``objects``), save it as JSON in the user folder
    (next to the saved .blend, else the extension's user folder) and make it the panel's path."""
    from ..core import shots
    from ..formats.camera_path_file import write_path
    from . import film

    site = film.scene_site(scene, objects)
    path = shots.make_shot(shot.lower(), site, fps=scene.render.fps / scene.render.fps_base)
    file = film.user_folder(scene, "camera_paths") / f"{path.name.lower().replace(' ', '_')}.json"
    write_path(path, file)
    scene.scanreel.film.camera_path = str(file)
    return path


class OBJECT_OT_scanreel_frame_scan(bpy.types.Operator):
    """Generate a camera path that frames the active scan (or every scan object): walkthrough, turntable, flyover, tracking or orbit, saved as JSON"""

    bl_idname = "object.scanreel_frame_scan"
    bl_label = "Frame Scan"
    bl_options = {'REGISTER', 'UNDO'}

    @classmethod
    def poll(cls, context):
        from . import film

        points, meshes = film.film_objects(context.scene)
        if not points and not meshes:
            cls.poll_message_set("Import a scan first")
            return False
        return True

    def execute(self, context):
        from ..core import shots
        from . import film
        from .mesh_bridge import DataTransaction

        scene = context.scene
        settings = scene.scanreel.film
        obj = context.active_object
        points, meshes = film.film_objects(scene)
        objects = [obj] if obj is not None and obj in points + meshes else None
        try:
            path = generate_shot(scene, settings.shot, objects)
            site = film.scene_site(scene, objects)
            with DataTransaction() as tx:
                cam = _active_camera(context) or scene.camera or film.ensure_camera(scene, tx=tx)
                samples = film.apply_path(scene, cam, path)
                cam.data.clip_start = shots.near_clip(site.diagonal)
                cam.data.clip_end = max(100.0, 3 * site.diagonal)
        except (ValueError, OSError) as exc:
            return cancelled(self, exc)
        report = shots.check_clearance(path, site)
        if not report.ok:
            self.report({'WARNING'}, report.message(path.name))
        return finished(self, rpt_("{:s} for a {:s} scan: {:d} frames on {:s}, saved to {:s}").format(
            path.name, shots.classify(site), len(samples.frames), cam.name, settings.camera_path))


class OBJECT_OT_scanreel_camera_path_export(bpy.types.Operator, ExportHelper):
    """Write the active camera's animation to a JSON camera path"""

    bl_idname = "object.scanreel_camera_path_export"
    bl_label = "Export Camera Path"
    bl_options = {'REGISTER'}

    filename_ext = ".json"
    filter_glob: StringProperty(default="*.json", options={'HIDDEN'})
    step: IntProperty(name="Step", description="Write a key every n-th frame", default=1, min=1, max=1000)

    @classmethod
    def poll(cls, context):
        if _active_camera(context) is None:
            cls.poll_message_set("Active object is not a camera")
            return False
        return True

    def execute(self, context):
        import numpy as np

        from ..core import camera_path as cpath
        from ..formats.camera_path_file import write_path
        from . import camera_bridge, film

        scene = context.scene
        cam = _active_camera(context)
        frames = np.arange(scene.frame_start, scene.frame_end + 1, self.step)
        if frames[-1] != scene.frame_end:
            frames = np.append(frames, scene.frame_end)
        try:
            s = camera_bridge.read_camera(scene, cam, frames, film.scene_offset(scene))
            path = cpath.path_from_samples(
                s.frames, s.locations, s.rotations, s.lens,
                focus_distance=s.focus_distance if s.use_dof else None,
                fstop=s.fstop if s.use_dof else None, fps=s.fps, name=cam.name,
                interpolation="LINEAR" if self.step == 1 else "CATMULL_ROM")
            write_path(path, self.filepath)
        except (ValueError, OSError) as exc:
            return cancelled(self, exc)
        return finished(self, rpt_("Wrote {:d} keys to {:s}").format(len(frames), self.filepath))


class RENDER_OT_scanreel_film_setup(bpy.types.Operator):
    """Dress the scene for the film: scan materials, points, lights, sky, camera path, render settings"""

    bl_idname = "render.scanreel_film_setup"
    bl_label = "Set Up Film"
    bl_options = {'REGISTER', 'UNDO'}

    @classmethod
    def poll(cls, context):
        from . import film

        if not context.scene.scanreel.film.camera_path and not any(film.film_objects(context.scene)):
            cls.poll_message_set("Choose a camera path file or import a scan first")
            return False
        return True

    def execute(self, context):
        from ..core import camera_path as cpath
        from . import film

        settings = context.scene.scanreel.film
        try:
            if not settings.camera_path:
                # the panel's default: a shot generated from the scan (as Frame Scan makes)
                path = generate_shot(context.scene, settings.shot)
            else:
                path = cpath.read_path(bpy.path.abspath(settings.camera_path))
            result = film.build_film_scene(context.scene, path, options_from_settings(settings, context.scene))
        except (ValueError, OSError) as exc:
            return cancelled(self, exc)
        return finished(self, rpt_("Film scene: {:d} point and {:d} mesh object(s), {:d} frames").format(
            result.n_points_objects, result.n_mesh_objects, len(result.samples.frames)))


class RENDER_OT_scanreel_film_render(bpy.types.Operator):
    """Render the film's frames (resumable: finished frames are skipped; Esc stops between frames)"""

    bl_idname = "render.scanreel_film_render"
    bl_label = "Render Film"
    bl_options = {'REGISTER'}

    _timer = None

    @classmethod
    def poll(cls, context):
        if context.scene.camera is None:
            cls.poll_message_set("The scene has no camera (use Set Up Film)")
            return False
        return True

    def _plan(self, context):
        """Read the settings into (path, options, out_dir, frames); raises ValueError."""
        from pathlib import Path

        from ..core import camera_path as cpath
        from . import film

        scene = context.scene
        settings = scene.scanreel.film
        options = options_from_settings(settings, scene)
        options.output = film.output_folder(settings.output)
        options.validate()
        if settings.camera_path:
            path = cpath.read_path(bpy.path.abspath(settings.camera_path))
        else:
            path = cpath.CameraPath(keyframes=[], frame_start=scene.frame_start, frame_end=scene.frame_end,
                                    fps=scene.render.fps / scene.render.fps_base)
        film.configure_render(scene, options, path.fps)
        return path, options, Path(options.output), film.shot_frames(path, options)

    def _cluster_job(self, context, path, options, out_dir, frames):
        from .film.cluster import ClusterFilmJob

        return ClusterFilmJob(context.scene, path, options, out_dir, frames,
                              context.scene.scanreel.film.scheduler, progress=print)

    def execute(self, context):
        """Synchronous: scripts and background mode (where modal operators never run)."""
        from . import film

        saved = film.save_render_settings(context.scene)
        try:
            path, options, out_dir, frames = self._plan(context)
            if context.scene.scanreel.film.scheduler.strip():
                job = self._cluster_job(context, path, options, out_dir, frames)
                try:
                    job.start()
                    job.wait()
                finally:
                    job.stop()
                report = job.finish()
                return finished(self, rpt_("{:d} frames rendered on the cluster, {:d} skipped into {:s}")
                                .format(len(report.rendered), len(report.skipped), str(options.output)))
            wm = context.window_manager
            wm.progress_begin(*path.frame_range)
            try:
                report = film.render_shot(context.scene, path, options, out_dir,
                                          progress=lambda s: (print(s), self.report({'INFO'}, s)))
            finally:
                wm.progress_end()
        except ValueError as exc:
            return cancelled(self, exc)
        finally:
            film.restore_render_settings(context.scene, saved)   # the user's settings come back
        return finished(self, rpt_("{:d} frames rendered, {:d} skipped into {:s}").format(
            len(report.rendered), len(report.skipped), str(options.output)))

    def invoke(self, context, event):
        """From the UI: one frame per timer tick, so the progress bar moves and Esc can stop it."""
        from . import film

        if bpy.app.background:
            return self.execute(context)
        self._saved = film.save_render_settings(context.scene)
        try:
            self._path, self._options, self._out_dir, frames = self._plan(context)
        except ValueError as exc:
            film.restore_render_settings(context.scene, self._saved)
            return cancelled(self, exc)
        self._todo = list(frames)
        self._n_frames = len(frames)
        self._rendered = []
        self._job = None
        if context.scene.scanreel.film.scheduler.strip():
            # On a cluster: a client subprocess renders, this session only watches the frames.
            try:
                self._job = self._cluster_job(context, self._path, self._options, self._out_dir, frames)
                self._job.start()
            except ValueError as exc:
                film.restore_render_settings(context.scene, self._saved)
                return cancelled(self, exc)
            return begin_modal(self, context, 0.5, max(1, self._job.n_todo))
        return begin_modal(self, context, 0.05, max(1, self._n_frames))

    def _modal_cluster(self, context, event):
        job = self._job
        if event.type == 'ESC':
            job.stop()
            self._end(context)
            self.report({'WARNING'}, rpt_("Film stopped: {:d} frames rendered on the cluster, {:d} left "
                                          "(Render Film again resumes)").format(job.n_done,
                                                                               job.n_todo - job.n_done))
            return {'CANCELLED'}
        if event.type != 'TIMER':
            return {'PASS_THROUGH'}
        running = job.poll()
        context.window_manager.progress_update(job.n_done)
        set_status(context, f"ScanReel film on {job.scheduler}: {job.n_done}/{job.n_todo} frames, "
                            f"Esc to stop")
        if running:
            return {'RUNNING_MODAL'}
        try:
            report = job.finish()
        except ValueError as exc:
            self._end(context)
            return cancelled(self, exc)
        self._end(context)
        return finished(self, rpt_("{:d} frames rendered on the cluster, {:d} skipped into {:s}").format(
            len(report.rendered), len(report.skipped), str(self._out_dir)))

    def _end(self, context):
        from . import film

        end_modal(self, context)
        film.restore_render_settings(context.scene, self._saved)

    def modal(self, context, event):
        from . import film

        if getattr(self, "_job", None) is not None:
            return self._modal_cluster(context, event)
        if event.type == 'ESC':
            self._end(context)
            self.report({'WARNING'}, rpt_("Film stopped: {:d} frames rendered, {:d} left (Render Film "
                                          "again resumes)").format(len(self._rendered), len(self._todo)))
            return {'CANCELLED'}
        if event.type != 'TIMER':
            return {'PASS_THROUGH'}
        frame = self._todo.pop(0)
        try:
            report = film.render_frames(context.scene, self._out_dir, [frame], self._options.format,
                                        progress=print, settings=film.frame_settings(self._options))
            self._rendered += report.rendered
            done = self._n_frames - len(self._todo)
            context.window_manager.progress_update(done)
            set_status(context, f"ScanReel film: frame {frame} ({done}/{self._n_frames}), Esc to stop")
            if self._todo:
                return {'RUNNING_MODAL'}
            film.finish_shot(self._path, self._options, self._out_dir, bool(self._rendered), progress=print,
                             report=report)
        except ValueError as exc:
            self._end(context)
            return cancelled(self, exc)
        self._end(context)
        return finished(self, rpt_("{:d} frames rendered, {:d} skipped into {:s}").format(
            len(self._rendered), self._n_frames - len(self._rendered), str(self._out_dir)))


class VIEW3D_PT_scanreel_film(ScanReelSubPanelMixin, bpy.types.Panel):
    bl_label = "Film"

    def draw(self, context):
        layout = split_layout(self.layout)
        settings = context.scene.scanreel.film
        col = layout.column()
        col.prop(settings, "camera_path")
        row = col.row(align=True)
        row.operator("object.scanreel_camera_path_load", text="Load Path", icon='IMPORT')
        row.operator("object.scanreel_camera_path_export", text="Export", icon='EXPORT')
        row = col.row(align=True)
        row.prop(settings, "shot", text="")
        row.operator("object.scanreel_frame_scan", icon='VIEW_CAMERA')
        col = layout.column()
        col.prop(settings, "engine")
        if settings.engine == 'CYCLES':
            col.prop(settings, "device")
        col.prop(settings, "samples")
        sub = col.column(align=True)
        sub.prop(settings, "resolution_x", text="Resolution X")
        sub.prop(settings, "resolution_y", text="Y")
        col.prop(settings, "denoise")
        col.prop(settings, "mode")
        col = layout.column()
        col.prop(settings, "environment")
        col.prop(settings, "sun_strength")
        col.prop(settings, "area_lights")
        col.prop(settings, "area_power")
        col.prop(settings, "exposure")
        col.prop(settings, "point_radius")
        col = layout.column()
        col.prop(settings, "file_format")
        col.prop(settings, "output")
        col.prop(settings, "use_frame_range")
        sub = col.column(align=True)
        sub.active = settings.use_frame_range
        sub.prop(settings, "frame_start")
        sub.prop(settings, "frame_end", text="End")
        layout.prop(settings, "scheduler")
        layout.operator("render.scanreel_film_setup", icon='SCENE')
        layout.operator("render.scanreel_film_render", icon='RENDER_ANIMATION')


classes = (FilmSettings, OBJECT_OT_scanreel_camera_path_load, OBJECT_OT_scanreel_frame_scan,
           OBJECT_OT_scanreel_camera_path_export,
           RENDER_OT_scanreel_film_setup, RENDER_OT_scanreel_film_render, VIEW3D_PT_scanreel_film)
