# make3d-replication. On a fresh clone only two commands are needed:
#   make replicate   set up, build the synthetic data set (or use DATA=DIR), run every variant, report
#   make test        set up and run the tests
SHELL := /bin/bash
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
DATA ?=
SEEDS ?= 0,1,2,3,4
SYNTH_DIR ?= data/synthetic-n400-s0
RUNS_DIR ?= reports/runs/replicate
BENCH_DIR := reports/benchmarks

.DEFAULT_GOAL := help
.PHONY: help setup test lint format replicate synthetic sweep bench bench-short bench-compare report check baseline clean

help: ## list the targets
	@grep -E '^[a-zA-Z_-]+:.*## ' $(MAKEFILE_LIST) | awk -F':.*## ' '{printf "  %-14s %s\n", $$1, $$2}'

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[dev]'
	@touch $(STAMP)

setup: $(STAMP) ## create .venv and install the package with dev extras

test: $(STAMP) ## run the tests (pytest's "no tests collected", exit 5, counts as a failure)
	@$(PY) -m pytest -q; rc=$$?; \
	if [ $$rc -eq 5 ]; then echo "make test: no tests were collected" >&2; fi; exit $$rc

lint: $(STAMP) ## ruff check + format check
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

format: $(STAMP) ## apply ruff format and fixes
	$(VENV)/bin/ruff format .
	$(VENV)/bin/ruff check --fix .

synthetic: $(STAMP) ## generate the embedded synthetic Make3D set (cached)
	@if [ -f $(SYNTH_DIR)/synthetic.json ]; then echo "synthetic set cached in $(SYNTH_DIR)"; \
	else $(PY) -m replication data synthesize --out $(SYNTH_DIR) --n 400 --seed 0; fi

clean: ## remove generated runs and caches (keeps .venv and data/)
	rm -rf outputs multirun .cache reports/runs
