"""First-use warm-up of the simplifier: it compiles every kernel the driver calls, forces the
pass path through the simplifier's options (nothing global changes), and its thread reports done
and failures."""

import json
import os
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from addon.core import simplify, warmup

ROOT = Path(__file__).resolve().parents[2]

# Run in a fresh interpreter: in this one other tests may have compiled the kernels already,
# which would hide a warm-up that misses some. It shares numba's cache with the rest of the
# suite, so it costs seconds once any test has compiled the kernels.
FRESH_PROCESS_CHECK = r"""
import inspect, json, re
from numba.core.registry import CPUDispatcher
from addon.core import simplify, warmup
from addon.core.simplify import driver

# the kernels the Python driver calls; helpers called only from inside kernels are compiled
# into their callers (and, loaded from the cache, never get signatures of their own)
source = inspect.getsource(driver.Simplifier)
kernels = {name: obj for name, obj in vars(driver).items()
           if isinstance(obj, CPUDispatcher) and re.search(r"\b%s\(" % name, source)}
before = sorted(name for name, obj in kernels.items() if obj.signatures)
was_warm = warmup.is_warm()
warmup.warm_up()
print(json.dumps({"kernels": sorted(kernels), "compiled_before": before,
                  "missing_after": sorted(n for n, o in kernels.items() if not o.signatures),
                  "was_warm": was_warm, "is_warm": warmup.is_warm(),
                  "switch": simplify.DEFAULT_OPTIONS.pass_switch_faces}))
"""


