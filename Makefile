# The two set-up commands of the README. Each creates .venv if it is missing and installs
# the pinned stack (setup.py) into it; nothing else is installed by hand.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
export MUJOCO_GL ?= egl

.PHONY: quickstart test bench

$(VENV)/.installed: setup.py
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e ".[test,ray]"
	touch $@

## quickstart: the main job: the quick suite from nothing (collect, train, evaluate, report);
## run again, it finishes what an interrupted run left
quickstart: $(VENV)/.installed
	$(VENV)/bin/mv-bench run --suite configs/suites/quick.json --resume

## test: the layering contract (.importlinter, docs/architecture.md), then the test suite
## (long simulations are behind the `slow` marker)
test: $(VENV)/.installed
	$(VENV)/bin/lint-imports
	$(PY) -m pytest -q

## bench: the speed benchmarks (env steps against stock robosuite and against the floor of
## physics plus rendering; the render settings and meshes; evaluation, 1 vs 2 workers; the
## batched ensemble's training against five separate networks; the LeRobot export against
## collection)
bench: $(VENV)/.installed
	$(PY) benchmarks/step_throughput.py
	$(PY) benchmarks/render_speed.py --quick
	$(PY) benchmarks/eval_throughput.py
	$(PY) benchmarks/train_throughput.py
	$(PY) benchmarks/export_throughput.py
