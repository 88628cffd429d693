# Two entry points (README quick start): `make report` and `make test`.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
# the Ray tests (tests/test_sweep.py, tests/test_dataset.py) run by default: ~1-2 min
# of installs and about a minute of tests on 2 cores; jax: sbx, the default SAC backend
# (tests/test_sbx.py)
EXTRAS ?= dev,distributed,jax
# second environment: MuJoCo 3.17.0, the last release with the cable plugin (backend="cable")
VENV317 ?= .venv317

.PHONY: install venv317 report test test-all fuzz lint bench clean

$(VENV)/.installed-$(EXTRAS): pyproject.toml
	@echo "== make install: creating $(VENV) and installing .[$(EXTRAS)] (a few minutes on a fresh machine)"
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install --progress-bar off -e ".[$(EXTRAS)]"
	@echo "== make install: compiling the numba kernels for this machine (about 2 minutes of CPU, once)"
	$(PY) -m cannula_env.warmup
	touch $@

install: $(VENV)/.installed-$(EXTRAS)

$(VENV317)/.installed:
	@echo "== creating $(VENV317) (MuJoCo 3.17.0 for the cable backend; about a minute)"
	$(PYTHON) -m venv $(VENV317)
	$(VENV317)/bin/python -m pip install -q --upgrade pip
	$(VENV317)/bin/python -m pip install -q "mujoco==3.17.0" "numpy>=1.26" "scipy>=1.11" \
		"numba>=0.59" "pytest>=8" "hypothesis>=6.100" "gymnasium>=1.0"
	touch $@

venv317: $(VENV317)/.installed

# Main job: the report on the bundled default robot (headless); solver vs flex vs cable side by
# side (the cable rows run in $(VENV317)).
report: install venv317
	$(PY) scripts/report.py --out report \
		--cable-python $(VENV317)/bin/python

# the backend suite again under MuJoCo 3.17.0 (the cable cases; the flex ones skip there)
CABLE_TESTS = tests/test_backends.py tests/test_backend_cable.py tests/test_models_cable_loads.py

# Default test run (slow tests deselected; the cable backend's cases under MuJoCo 3.17.0 in
# $(VENV317)), then lint.
test: install venv317
	$(PY) -m pytest -q
	PYTHONPATH=$(CURDIR) $(VENV317)/bin/python -m pytest -q $(CABLE_TESTS)
	$(PY) -m ruff check .
	$(PY) -m mypy

test-all: install venv317
	$(PY) -m pytest -q -m "slow or not slow"
	PYTHONPATH=$(CURDIR) $(VENV317)/bin/python -m pytest -q -m "slow or not slow" $(CABLE_TESTS)

# Property tests with random examples, 20x as many as the default run (CANNULA_FUZZ_SCALE), the
# seed printed first: `make fuzz SEED=<seed>` replays a run.
FUZZ_TESTS ?= tests/test_solver_fuzz.py tests/test_env.py::test_limit_projection_fuzz
fuzz: install
	@seed=$${SEED:-$$($(PY) -c "import random; print(random.randrange(2**32))")}; \
	echo "make fuzz: hypothesis seed $$seed (replay: make fuzz SEED=$$seed)"; \
	CANNULA_HYPOTHESIS_PROFILE=fuzz $(PY) -m pytest -q -p no:randomly \
		--hypothesis-seed=$$seed $(FUZZ_TESTS)

lint: install
	$(PY) -m ruff check .
	$(PY) -m mypy

bench: install
	$(PY) scripts/bench_solver.py

clean:
	rm -rf $(VENV) $(VENV317) report .pytest_cache
