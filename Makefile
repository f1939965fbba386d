# Quick start: `make demo` and `make test` work on a fresh machine with Python 3.11 and make.
# They install the exact versions in constraints.txt; `make test-latest` tests the newest
# releases that pyproject.toml's ranges allow, in a separate venv.
PYTHON ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
CONSTRAINTS := constraints.txt
# the newest jax needs Python 3.12 or later
PYTHON_LATEST ?= python3.12
LATEST := .venv-latest
TESTS ?= tests

.PHONY: demo test test-latest lint bench clean

$(BIN)/python:
	@command -v $(PYTHON) >/dev/null 2>&1 || { echo "need $(PYTHON) on PATH (or make PYTHON=python3)"; exit 2; }
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

$(STAMP): $(BIN)/python pyproject.toml $(CONSTRAINTS)
	$(BIN)/python -m pip install --quiet -c $(CONSTRAINTS) -e ".[test]"
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/jaxkin demo --out demo-out

lint: $(STAMP)
	$(BIN)/ruff check jaxkin tests bench examples
	$(BIN)/ruff format --check jaxkin tests bench examples

test: lint
	$(BIN)/python -m pytest -q

# newest releases, no constraints, upgraded on every run; `make test-latest TESTS=...` for a subset
test-latest:
	@command -v $(PYTHON_LATEST) >/dev/null 2>&1 || { echo "need $(PYTHON_LATEST) on PATH (or make PYTHON_LATEST=...)"; exit 2; }
	test -x $(LATEST)/bin/python || $(PYTHON_LATEST) -m venv $(LATEST)
	$(LATEST)/bin/python -m pip install --quiet --upgrade pip
	$(LATEST)/bin/python -m pip install --quiet --upgrade --upgrade-strategy eager -e ".[test]"
	$(LATEST)/bin/python -m pip list 2>/dev/null | grep -iE "^(jax|jaxlib|mujoco|mujoco-mjx|numpy) "
	$(LATEST)/bin/python -m pytest -q $(TESTS)

bench: $(STAMP)
	$(BIN)/python bench/bench_fk.py

clean:
	rm -rf $(VENV) $(LATEST) .pytest_cache .ruff_cache
