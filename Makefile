# Two entry points (README quick start): `make report` and `make test`.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
EXTRAS ?= dev

.PHONY: install report test test-all lint bench clean

$(VENV)/.installed-$(EXTRAS): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e ".[$(EXTRAS)]"
	touch $@

install: $(VENV)/.installed-$(EXTRAS)

# Main job: the report on the bundled default robot (headless).
report: install
	MUJOCO_GL=$${MUJOCO_GL:-egl} $(PY) scripts/report.py --out report

# Default test run (slow tests deselected), then lint.
test: install
	$(PY) -m pytest -q
	$(PY) -m ruff check .
	$(PY) -m mypy solver models

test-all: install
	$(PY) -m pytest -q -m "slow or not slow"

lint: install
	$(PY) -m ruff check .
	$(PY) -m mypy

bench: install
	$(PY) scripts/bench_solver.py

clean:
	rm -rf $(VENV) report .pytest_cache
