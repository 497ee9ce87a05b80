# ScanReel: one command to render the demo film, one to run the tests (see README.md).
# Everything is created on first use: system libraries (apt, when missing), .venv (bpy 5.0),
# .venv42 (bpy 4.2 LTS, smoke tests) and the wheels that ship inside the extension zip.

PYTHON ?= python3.11
VENV := .venv
VENV42 := .venv42
PY := $(VENV)/bin/python
PY42 := $(VENV42)/bin/python
BLENDER_EXT = $(shell $(PY) -c "import bpy, os; print(os.path.join(bpy.utils.system_resource('SCRIPTS'), 'addons_core', 'bl_pkg', 'cli', 'blender_ext.py'))" 2>/dev/null | tail -n 1)

.PHONY: film test test-core test-blender test-42 system venv venv42 venv-bench wheels extension bench clean

film: system venv
	$(PY) render/movie.py --format mp4

test: system venv venv42 wheels
	$(PY) -m pytest -q --no-bpy tests/core tests/formats
	$(PY) -m pytest -q tests --ignore=tests/core --ignore=tests/formats --ignore=tests/bench
	$(PY42) -m pytest -q -m smoke tests --ignore=tests/bench

system:
	@bash .ci/system-deps.sh

venv: $(VENV)/.installed
$(VENV)/.installed: requirements.txt requirements-wheels.txt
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
	$(PY) -m pip install -q -r requirements-bench.txt
	touch $@

wheels: $(VENV)/.installed
	$(PY) .ci/fetch_wheels.py

extension: wheels
	mkdir -p dist
	$(PY) $(BLENDER_EXT) validate .
	$(PY) $(BLENDER_EXT) build --source-dir . --output-dir dist

bench: venv-bench
	for f in tests/bench/bench_*.py; do echo "== $$f"; $(PY) $$f || exit 1; done

clean:
	rm -rf $(VENV) $(VENV42) wheels dist out .pytest_cache
