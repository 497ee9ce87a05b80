"""The film on a Dask cluster: a scheduler and two worker processes on 127.0.0.1, started and
stopped here, and ``render/movie.py --scheduler`` run as users run it (tiny Cycles renders)."""

import json
import os
import subprocess
import sys
import time

import numpy as np
import pytest

from tests.dask_local import LocalDaskCluster, free_port

from conftest import MOVIE, ROOT, TINY, image_pixels, run_movie, write_path

pytest.importorskip("distributed")
pytestmark = pytest.mark.slow


@pytest.fixture
def dask_cluster(tmp_path):
    cluster = LocalDaskCluster(2, tmp_path)
    yield cluster
    cluster.close()


def _frames(folder):
    return sorted(folder.glob("frame_*.png"))


def test_cluster_film_equals_single_process_and_resumes(tmp_path, room_ply, dask_cluster):
    path = write_path(tmp_path / "shot.json", n_frames=4)
    common = ["--input", room_ply, "--path", path] + TINY
    r = run_movie(common + ["--output", tmp_path / "cluster", "--scheduler", dask_cluster.address],
                  timeout=600)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    shot = tmp_path / "cluster" / "shot"
    assert [p.name for p in _frames(shot)] == [f"frame_{f:04d}.png" for f in range(1, 5)]
    assert (shot / "contact_sheet.png").is_file()
    assert r.stdout.count(" of shot done (") == 4          # one progress line per frame
    assert "cluster ETA" in r.stdout
    log = json.loads((tmp_path / "cluster" / ".cluster" / "tasks.json").read_text())["tasks"]
    rendered = [f for task in log for f in task["rendered"]]
    assert sorted(rendered) == [1, 2, 3, 4]                # every frame exactly once
    assert len({task["pid"] for task in log}) == 2         # both workers took tasks
    assert not list(shot.glob(".*part*"))

    single = run_movie(common + ["--output", tmp_path / "single"], timeout=600)
    assert single.returncode == 0, single.stderr[-2000:]
    for a, b in zip(image_pixels(_frames(shot)), image_pixels(_frames(tmp_path / "single" / "shot"))):
        assert np.array_equal(a, b)                        # the same pixels as one process

    # Stopped half way: only the missing frames are rendered again.
    (shot / "frame_0003.png").unlink()
    again = run_movie(common + ["--output", tmp_path / "cluster", "--scheduler", dask_cluster.address],
                      timeout=600)
    assert again.returncode == 0, again.stderr[-2000:]
    assert "1 frame(s) to render in 1 task(s)" in again.stdout
    log = json.loads((tmp_path / "cluster" / ".cluster" / "tasks.json").read_text())["tasks"]
    assert [f for task in log for f in task["rendered"]] == [3]


def test_worker_killed_mid_frame_is_redone_elsewhere(tmp_path, room_ply, dask_cluster):
    path = write_path(tmp_path / "shot.json", n_frames=4)
    out = tmp_path / "out"
    shot = out / "shot"
    cmd = [sys.executable, str(MOVIE), "--input", str(room_ply), "--path", str(path), *TINY,
           "--samples", "64", "--output", str(out), "--scheduler", dask_cluster.address,
           "--frames-per-task", "2"]
    client = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        # Kill worker 0 (and the Blender it started) while a frame is being rendered.
        deadline = time.time() + 400
        while not (shot.is_dir() and list(shot.glob(".frame_*.lock"))):
            assert client.poll() is None and time.time() < deadline, "no frame was started"
            time.sleep(0.2)
        dask_cluster.kill_worker(0)
        output, _ = client.communicate(timeout=600)
    finally:
        if client.poll() is None:
            client.kill()
    assert client.returncode == 0, output[-3000:]
    assert [p.name for p in _frames(shot)] == [f"frame_{f:04d}.png" for f in range(1, 5)]
    for p in _frames(shot):
        assert image_pixels([p])[0].std() > 0.01                 # whole, decodable frames
    assert not list(shot.glob(".*part*"))
    log = json.loads((out / ".cluster" / "tasks.json").read_text())["tasks"]
    rendered = [f for task in log for f in task["rendered"]]
    assert sorted(set(rendered)) == [1, 2, 3, 4] and len(rendered) == 4


def test_unreachable_scheduler_is_one_clear_line(tmp_path, room_ply):
    path = write_path(tmp_path / "shot.json", n_frames=2)
    r = run_movie(["--input", room_ply, "--path", path, *TINY, "--output", tmp_path / "o",
                   "--scheduler", f"tcp://127.0.0.1:{free_port()}"], timeout=300)
    assert r.returncode == 1
    assert "cannot reach the Dask scheduler" in r.stderr
    assert not list((tmp_path / "o" / "shot").glob("frame_*"))


