"""Seeding numba's kernel cache from a shipped seed (addon.core.kernel_cache, addon.kernels).

A tiny package with one ``@njit(cache=True)`` kernel stands in for the add-on: it is compiled in
a child process into one cache, the files are made a seed, the package is copied elsewhere (as
an install puts the sources at another path) and a fresh cache is seeded for the copy. Each
check runs the kernel in a new process and reads numba's own counters: a cache hit and no
compile when the seed was used, a compile (and the right answer) when it was refused.
"""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from addon import kernels
from addon.core import background, kernel_cache

KERNEL = '''from numba import njit


@njit(cache=True)
def twice(x):
    return 2.0 * x
'''

RUN = """
import json, sys
sys.path.insert(0, sys.argv[1])
from addon.core.tiny import twice
value = twice(21.0)
print(json.dumps({"value": value, "hits": sum(twice.stats.cache_hits.values()),
                  "misses": sum(twice.stats.cache_misses.values())}))
"""


def _package(root):
    """The tiny package, with a copy of kernel_cache.py and the background.py it imports (its
    ROOT is then this folder): the seeding needs nothing else of the add-on."""
    (root / "addon" / "core").mkdir(parents=True)
    (root / "addon" / "__init__.py").write_text("")
    (root / "addon" / "core" / "__init__.py").write_text("")
    (root / "addon" / "core" / "tiny.py").write_text(KERNEL)
    for module in (kernel_cache, background):
        shutil.copyfile(module.__file__, root / "addon" / "core" / Path(module.__file__).name)
    return root


