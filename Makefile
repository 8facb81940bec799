# Two commands on a fresh machine: `make demo` and `make test`.
# Both create .venv from pyproject.toml when it is missing (or older than pyproject.toml).
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
# make's runs keep their learned policies in the checkout, so `make clean` removes them
export QUADSIM_CACHE_DIR ?= $(CURDIR)/.cache/policies

.PHONY: demo test lint bench venv wheel-check clean

venv: $(STAMP)

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --disable-pip-version-check -e '.[test,network]'
	touch $(STAMP)

# The paper's faults make some controllers diverge (exit 3): that is a result, not a failed demo.
# The headline run is the best controller (realloc); the paper's laws stay in the comparison.
# `quadsim warmup` first: the kernels compile once, two processes side by side (after an install or
# a change of a kernel; ~10 s of brief flights otherwise), instead of inside each run and each worker.
demo: $(STAMP)
	$(VENV)/bin/quadsim warmup paper_triangle
	$(VENV)/bin/quadsim run paper_triangle --set controller.name=realloc --video
	$(VENV)/bin/quadsim compare paper_triangle --plants mujoco,paper
	$(VENV)/bin/quadsim render runs/paper_triangle_compare/runs/mujoco_ftc
	@echo "outputs: runs/paper_triangle/ (realloc through the paper's faults: video.mp4, figures/, metrics.json)"
	@echo "         runs/paper_triangle_compare/ (every controller on both plants; the paper's laws crashing in runs/mujoco_ftc/video.mp4)"

lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

# pytest exits 5 when it collected no test: that is a failure here, not a pass.
test: $(STAMP) lint
	@$(PY) -m pytest -q; rc=$$?; \
	if [ $$rc -eq 5 ]; then echo "pytest collected no tests: failing"; exit 1; fi; exit $$rc

# the wheel installs anywhere: build it, install it in a fresh venv, fly a shipped scenario elsewhere
wheel-check:
	bash .ci/wheel_check

# `make bench CRAZYFLOW=1` also times crazyflow 0.4 beside quadsim (in its own venv, .cache/crazyflow-venv)
bench: $(STAMP)
	$(PY) bench/bench_sim.py
	$(PY) bench/bench_controllers.py
	$(PY) bench/bench_paper_plant.py --no-numpy-loop
	$(PY) bench/bench_teams.py $(if $(CRAZYFLOW),--with-crazyflow,)
	$(PY) bench/bench_learn.py
	$(PY) bench/bench_render.py
	$(PY) bench/bench_sweep.py

clean:
	rm -rf $(VENV) runs .pytest_cache .ruff_cache .cache build dist *.egg-info
