# musclemotion: set-up, demo, tests, benchmarks.  Needs only python3 (>= 3.10) and the
# package registries; everything goes into .venv/.
#
#   make demo    .venv with '.[all]', then `musclemotion demo -o out` (prints what it wrote)
#   make test    .venv with '.[dev]', then the whole pytest suite and ruff
#   make bench   every benchmarks/bench_*.py (timings beside their baselines)
#   make lint    ruff check src tests benchmarks
#   make test-blender  a separate .venv-blender with Blender as a Python module (bpy 4.5,
#                Python 3.11), then the tests that import our BVH and glTF into Blender
#
# Stamp files in .venv/ remember what was installed, so a second `make test` does not
# reinstall; editing pyproject.toml makes them stale.  PYTEST_ARGS passes extra options
# to pytest (e.g. `make test PYTEST_ARGS="-x -k cli"`; by default the 15 slowest tests are
# listed, to keep the suite within CI's 30 minutes).

PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
OUT ?= out
PYTEST_ARGS ?= --durations=15
STAMP_ALL := $(VENV)/.stamp-all
STAMP_DEV := $(VENV)/.stamp-dev
# the folders ruff checks (benchmarks/ may not exist yet on a fresh clone)
LINT_DIRS := $(wildcard src tests benchmarks)

BLENDER_VENV ?= .venv-blender

.PHONY: demo test bench lint venv clean distclean test-blender

demo: $(STAMP_ALL)
	$(BIN)/musclemotion demo -o $(OUT)
	@echo "results in $(OUT)/:"
	@ls -l $(OUT)

test: $(STAMP_DEV)
	$(BIN)/python -m pytest $(PYTEST_ARGS)
	$(BIN)/ruff check $(LINT_DIRS)

bench: $(STAMP_DEV)
	@set -e; found=0; \
	for f in benchmarks/bench_*.py; do \
	  [ -e "$$f" ] || continue; found=1; \
	  echo "== $$f"; $(BIN)/python "$$f"; \
	done; \
	[ $$found = 1 ] || echo "no benchmarks/bench_*.py yet"

test-blender: $(BLENDER_VENV)/.stamp
	MUSCLEMOTION_REQUIRE_BLENDER=1 $(BLENDER_VENV)/bin/python -m pytest -q -p no:cacheprovider \
	  tests/test_bvh.py tests/test_gltf_blender.py -k blender

$(BLENDER_VENV)/.stamp: pyproject.toml
	$(PYTHON) -m venv $(BLENDER_VENV)
	$(BLENDER_VENV)/bin/python -m pip install --disable-pip-version-check -q \
	  "bpy==4.5.*" pytest pytest-timeout
	$(BLENDER_VENV)/bin/python -m pip install --disable-pip-version-check -q -e '.[export]'
	touch $@

lint: $(STAMP_DEV)
	$(BIN)/ruff check $(LINT_DIRS)

venv: $(STAMP_DEV)

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)

$(STAMP_ALL): pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --disable-pip-version-check -q -e '.[all]'
	touch $@

# '.[dev]' includes '.[all]', so it satisfies the demo's stamp too
$(STAMP_DEV): pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --disable-pip-version-check -q -e '.[dev]'
	touch $@ $(STAMP_ALL)

clean:
	rm -rf $(OUT) test-artifacts .pytest_cache .ruff_cache

distclean: clean
	rm -rf $(VENV) $(BLENDER_VENV)
