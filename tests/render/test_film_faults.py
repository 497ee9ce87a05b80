"""Fault suite for the film: full disk, a kill at every stage of writing a frame, a rerun with other
settings, two processes at once, and unchecked numeric arguments.

What must hold in every case: no partial frame ever counts as finished, the exit status says
what happened (``render/movie.py``: 0 done, 1 bad input, 4 a frame could not be written, 5 frames
missing), and nothing already finished is lost. Renders are tiny (Workbench, 32x18).

The full-disk test mounts a small tmpfs when it may (root on Linux); otherwise it injects the
failure with ``RLIMIT_FSIZE`` (writes fail with EFBIG instead of ENOSPC, same code path).
"""

import json
import os
import resource
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from addon.formats.images import png_is_whole
from tests.render.conftest import MOVIE, ROOT, run_movie, write_path
from tests.render.test_movie import check, png_pixels, rendered_frames

pytestmark = pytest.mark.slow

SMALL = ["--resolution", "32x18", "--engine", "WORKBENCH", "--samples", "1", "--no-denoise",
         "--sun-strength", "0"]


def _finished(shot):
    """{frame number: sidecar record} for frames whose sidecar matches the file."""
    import hashlib
    done = {}
    for frame in sorted(shot.glob("frame_*.png")):
        side = frame.with_name(frame.name + ".done")
        if not side.is_file():
            continue
        record = json.loads(side.read_text())
        data = frame.read_bytes()
        if record["bytes"] == len(data) and record["sha256"] == hashlib.sha256(data).hexdigest():
            done[int(frame.stem[-4:])] = record
    return done


def _assert_whole(shot, size=(18, 32)):
    """Every frame under a final name decodes fully at ``size`` and has its sidecar."""
    finished = _finished(shot)
    for frame in shot.glob("frame_*.png"):
        assert png_is_whole(frame), f"{frame.name} is not a whole PNG"
        assert png_pixels(frame).shape[:2] == size
        assert int(frame.stem[-4:]) in finished, f"{frame.name} has no matching sidecar"
    return finished


# --------------------------------------------------------------------------- full disk

def _try_tmpfs(folder, size):
    if os.geteuid() != 0 or not shutil.which("mount"):
        return False
    folder.mkdir(parents=True, exist_ok=True)
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(folder)],
                       capture_output=True)
    return r.returncode == 0


def test_full_disk_loses_nothing_and_says_so(tmp_path, room_ply):
    n = 8
    path = write_path(tmp_path / "disk.json", n_frames=n)
    out = tmp_path / "film"
    args = ["--input", room_ply, "--path", path, "--output", out] + SMALL
    shot = out / "disk"
    mounted = _try_tmpfs(out, "40k")
    try:
        if mounted:
            r = run_movie(args)
        else:
            # no mount allowed: every write past 2 KB fails (EFBIG), so the first frame fails
            def limit():
                signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
                resource.setrlimit(resource.RLIMIT_FSIZE, (2048, 2048))
            r = subprocess.run([sys.executable, str(MOVIE)] + [str(a) for a in args], cwd=ROOT,
                               capture_output=True, text=True, timeout=180, preexec_fn=limit)
        assert r.returncode == 4, f"rc {r.returncode}\n{r.stdout[-2000:]}\n{r.stderr[-2000:]}"
        last = r.stderr.strip().splitlines()[-1]
        assert "frame" in last and "rerun to continue" in last, last
        if mounted:
            assert "disk is full" in last or "incomplete file" in last, last
        kept = _assert_whole(shot) if shot.exists() else {}
        assert len(kept) < n
        assert not [p.name for p in shot.glob(".*.part-*")] if shot.exists() else True
        before = {f: (shot / f"frame_{f:04d}.png").read_bytes() for f in kept}
        if mounted:
            subprocess.run(["mount", "-o", "remount,size=8m", str(out)], check=True)
            r = check(run_movie(args))
        else:
            r = check(run_movie(args))
        assert sorted(rendered_frames(r.stdout)) == sorted(set(range(1, n + 1)) - set(kept))
        finished = _assert_whole(shot)
        assert sorted(finished) == list(range(1, n + 1))
        for f, data in before.items():                  # nothing finished was lost or redone
            assert (shot / f"frame_{f:04d}.png").read_bytes() == data
        assert png_is_whole(shot / "contact_sheet.png")
        assert not [p.name for p in shot.iterdir() if p.name.startswith(".")]
    finally:
        if mounted:
            subprocess.run(["umount", "-l", str(out)])


