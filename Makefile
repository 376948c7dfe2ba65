# Two commands for a fresh machine: `make demo` and `make test` (see README.md).
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.sb3_vds-installed
# Exact versions the tests pass with (torch pinned to the CPU wheel); the library's own requirements
# in setup.cfg stay ranges.
CONSTRAINTS := constraints.txt
export OMP_NUM_THREADS ?= 1
# What `make lint` and `make format` run ruff on.
LINT_PATHS := sb3_vds tests examples benchmarks docs/conf.py

.PHONY: install demo test docs lint format clean

$(STAMP): setup.cfg pyproject.toml $(CONSTRAINTS)
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -c $(CONSTRAINTS) torch
	$(PY) -m pip install --quiet -c $(CONSTRAINTS) -e ".[extra,contrib,tests,docs]"
	touch $(STAMP)

install: $(STAMP)

# The main job: DDPG+HER+VDS on MazeA at the defaults, a few minutes on 2 cores. The default configuration is the original HER's
# settings with SB3's per-step tau 0.05, the benchmarks' baseline (the original's slow target schedule
# learns several times slower on the mazes, see benchmarks/RESULTS.md).
demo: $(STAMP)
	$(PY) -m sb3_vds.train --env MazeA-v0 --algo ddpg --curriculum vds --timesteps 20000 \
		--eval-freq 5000 --eval-episodes 50 --log-dir runs/demo --overwrite

test: $(STAMP)
	$(PY) -m pytest -n 2 --dist worksteal --durations=15 tests

# The documentation, warnings as errors (CI builds it too).
docs: $(STAMP)
	$(PY) -m sphinx -W --keep-going -q -b html docs docs/_build/html

lint: $(STAMP)
	$(PY) -m ruff check $(LINT_PATHS)
	$(PY) -m ruff format --check $(LINT_PATHS)
	$(PY) -m mypy sb3_vds benchmarks examples

format: $(STAMP)
	$(PY) -m ruff format $(LINT_PATHS)
	$(PY) -m ruff check --fix $(LINT_PATHS)

clean:
	rm -rf $(VENV) build dist *.egg-info .pytest_cache .mypy_cache .ruff_cache docs/_build