def test_film_panel_scheduler_renders_on_a_local_cluster(tmp_path, room_ply, blender):
    """Render Film with the Film panel's Scheduler set: the scene as it is, on ``local:1``
    through the client subprocess, its worker's Blender preloaded with the scene; the same
    pixels as rendering here; a rerun renders only a missing frame."""
    bpy = blender
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.wm.ply_import(filepath=str(room_ply))
    settings = bpy.context.scene.scanreel.film
    settings.camera_path = str(write_path(tmp_path / "shot.json", n_frames=3))
    settings.engine, settings.samples, settings.denoise = 'CYCLES', 4, False
    settings.resolution_x, settings.resolution_y, settings.sun_strength = 48, 27, 0.0
    settings.mode = 'MESH'
    assert bpy.ops.render.scanreel_film_setup() == {'FINISHED'}

    settings.output = str(tmp_path / "here")
    assert bpy.ops.render.scanreel_film_render() == {'FINISHED'}
    settings.output = str(tmp_path / "cluster")
    settings.scheduler = "local:1"
    try:
        assert bpy.ops.render.scanreel_film_render() == {'FINISHED'}
        out = tmp_path / "cluster"
        assert [p.name for p in _frames(out)] == [f"frame_{f:04d}.png" for f in (1, 2, 3)]
        assert (out / "contact_sheet.png").is_file()
        log = json.loads((out / ".cluster" / "tasks.json").read_text())["tasks"]
        assert sorted(f for task in log for f in task["rendered"]) == [1, 2, 3]
        assert all(task["pid"] != os.getpid() for task in log)        # rendered by the worker
        # The worker's Blender loaded the scene before its first task came (the plan's preload),
        # as movie.py --scheduler's do: no task waited for a scene load.
        assert [task["scene_ready"] for task in log] == [True] * len(log)
        for a, b in zip(image_pixels(_frames(out)), image_pixels(_frames(tmp_path / "here"))):
            assert np.array_equal(a, b)

        (out / "frame_0002.png").unlink()
        assert bpy.ops.render.scanreel_film_render() == {'FINISHED'}
        log = json.loads((out / ".cluster" / "tasks.json").read_text())["tasks"]
        assert [f for task in log for f in task["rendered"]] == [2]

        settings.scheduler = "local:0"
        with pytest.raises(RuntimeError, match="local:N with N >= 1"):
            bpy.ops.render.scanreel_film_render()
    finally:
        settings.scheduler = ""


FAKE_SERVER = """
import sys
print("SCANREEL-SERVE-READY", flush=True)
for line in sys.stdin:
    print("GOT " + line.strip(), flush=True)
    if '"frames"' in line:
        print("SCANREEL-TASK-DONE " + '{"rendered": [1], "skipped": []}', flush=True)
"""


def test_servers_started_early_survive_the_upload_and_are_preloaded_once(tmp_path, monkeypatch):
    """What hides a worker's Blender start: ``movie.py --scheduler local:N`` starts the servers
    before Dask is up (farm_task.start_servers); Dask's upload_file then reloads the module in
    that process, which must keep them; warm() counts the threads of each in-process worker;
    preload() asks each idle server once, ahead of its first task. (A stand-in server here:
    a Python that echoes what it is sent.)"""
    import asyncio
    import importlib
    import shutil
    from types import SimpleNamespace

    name = "scanreel_farm_task_under_test"
    shutil.copyfile(ROOT / "addon" / "blender" / "film" / "farm_task.py", tmp_path / f"{name}.py")
    monkeypatch.syspath_prepend(str(tmp_path))
    fm = importlib.import_module(name)
    prefix = [sys.executable, "-c", FAKE_SERVER]
    try:
        assert fm.start_servers(prefix, 2) == 2
        first = list(fm._idle)
        fm = importlib.reload(fm)                      # as distributed.utils.import_file does
        assert fm._idle == first and all(s.alive() for s in first)
        assert fm.start_servers(prefix, 2) == 0

        def worker(address, threads):
            return SimpleNamespace(address=address, state=SimpleNamespace(nthreads=threads))
        assert asyncio.run(fm.warm(prefix, dask_worker=worker("w1", 1))) is False
        assert asyncio.run(fm.warm(prefix, dask_worker=worker("w2", 1))) is False
        assert asyncio.run(fm.warm(prefix, dask_worker=worker("w3", 1))) is True   # a third thread
        assert len(fm._idle) == 3

        scene = {"input": "scene.blend", "path": "shot.json", "options_file": "options.json"}
        assert fm.preload(prefix, scene) == 3
        assert fm.preload(prefix, scene) == 0          # once per server
        done = fm.render_task(prefix, dict(scene, frames=[1, 1]))
        assert done["rendered"] == [1]
        server = next(s for s in fm._idle if s.proc.pid == done["server_pid"])
        got = [line for line in server.tail if line.startswith("GOT ")]
        assert json.loads(got[0][4:]) == {"preload": scene}          # the scene came first
        assert json.loads(got[1][4:]) == dict(scene, frames=[1, 1])
    finally:
        servers = list(fm._idle)
        assert fm.stop_servers() == len(servers)
    assert all(s.proc.poll() is not None for s in servers)


def test_server_reads_lines_that_arrive_together(blender, monkeypatch):
    """A worker writes the scene's preload and the first task back to back: the server must see
    both, though select() cannot see a line that a buffered sys.stdin has read already."""
    from addon.blender.film import cluster

    r, w = os.pipe()
    os.write(w, b'{"preload": {"input": "a"}}\n{"input": "a", "frames": [1, 2]}\n')
    with os.fdopen(r) as stdin:
        monkeypatch.setattr(sys, "stdin", stdin)
        lines = cluster._stdin_lines(idle_seconds=2.0)
        assert json.loads(next(lines)) == {"preload": {"input": "a"}}
        assert json.loads(next(lines)) == {"input": "a", "frames": [1, 2]}
        t0 = time.monotonic()
        os.write(w, b'{"last": true}')                 # no newline, then the end of input
        os.close(w)
        assert json.loads(next(lines)) == {"last": True}
        assert list(lines) == [] and time.monotonic() - t0 < 1.9