def test_warm_up_compiles_every_kernel_the_driver_calls():
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    run = subprocess.run([sys.executable, "-c", FRESH_PROCESS_CHECK], cwd=ROOT, env=env,
                         capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr
    got = json.loads(run.stdout.strip().splitlines()[-1])
    # the pass kernels and the random sweep are in the list, so each path is checked
    assert {"_fill_heap", "_heap_steps", "_random_steps", "_candidates_block",
            "_candidates_collect", "_blocks_plan", "_apply_block", "_blocks_finish",
            "_pass_apply", "face_quadrics"} <= set(got["kernels"])
    assert got["compiled_before"] == []
    assert got["missing_after"] == []
    assert not got["was_warm"] and got["is_warm"]
    assert got["switch"] == simplify.DEFAULT_OPTIONS.pass_switch_faces == 100_000


@pytest.fixture
def built(monkeypatch):
    """``(method, takes the pass path)`` of every simplifier the warm-up builds, in order;
    nothing counts as warmed at the start."""
    real = simplify.Simplifier
    jobs = []

    def recording(*args, **kwargs):
        job = real(*args, **kwargs)
        jobs.append((kwargs["method"], job.passes))
        return job

    monkeypatch.setattr(simplify, "Simplifier", recording)
    monkeypatch.setattr(warmup, "_warm", False)
    monkeypatch.setattr(warmup, "_warmed", set())
    monkeypatch.setattr(warmup, "_warmed_heap", set())
    return jobs


def test_warm_up_runs_every_method_on_the_heap_and_the_pass_path(built):
    warmup.warm_up()
    assert sorted(built) == [("melax", False), ("melax", True), ("quadric", False),
                             ("quadric", True), ("random", False)]
    assert warmup.is_warm()
    assert simplify.DEFAULT_OPTIONS == simplify.SimplifyOptions()


def test_a_failing_warm_up_raises_and_changes_nothing(monkeypatch):
    # the pass path is forced with the warm-up's own options object, never a global: a failure
    # there leaves the defaults (the options every other simplification gets) as they were
    real = simplify.Simplifier

    def failing_on_the_pass_path(*args, **kwargs):
        if kwargs.get("options") is warmup.PASS_PATH:
            raise RuntimeError("kernel failed to compile")
        return real(*args, **kwargs)

    monkeypatch.setattr(simplify, "Simplifier", failing_on_the_pass_path)
    monkeypatch.setattr(warmup, "_warm", False)
    with pytest.raises(RuntimeError, match="failed to compile"):
        warmup.warm_up()
    assert simplify.DEFAULT_OPTIONS == simplify.SimplifyOptions()
    assert simplify.DEFAULT_OPTIONS.pass_switch_faces == 100_000
    assert not warmup.is_warm()


def test_warm_up_refuses_to_miss_the_pass_path(monkeypatch):
    # a driver that no longer switches on pass_switch_faces alone (here: the target keeps the
    # grid below the switch) must make the warm-up fail loudly, not skip the pass kernels
    monkeypatch.setattr(warmup, "PASS_PATH", simplify.SimplifyOptions(pass_switch_faces=0,
                                                                      pass_until=1e9))
    monkeypatch.setattr(warmup, "_warm", False)
    with pytest.raises(RuntimeError, match="did not take the pass path"):
        warmup.warm_up()
    assert not warmup.is_warm()


def test_thread_reports_done():
    gate = threading.Event()
    job = warmup.WarmUp(gate.wait)
    assert not job.started and not job.done
    job.start()
    assert job.started and not job.done and not job.wait(0.05)
    gate.set()
    assert job.wait(10)
    assert job.done and not job.failed and job.error is None
    job.raise_error()  # nothing to raise


def test_thread_keeps_the_failure():
    def broken():
        raise ValueError("no compiler")

    job = warmup.WarmUp(broken).start()
    assert job.wait(10)
    assert job.failed and isinstance(job.error, ValueError)
    with pytest.raises(ValueError, match="no compiler"):
        job.raise_error()


def test_thread_runs_the_real_warm_up(monkeypatch):
    monkeypatch.setattr(warmup, "_warm", False)
    job = warmup.WarmUp().start()
    assert job.wait(600)
    assert not job.failed, job.error
    assert warmup.is_warm()


def test_one_shared_warm_up_and_a_new_one_after_a_failure(monkeypatch):
    gate = threading.Event()
    calls = []

    def gated(*args):
        calls.append(args)
        gate.wait()
        if len(calls) == 1:
            raise RuntimeError("first try fails")

    monkeypatch.setattr(warmup, "warm_up", gated)
    monkeypatch.setattr(warmup, "_shared", None)
    first = warmup.start_warm_up()
    assert warmup.start_warm_up() is first  # still running: reused, not compiled twice
    gate.set()
    assert first.wait(10) and first.failed
    second = warmup.start_warm_up()
    assert second is not first and second.wait(10) and not second.failed
    assert warmup.start_warm_up() is second and len(calls) == 2


def test_warm_up_for_one_method_compiles_only_its_path(built):
    warmup.warm_up(["quadric"], passes=False)
    assert built == [("quadric", False)]
    assert not warmup.is_warm(["quadric"])  # the pass path is still cold
    assert warmup.is_warm(["quadric"], passes=False)
    assert not warmup.is_warm(["melax"], passes=False)
    warmup.warm_up(["quadric"])
    assert built[1:] == [("quadric", False), ("quadric", True)]
    assert warmup.is_warm(["quadric"]) and not warmup.is_warm(["melax"])
    assert not warmup.is_warm()  # every method: not yet
    with pytest.raises(ValueError, match="unknown simplification method 'qem'"):
        warmup.warm_up(["qem"])


def test_background_compile_fills_the_cache_for_another_process(tmp_path):
    """The child of compile_in_background runs ``python -m addon.core.warmup`` and exits 0;
    with nothing started, waiting returns None at once. (The cache is shared with the rest of
    the suite, so the child only loads the kernels: the cold-start figures are in
    tests/bench/bench_coldstart.py.)"""
    assert warmup.wait_for_background(0) is None
    job = warmup.compile_in_background(["random"], passes=False)
    assert warmup.compile_in_background(["random"], passes=False) is job  # still running
    assert warmup.wait_for_background(600) is True
    assert job.returncode == 0 and warmup.wait_for_background(0) is None
    with pytest.raises(ValueError, match="unknown simplification method"):
        warmup.compile_in_background(["qem"])


def test_background_compile_reports_a_failing_child(monkeypatch):
    # a child that failed (here one that exits 3) is reported as False, never raised: the
    # caller then compiles what it needs itself
    monkeypatch.setattr(warmup.BACKGROUND, "process", subprocess.Popen(
        [sys.executable, "-c", "import sys; sys.exit(3)"]))
    assert warmup.wait_for_background(600) is False
    assert warmup.wait_for_background(0) is None


def test_background_compile_ends_with_its_caller(tmp_path):
    """A caller that exits before it simplifies (a mesh input, an error) takes its compiling
    child with it: on an empty cache the child would otherwise compile for a minute or more."""
    env = dict(os.environ, PYTHONPATH=str(ROOT), NUMBA_CACHE_DIR=str(tmp_path / "cache"))
    run = subprocess.run([sys.executable, "-c",
                          "from addon.core import warmup; "
                          "print(warmup.compile_in_background(['quadric']).pid)"],
                         cwd=ROOT, env=env, capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    pid = int(run.stdout.split()[-1])
    with pytest.raises(ProcessLookupError):
        os.kill(pid, 0)


def test_warm_up_command_line(tmp_path):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    run = subprocess.run([sys.executable, "-m", "addon.core.warmup", "--methods", "qem"],
                         cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert run.returncode != 0 and "unknown simplification method 'qem'" in run.stderr
    run = subprocess.run([sys.executable, "-m", "addon.core.warmup", "--methods", "random",
                          "--no-passes"], cwd=ROOT, env=env, capture_output=True, text=True,
                         timeout=600)
    assert run.returncode == 0, run.stderr


def test_shared_warm_up_for_the_method_in_use(built, monkeypatch):
    """The operator's thread warms one method (and the pass path only when asked); a later
    request it does not cover gets a thread of its own, one it covers reuses it."""
    monkeypatch.setattr(warmup, "_shared", None)
    first = warmup.start_warm_up(["melax"], passes=False)
    assert first.wait(600) and not first.failed, first.error
    assert built == [("melax", False)]
    assert warmup.start_warm_up(["melax"], passes=False) is first
    second = warmup.start_warm_up(["melax"])  # the pass path too: not covered
    assert second is not first and second.wait(600) and not second.failed
    assert built[1:] == [("melax", False), ("melax", True)]
    assert warmup.start_warm_up(["melax"], passes=False) is second  # covers the heap path
    assert warmup.start_warm_up(["random"]) is not second
    assert warmup.is_warm(["melax"]) and not warmup.is_warm(["quadric"], passes=False)