# --------------------------------------------------------------------------- kills

def test_a_kill_at_every_stage_of_writing_a_frame(tmp_path, room_ply):
    """The states a kill leaves at each stage, made by hand from a finished film, then a rerun.

    Stages of one frame: (1) Blender writing the temporary file, (2) the temporary file whole but
    not checked, (3) the sidecar being written, (4) the sidecar written but the frame not yet
    renamed, (5) renamed (finished). Plus the old full-disk leftovers: a truncated and a 0-byte
    file under the final name.
    """
    n = 7
    path = write_path(tmp_path / "kill.json", n_frames=n)
    out = tmp_path / "film"
    args = ["--input", room_ply, "--path", path, "--output", out, "--no-contact-sheet"] + SMALL
    check(run_movie(args))
    shot = out / "kill"
    good = _assert_whole(shot)
    assert sorted(good) == list(range(1, n + 1))
    frame = {f: shot / f"frame_{f:04d}.png" for f in range(1, n + 1)}
    side = {f: shot / f"frame_{f:04d}.png.done" for f in range(1, n + 1)}
    data = {f: frame[f].read_bytes() for f in frame}
    pid = 999999
    # (1) killed while Blender wrote: a partial temporary file, no final frame
    frame[1].unlink(), side[1].unlink()
    (shot / f".frame_0001.part-{pid}.png").write_bytes(data[1][:len(data[1]) // 2])
    # (2) temporary file whole, killed before the check
    frame[2].unlink(), side[2].unlink()
    (shot / f".frame_0002.part-{pid}.png").write_bytes(data[2])
    # (3) killed while writing the sidecar: its partial temporary file
    frame[3].unlink(), side[3].unlink()
    (shot / f".frame_0003.part-{pid}.png").write_bytes(data[3])
    (shot / f".frame_0003.png.part-{pid}.done").write_text('{"frame": 3, "sett')
    # (4) sidecar in place, frame not yet renamed
    frame[4].unlink()
    (shot / f".frame_0004.part-{pid}.png").write_bytes(data[4])
    # old full-disk leftovers under the final name: truncated, and empty (no sidecar)
    frame[5].write_bytes(data[5][:40]), side[5].unlink()
    frame[6].write_bytes(b""), side[6].unlink()
    # (5) frame 7 stays finished
    r = check(run_movie(args))
    assert sorted(rendered_frames(r.stdout)) == [1, 2, 3, 4, 5, 6]
    assert f"1 of {n} frames already done" in r.stdout
    finished = _assert_whole(shot)
    assert sorted(finished) == list(range(1, n + 1))
    assert frame[7].read_bytes() == data[7]
    assert not [p.name for p in shot.iterdir() if p.name.startswith(".")]
    assert not (shot / "superseded").exists()     # partial files are not worth keeping


def test_killed_renders_resume_without_counting_partials(tmp_path, room_ply):
    """Real SIGKILLs at arbitrary moments, three times over, then a run to the end."""
    import time
    n = 12
    path = write_path(tmp_path / "k.json", n_frames=n)
    out = tmp_path / "film"
    args = ["--input", room_ply, "--path", path, "--output", out, "--no-contact-sheet"] + SMALL
    shot = out / "k"
    for delay in (0.0, 0.15, 0.4):
        proc = subprocess.Popen([sys.executable, str(MOVIE)] + [str(a) for a in args], cwd=ROOT,
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            deadline = time.time() + 120
            start = len(_finished(shot)) if shot.exists() else 0
            while time.time() < deadline and (not shot.exists() or len(_finished(shot)) <= start):
                time.sleep(0.02)
            time.sleep(delay)
            proc.send_signal(signal.SIGKILL)
            proc.wait(30)
        finally:
            if proc.poll() is None:
                proc.kill()
        _assert_whole(shot)
    check(run_movie(args))
    assert sorted(_assert_whole(shot)) == list(range(1, n + 1))
    assert not [p.name for p in shot.iterdir() if p.name.startswith(".")]


# --------------------------------------------------------------------------- other settings

def test_rerun_with_other_settings_keeps_the_old_frames_apart(tmp_path, room_ply):
    n = 4
    path = write_path(tmp_path / "s.json", n_frames=n)
    out = tmp_path / "film"
    base = ["--input", room_ply, "--path", path, "--output", out, "--no-contact-sheet"]
    check(run_movie(base + SMALL))
    shot = out / "s"
    old = {f: p.read_bytes() for f, p in ((int(p.stem[-4:]), p) for p in shot.glob("frame_*.png"))}
    bigger = [a if a != "32x18" else "40x24" for a in SMALL]
    r = check(run_movie(base + bigger))
    assert sorted(rendered_frames(r.stdout)) == list(range(1, n + 1))     # none taken as done
    assert sorted(_assert_whole(shot, size=(24, 40))) == list(range(1, n + 1))
    (kept,) = (shot / "superseded").iterdir()            # the old frames, whole, in one place
    for f, data in old.items():
        assert (kept / f"frame_{f:04d}.png").read_bytes() == data
        assert (kept / f"frame_{f:04d}.png.done").is_file()
    r = check(run_movie(base + bigger))                    # same settings again: all done
    assert rendered_frames(r.stdout) == [] and f"{n} of {n} frames already done" in r.stdout
    # a changed camera path is other settings too, frame by frame
    doc = json.loads(Path(path).read_text())
    doc["keyframes"][1]["lens"] = 40
    Path(path).write_text(json.dumps(doc))
    r = check(run_movie(base + bigger))
    assert 1 not in rendered_frames(r.stdout) and n in rendered_frames(r.stdout)


def test_two_processes_at_once_leave_one_finished_copy_per_frame(tmp_path, room_ply):
    n = 8
    path = write_path(tmp_path / "two.json", n_frames=n)
    out = tmp_path / "film"
    args = ["--input", room_ply, "--path", path, "--output", out, "--no-contact-sheet"] + SMALL
    procs = [subprocess.Popen([sys.executable, str(MOVIE)] + [str(a) for a in args], cwd=ROOT,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for _ in range(2)]
    runs = []
    for p in procs:
        stdout, stderr = p.communicate(timeout=180)
        assert p.returncode == 0, stderr[-2000:]
        runs.append(rendered_frames(stdout))
    assert not set(runs[0]) & set(runs[1])
    finished = _assert_whole(out / "two")
    assert sorted(finished) == list(range(1, n + 1))
    assert len({r["settings"] for r in finished.values()}) == n     # one digest per frame's camera


# --------------------------------------------------------------------------- arguments

@pytest.mark.parametrize("args, says", [
    (["--point-radius", "-1"], "--point-radius must be a finite number > 0"),
    (["--exposure", "nan"], "--exposure must be a finite number"),
    (["--area-power", "inf"], "--area-power must be a finite number >= 0"),
    (["--sun-strength", "-2"], "--sun-strength must be a finite number >= 0"),
    (["--simplify-ratio", "5"], "--simplify-ratio must be a number in (0, 1]"),
    (["--simplify-ratio", "0"], "--simplify-ratio must be a number in (0, 1]"),
])
def test_bad_numbers_are_refused_before_any_work(tmp_path, room_ply, args, says):
    path = write_path(tmp_path / "a.json", n_frames=2)
    out = tmp_path / "out"
    r = run_movie(["--input", room_ply, "--path", path, "--output", out] + SMALL + args, timeout=120)
    assert r.returncode == 1, r.stdout[-1000:]
    assert says in r.stderr.strip().splitlines()[-1]
    assert not out.exists()
