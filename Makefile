# hoverfly: `make demo` and `make test` work on a fresh machine (they create .venv if missing).
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-stamp
# numba compiles once per machine, then loads from this cache.
export NUMBA_CACHE_DIR ?= $(CURDIR)/.numba_cache
export MPLBACKEND ?= Agg

.PHONY: demo test lint typecheck unit bench clean

$(PY):
	$(PYTHON) -m venv $(VENV)

$(STAMP): pyproject.toml | $(PY)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e ".[dev,ray,station,rerun]"
	touch $(STAMP)

# `make demo STATION=1 [PORT=8765]`: the same exploration of `hallways` in the ground station instead
# (it prints the page's URL with its session token; Ctrl-C stops it; no run folder is written).
STATION ?=
PORT ?= 8765
demo: $(STAMP)
ifeq ($(STATION),)
	$(VENV)/bin/hoverfly demo --out runs/demo
else
	$(VENV)/bin/hoverfly station --world hallways --port $(PORT)
endif

lint: $(STAMP)
	$(VENV)/bin/ruff check src tests benchmarks
	$(VENV)/bin/ruff format --check src tests benchmarks

typecheck: $(STAMP)
	$(VENV)/bin/mypy

# pytest exits 5 when it collects no test; make treats that as the failure it is.
unit: $(STAMP)
	$(PY) -m pytest

test: lint typecheck unit

bench: $(STAMP)
	@set -e; for b in benchmarks/*.py; do echo "== $$b"; $(PY) $$b; done

clean:
	rm -rf $(VENV) .numba_cache .mypy_cache .ruff_cache .pytest_cache