def _run(root, cache, **env):
    environ = {k: v for k, v in os.environ.items()
               if k not in ("NUMBA_CPU_NAME", "NUMBA_CPU_FEATURES")}
    environ.update(NUMBA_CACHE_DIR=str(cache), PYTHONDONTWRITEBYTECODE="1", **env)
    proc = subprocess.run([sys.executable, "-c", RUN, str(root)], capture_output=True, text=True,
                          env=environ, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


def _files(folder):
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*"))


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    """(seed folder, package it was built from): the tiny kernel compiled for this machine."""
    base = tmp_path_factory.mktemp("seed")
    root = _package(base / "built")
    cache = base / "cache"
    first = _run(root, cache)
    assert first == {"value": 42.0, "hits": 0, "misses": 1}
    seed = kernel_cache.collect_seed(cache, base / "seed", root, "", kernel_cache._target())
    assert sorted(seed["files"]) == ["addon/core/tiny.twice-4.py311.1.nbc",
                                     "addon/core/tiny.twice-4.py311.nbi"]
    return base / "seed", root


@pytest.fixture
def installed(built, tmp_path):
    """The tiny package copied to another folder, as an install places it."""
    root = tmp_path / "installed"
    shutil.copytree(built[1], root)
    return root


@pytest.fixture
def seed(built, tmp_path):
    """A writable copy of the seed, for tests that spoil it."""
    return shutil.copytree(built[0], tmp_path / "seed")


def test_seeded_cache_loads_the_kernel_without_compiling(seed, installed, tmp_path):
    before = _files(installed)
    cache = tmp_path / "cache"
    report = kernel_cache.seed_cache(seed, cache, installed, package="")
    assert report == {"used": True, "why": "", "kernels": 1, "skipped": 0, "bad": 0}
    # under the folder numba computes for where the sources are, nothing beside the sources
    sub = cache / kernel_cache.numba_subpath(installed / "addon" / "core")
    assert sorted(p.name for p in sub.iterdir()) == ["tiny.twice-4.py311.1.nbc",
                                                     "tiny.twice-4.py311.nbi"]
    assert _files(installed) == before
    assert _run(installed, cache) == {"value": 42.0, "hits": 1, "misses": 0}
    # seeding again leaves the (now fresh) entry alone
    assert kernel_cache.seed_cache(seed, cache, installed, package="")["skipped"] == 1


def test_without_a_seed_the_kernel_compiles(installed, tmp_path):
    assert _run(installed, tmp_path / "cache") == {"value": 42.0, "hits": 0, "misses": 1}


def test_a_corrupt_cache_file_is_left_out_and_the_kernel_compiles(seed, installed, tmp_path):
    data = seed / "addon" / "core" / "tiny.twice-4.py311.1.nbc"
    raw = bytearray(data.read_bytes())
    raw[len(raw) // 2] ^= 0xFF
    data.write_bytes(bytes(raw))
    cache = tmp_path / "cache"
    report = kernel_cache.seed_cache(seed, cache, installed, package="")
    assert report["used"] and report["bad"] == 1 and report["kernels"] == 0
    assert not (cache / kernel_cache.numba_subpath(installed / "addon" / "core")).exists()
    assert _run(installed, cache) == {"value": 42.0, "hits": 0, "misses": 1}


@pytest.mark.parametrize("spoil, why", [
    (lambda m: "{not json", "unreadable manifest"),
    (lambda m: json.dumps({**m, "numba": "0.1.0"}), "numba '0.1.0'"),
    (lambda m: json.dumps({**m, "cpu_name": "generic", "cpu_features": ""}), "cpu_name 'generic'"),
    (lambda m: json.dumps({**m, "package": "bl_ext.user_default.scanreel"}), "built for package"),
    (lambda m: json.dumps({**m, "format": 0}), "another seed format"),
])
def test_a_seed_that_does_not_fit_is_refused(seed, installed, tmp_path, spoil, why):
    manifest = seed / kernel_cache.MANIFEST
    manifest.write_text(spoil(json.loads(manifest.read_text())))
    cache = tmp_path / "cache"
    report = kernel_cache.seed_cache(seed, cache, installed, package="")
    assert not report["used"] and why in report["why"] and report["kernels"] == 0
    assert not cache.exists()
    assert _run(installed, cache) == {"value": 42.0, "hits": 0, "misses": 1}


def test_a_seed_for_other_sources_is_refused(seed, installed, tmp_path):
    (installed / "addon" / "core" / "tiny.py").write_text(KERNEL.replace("2.0 * x", "3.0 * x"))
    report = kernel_cache.seed_cache(seed, tmp_path / "cache", installed, package="")
    assert not report["used"] and "sources differ" in report["why"]
    assert _run(installed, tmp_path / "cache") == {"value": 63.0, "hits": 0, "misses": 1}


def test_a_stale_entry_in_the_cache_is_replaced_by_the_seed(seed, installed, tmp_path):
    """An index left by other sources (an older version at the same path) is replaced; numba
    would ignore it anyway, and the seed's entry is the one that fits."""
    cache = tmp_path / "cache"
    old = installed / "addon" / "core" / "tiny.py"
    old.write_text(KERNEL.replace("2.0 * x", "3.0 * x"))
    assert _run(installed, cache)["value"] == 63.0       # a stale entry for the other source
    old.write_text(KERNEL)
    report = kernel_cache.seed_cache(seed, cache, installed, package="")
    assert report["kernels"] == 1 and report["skipped"] == 0
    assert _run(installed, cache) == {"value": 42.0, "hits": 1, "misses": 0}


FIRST_USE = """
import json, os, sys
sys.path.insert(0, sys.argv[1])
from addon.core import kernel_cache
report = kernel_cache.use_shipped_seed(sys.argv[2])
from addon.core.tiny import twice
twice(21.0)
print(json.dumps({"report": report, "cpu": os.environ.get("NUMBA_CPU_NAME"),
                  "hits": sum(twice.stats.cache_hits.values())}))
"""


def _first_use(root, cache):
    env = {k: v for k, v in os.environ.items()
           if k not in ("NUMBA_CPU_NAME", "NUMBA_CPU_FEATURES")}
    env.update(NUMBA_CACHE_DIR=str(cache), PYTHONDONTWRITEBYTECODE="1")
    proc = subprocess.run([sys.executable, "-c", FIRST_USE, str(root), str(cache)],
                          capture_output=True, text=True, env=env, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_first_use_seeds_once_then_prefers_the_host_compile(built, installed, tmp_path):
    """use_shipped_seed as the extension calls it at register: the seed in root/kernel_seed is
    copied once and its CPU name set for the process; once a background compile for this CPU
    has finished (its marker), the seed is no longer used."""
    shutil.copytree(built[0], installed / kernel_cache.SEED_FOLDER)
    cache = tmp_path / "cache"
    first = _first_use(installed, cache)
    assert first["report"]["used"] and first["report"]["kernels"] == 1, first
    assert first["cpu"] == kernel_cache._target()["cpu_name"] and first["hits"] == 1, first
    again = _first_use(installed, cache)
    assert again["report"]["why"] == "seeded at an earlier start" and again["hits"] == 1, again
    marker = kernel_cache.host_marker(cache, installed)
    marker.write_text("scan simplify film\n")
    host = _first_use(installed, cache)
    assert not host["report"]["used"] and "compiled for this CPU" in host["report"]["why"], host
    assert host["cpu"] is None, host


def test_no_seed_shipped(installed, tmp_path):
    result = _first_use(installed, tmp_path / "cache")
    assert result["report"]["why"] == "no kernel seed shipped for this platform", result
    assert result["cpu"] is None and result["hits"] == 0, result


def test_background_compile_fills_the_cache_and_leaves_its_marker(tmp_path, monkeypatch):
    """compile_for_host (kernel_cache.start_background_compile of addon.kernels) runs the
    warm-up groups in a child (here only the text parsers, a few seconds) into the cache, for
    this CPU, and leaves the marker at the end."""
    monkeypatch.delenv("NUMBA_CPU_NAME", raising=False)
    cache = tmp_path / "cache"
    cache.mkdir()
    job = kernels.compile_for_host(cache, package="", groups=["read"], nice=0)
    try:
        assert job is not None and job.wait(600) == 0
    finally:
        kernel_cache.BACKGROUND.stop()
    assert kernel_cache.host_marker(cache).is_file()
    names = [p.name for p in (cache / kernel_cache.numba_subpath(kernel_cache.ROOT / "addon" / "formats")).iterdir()]
    assert any(n.startswith("text._parse_block") and n.endswith(".nbi") for n in names), names
    # finished: nothing more to start
    assert kernels.compile_for_host(cache, package="", groups=["read"]) is None


def test_checkout_package_name():
    assert kernel_cache.root_package() == ""


def test_an_unknown_warm_up_group_is_refused():
    with pytest.raises(ValueError, match="unknown group 'mesh'"):
        kernels.rounds(groups=["read", "mesh"])
    with pytest.raises(ValueError, match="unknown group 'mesh'"):
        kernels.warm_chain("mesh")
