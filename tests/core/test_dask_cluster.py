"""The Dask helpers the tiled site job and the cluster film share (addon/core/dask_cluster.py)."""

import sys

import pytest

from addon.core import dask_cluster


def test_local_workers_parses_local_n_and_rejects_the_rest():
    assert dask_cluster.local_workers("local:3") == 3
    assert dask_cluster.local_workers("tcp://10.0.0.5:8786") is None
    for bad in ("local:0", "local:", "local:-1", "local:two", "local:+2"):
        with pytest.raises(dask_cluster.SchedulerError, match="expected local:N with N >= 1"):
            dask_cluster.local_workers(bad)
    assert issubclass(dask_cluster.SchedulerError, ValueError)


def test_import_file_imports_once_under_the_given_name(tmp_path):
    task = tmp_path / "some_task.py"
    task.write_text("CALLS = []\ndef run(x):\n    CALLS.append(x)\n    return 2 * x\n")
    name = "scanreel_test_task_module"
    try:
        module = dask_cluster.import_file(task, name)
        assert module.run(21) == 42 and sys.modules[name] is module
        assert dask_cluster.import_file(task, name) is module        # not run again
        assert module.CALLS == [21]
    finally:
        sys.modules.pop(name, None)


def test_a_task_file_declares_its_own_module_name(tmp_path):
    """import_file and upload default to the name the file declares (MODULE_NAME), read
    without running the file; the film's farm task declares one; a file without one is
    refused with its path."""
    from conftest import ROOT
    farm = ROOT / "addon" / "blender" / "film" / "farm_task.py"
    assert dask_cluster.module_name(farm) == "scanreel_farm_task"
    task = tmp_path / "some_task.py"
    task.write_text('import sys\nRAN = True\nMODULE_NAME = "scanreel_test_declared_name"\n')
    assert dask_cluster.module_name(task) == "scanreel_test_declared_name"
    try:
        module = dask_cluster.import_file(task)
        assert sys.modules["scanreel_test_declared_name"] is module and module.RAN
    finally:
        sys.modules.pop("scanreel_test_declared_name", None)
    bare = tmp_path / "bare_task.py"
    bare.write_text("NAME = 'x'\nif True:\n    MODULE_NAME = 'inside a block'\n")
    with pytest.raises(ValueError, match="bare_task.py: a task file declares its module name"):
        dask_cluster.import_file(bare)


def test_quiet_environment_is_the_quiet_config_for_dask_worker():
    """The README's environment for ``dask worker`` on a render machine reads back, through
    Dask's own parser, as exactly QUIET_CONFIG."""
    dask = pytest.importorskip("dask")
    env = dask_cluster.quiet_environment()
    assert all(k.startswith("DASK_DISTRIBUTED__") for k in env)
    parsed = dask.config.collect_env(env)
    for key, value in dask_cluster.QUIET_CONFIG.items():
        assert dask.config.get(key, config=parsed) == value, key


def test_quiet_local_cluster_wakes_rarely_and_leaves_the_config_alone():
    """quiet=True: the in-process worker and scheduler run no 10 ms profiler, no 20 ms tick and
    no 100 ms memory monitor (what woke a film client about 120 times a second beside its
    Blenders); nothing changes in the process's Dask config; without quiet, Dask's defaults."""
    dask = pytest.importorskip("dask")
    pytest.importorskip("distributed")
    before = dask.config.get("distributed")
    intervals = {}
    for quiet in (False, True):
        client, cluster = dask_cluster.connect("local:1", processes=False, quiet=quiet)
        try:
            (worker,) = cluster.workers.values()
            callbacks = {**cluster.scheduler.periodic_callbacks, **worker.periodic_callbacks}
            intervals[quiet] = {k: pc.callback_time for k, pc in callbacks.items()}
        finally:
            client.close()
            cluster.close()
    assert dask.config.get("distributed") == before
    loud, quiet = intervals[False], intervals[True]
    assert loud["profile"] <= 10 and loud["tick"] <= 20 and loud["memory_monitor"] <= 100
    assert "profile" not in quiet and "profile-cycle" not in quiet
    assert quiet["tick"] >= 1000 and quiet["memory_monitor"] >= 1000 and quiet["monitor"] >= 5000
    assert quiet["heartbeat"] == loud["heartbeat"]              # the cluster's own work is unchanged



def test_readme_starts_workers_with_the_quiet_environment():
    """The README's `dask worker` environment is QUIET_CONFIG's, every variable of it."""
    import re
    from pathlib import Path

    readme = (Path(__file__).resolve().parents[2] / "README.md").read_text(encoding="utf-8")
    documented = dict(re.findall(r"\b(DASK_DISTRIBUTED__[A-Z_]+)=(\S+?)\s", readme))
    assert documented == dask_cluster.quiet_environment()
