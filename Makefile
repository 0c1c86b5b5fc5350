# Every target sets itself up: a .venv with the package installed (pip install -e .[dev]).
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
PRESET ?= paper
OUT ?=
# XLA's persistent compilation cache: tests and scripts that compile the same programs in
# separate processes (subprocess tests, resumed runs) compile them once.
export JAX_COMPILATION_CACHE_DIR ?= $(CURDIR)/.jax_cache

FUZZ_EXAMPLES ?= 200

.PHONY: setup lint format test test-fast fuzz reproduce bench bench-rl bench-smoke clean

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[dev]'
	touch $(STAMP)

setup: $(STAMP)

## The linter, the formatter's check and the type checker (configured in pyproject.toml).
lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	$(VENV)/bin/pyright

## Format the tree (what `ruff format --check` in lint expects).
format: $(STAMP)
	$(VENV)/bin/ruff format .

## Everything CI runs: lint, then every test, slow learning tests included (about 15 minutes here).
test: lint
	$(PY) -m pytest -q -rs

## The fast subset for iterating (no learning tests).
test-fast: $(STAMP)
	$(PY) -m pytest -q -m "not slow"

## A long fuzz of every script's command line: invalid and mixed (valid runs included) flag
## sets, FUZZ_EXAMPLES per script and profile (make test runs 12 invalid ones per script).
fuzz: $(STAMP)
	JAXTP_FUZZ_PROFILES=invalid,mixed JAXTP_FUZZ_EXAMPLES=$(FUZZ_EXAMPLES) $(PY) -m pytest -q tests/test_fuzz_cli.py

## The paper's experiment: trains (PRESET=paper|quick|tiny) and writes the report.
reproduce: $(STAMP)
	$(PY) scripts/reproduce.py --preset $(PRESET) $(if $(OUT),--out $(OUT),)

## Benchmarks (never part of make test).
bench: $(STAMP)
	$(PY) benchmarks/run.py

bench-rl: $(STAMP)
	$(PY) benchmarks/sac_sampler.py

bench-smoke: $(STAMP)
	$(PY) benchmarks/run.py --smoke --out /tmp/jaxtp-bench-smoke.json

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache .jax_cache
