# ScanReel: one command to render the demo film, one to run the tests (see README.md).
# Everything is created on first use: system libraries (apt, when missing), .venv (bpy 5.0),
# .venv42 (bpy 4.2 LTS, smoke tests) and the wheels that ship inside the extension zip.

PYTHON ?= python3.11
VENV := .venv
VENV42 := .venv42
PY := $(VENV)/bin/python
PY42 := $(VENV42)/bin/python
# Blender's own extension tool, copied unchanged from bpy 5.0.1 (stdlib only, GPL-2.0-or-later):
# `make extension` needs only a Python 3.11 with pip, not the 1 GB bpy venv.
BLENDER_EXT := .ci/blender_ext.py

.PHONY: cluster-deps film test test-core test-blender test-42 system venv venv42 venv-bench wheels kernels extension bench clean

# The demo film: the theatre scanned, meshed and simplified, then 216 frames (three 72-frame
# shots at 24 fps) at 640x360, 1 sample, 1 bounce, OpenImageDenoise FAST (about 3.8 CPU s a frame
# on 2 threads), one MP4 per shot and out/film/film.mp4 joined from them without re-encoding.
# What each setting costs: README.md, "Render films headless".
film: system venv kernels
	$(PY) render/movie.py --format mp4

test: system venv venv42 wheels kernels
	$(PY) -m pytest -q --no-bpy tests/core tests/formats
	$(PY) -m pytest -q tests --ignore=tests/core --ignore=tests/formats --ignore=tests/bench
	$(PY42) -m pytest -q -m smoke tests --ignore=tests/bench

system:
	@bash .ci/system-deps.sh

venv: $(VENV)/.installed
$(VENV)/.installed: requirements.txt requirements-wheels.txt requirements-cluster.txt
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q -r requirements.txt
	touch $@

venv42: $(VENV42)/.installed
$(VENV42)/.installed: requirements-42.txt requirements-wheels.txt
	test -x $(PY42) || $(PYTHON) -m venv $(VENV42)
	$(PY42) -m pip install -q -r requirements-42.txt
	touch $@

venv-bench: $(VENV)/.bench
$(VENV)/.bench: $(VENV)/.installed requirements-bench.txt
	@bash .ci/system-deps.sh bench
	$(PY) -m pip install -q -r requirements-bench.txt
	touch $@

# pip comes from the venv when there is one (Debian's python3.11 may lack pip), else $(PYTHON)
WHEELS_PY = $(if $(wildcard $(PY)),$(PY),$(PYTHON))

# Dask for the cluster commands (render/movie.py --scheduler, dask scheduler / dask worker).
cluster-deps: $(VENV)/.installed
	$(PY) -m pip install -q -r requirements-cluster.txt

wheels:
	$(WHEELS_PY) .ci/fetch_wheels.py

# numba's kernels for the scan -> mesh -> simplify -> film chain, compiled for this machine into
# the checkout's own cache (numba's __pycache__ folders) by two processes side by side, so the
# first film or test run loads them instead of compiling for minutes; skipped while the sources,
# numba and the CPU are unchanged (the stamp). numba itself recompiles whatever changed later.
kernels: venv
	$(PY) -m addon.kernels warm --jobs 2 --stamp $(VENV)/.kernels

# The Linux zip carries those kernels compiled for a generic x86-64 CPU (kernel_seed/, about
# 2 min to build); the extension seeds the user's cache from them at first use. The macOS and
# Windows zips have none (they cannot be compiled here) and compile at first use.
SEED := dist/kernel_seed-linux_x64
HOST_PLATFORM := $(shell uname -sm)

# One validated zip per manifest platform: dist/scanreel-<version>-{linux_x64,macos_arm64,windows_x64}.zip
extension: wheels
	mkdir -p dist
	rm -f dist/scanreel-*.zip
	$(PYTHON) $(BLENDER_EXT) validate .
	$(PYTHON) $(BLENDER_EXT) build --split-platforms --source-dir . --output-dir dist
ifeq ($(HOST_PLATFORM),Linux x86_64)
	$(MAKE) venv
	$(PY) -m addon.kernels build $(SEED) --cpu generic --jobs 2
	$(PYTHON) .ci/add_kernel_seed.py dist/scanreel-*-linux_x64.zip $(SEED)
endif
	for z in dist/scanreel-*.zip; do $(PYTHON) $(BLENDER_EXT) validate $$z || exit 1; done

bench: venv-bench
	for f in tests/bench/bench_*.py; do echo "== $$f"; $(PY) $$f || exit 1; done

clean:
	rm -rf $(VENV) $(VENV42) wheels dist out .pytest_cache
