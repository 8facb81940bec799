# Two commands on a fresh machine: `make demo` and `make test`.
# Both create .venv from pyproject.toml when it is missing (or older than pyproject.toml).
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
export MUJOCO_GL ?= egl

.PHONY: demo test bench venv clean

venv: $(STAMP)

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --disable-pip-version-check -e '.[test]'
	touch $(STAMP)

# The paper's faults make some controllers diverge (exit 3): that is a result, not a failed demo.
demo: $(STAMP)
	$(VENV)/bin/quadsim run scenarios/paper_triangle.yaml --video || [ $$? -eq 3 ]
	$(VENV)/bin/quadsim compare scenarios/paper_triangle.yaml --controllers ftc,ftc_practical,nominal,model_based --plants mujoco,paper
	$(VENV)/bin/quadsim render runs/paper_triangle_compare/runs/mujoco_ftc_practical
	@echo "outputs: runs/paper_triangle/ (video.mp4, figures/, metrics.json) and runs/paper_triangle_compare/ (the practical variant's video in runs/mujoco_ftc_practical/)"

# pytest exits 5 when it collected no test: that is a failure here, not a pass.
test: $(STAMP)
	@$(PY) -m pytest -q; rc=$$?; \
	if [ $$rc -eq 5 ]; then echo "pytest collected no tests: failing"; exit 1; fi; exit $$rc

bench: $(STAMP)
	$(PY) bench/bench_sim.py
	$(PY) bench/bench_learn.py
	$(PY) bench/bench_render.py

clean:
	rm -rf $(VENV) runs .pytest_cache
