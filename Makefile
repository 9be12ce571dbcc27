# exo_mj: two-command quickstart (make demo, make test). Everything installs into .venv.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
export MUJOCO_GL ?= egl
export NUMBA_CACHE_DIR ?= $(CURDIR)/.venv/numba-cache

.PHONY: demo test venv bench golden clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e ".[test]"
	touch $(STAMP)

venv: $(STAMP)

demo: $(STAMP)
	@mkdir -p renders
	@t0=$$(date +%s); \
	$(BIN)/exo-mj run scenarios/standup.toml --out runs/demo-standup --force && \
	cp runs/demo-standup/video.mp4 renders/standup.mp4 && \
	echo "video: renders/standup.mp4 (make demo: run, plots and video in $$(( $$(date +%s) - t0 )) s)"

# the test files in parallel, one per core (pytest-xdist; a file's tests stay together so that its module fixtures
# run once); serially: .venv/bin/python -m pytest -q
test: $(STAMP)
	$(BIN)/python -m pytest -q -n auto --dist loadfile

bench: $(STAMP)
	$(BIN)/python benchmarks/bench_hydraulics.py
	$(BIN)/python benchmarks/bench_coupled.py --json

# regenerate the golden traces of tests/test_golden.py: only when a change of results is intended
golden: $(STAMP)
	$(BIN)/python tests/golden/generate.py

clean:
	rm -rf $(VENV) runs
