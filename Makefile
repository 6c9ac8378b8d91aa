# make3d-replication. On a fresh clone only two commands are needed:
#   make replicate   set up, build the synthetic data set (or use DATA=DIR), run every variant, report
#   make test        set up and run the tests
SHELL := /bin/bash
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
# what every target needs first: .venv as uv.lock says (SETUP= : .venv as it is, e.g. for the tests
# that run make from inside the test suite)
SETUP ?= $(STAMP)
# uv.lock: uv's lock of the project, every package of .venv with the sha256 of each file (`make lock`)
LOCK := uv.lock
UV := $(VENV)/bin/uv
# uv works on this checkout's .venv, with the interpreter .venv was made from
export UV_PROJECT_ENVIRONMENT := $(abspath $(VENV))
export UV_PYTHON_DOWNLOADS := never
UPGRADE ?=
DATA ?=
# where reports go: the synthetic job's (committed) report in REPORTS_DIR itself, a data set's in
# REPORTS_DIR/data/<its folder's name>/<job>/ (OUT=DIR: a folder of your choice)
REPORTS_DIR ?= reports
# the job a report belongs to (`make papers` and `make test134` set it; a folder per job of a data set)
JOB ?= replicate
# SIZE=small (CI): the same job on the synthetic set at 568 x 426 px with 11 x 61 depth grids
# (every count, split and experiment as in the full job), into reports/small/; the committed
# report is always the full-size one
SIZE ?= full
ifeq ($(SIZE),small)
SYNTH_DIR ?= data/synthetic-small-s0
SYNTH_OPTS := --height 568 --width 426 --rows 11 --cols 61
GEN_ARGS := 'dataset.generate.image_size=[568,426]' 'dataset.generate.grid_shape=[11,61]'
SYNTH_OUT := $(REPORTS_DIR)/small
else ifeq ($(SIZE),full)
SYNTH_DIR ?= data/synthetic-s0
SYNTH_OPTS :=
GEN_ARGS :=
SYNTH_OUT := $(REPORTS_DIR)
else
$(error SIZE must be full or small, not '$(SIZE)')
endif
# A real data set's runs, benchmarks, stage times and report never share a folder with another
# data set's or with the committed synthetic report; each such job starts from an empty runs folder.
ifeq ($(strip $(DATA)),)
OUT ?= $(SYNTH_OUT)
RUNS_DIR ?= $(OUT)/runs/replicate
SENS_DIR ?= $(OUT)/runs/sensitivity
else
OUT ?= $(REPORTS_DIR)/data/$(notdir $(abspath $(DATA)))/$(JOB)
RUNS_DIR ?= $(OUT)/runs
SENS_DIR ?= $(OUT)/sensitivity
endif
BENCH_DIR := $(OUT)/benchmarks
REPORT := $(OUT)/REPORT.md
# what `make replicate` runs (replication/conf/experiment/): the papers' protocol with the default
# features and with the Make3D code's conventions, and the Train400 -> Test134 benchmark
EXPERIMENTS ?= all_variants make3d_code test134 test134_make3d_code
# the experiments on the fixed Train400 -> Test134 split (their config overrides /split to it);
# every other one is the papers' protocol, a seeded random split of Train400
FIXED_SPLIT := $(basename $(notdir $(shell grep -l 'override /split: train400_test134' replication/conf/experiment/*.yaml)))
# N_TRAIN / N_TEST: the papers' protocol's split sizes (split.n_train / split.n_test; default: the
# split config's own); SEEDS: its split seeds (e.g. 0 or 0,1; default: each experiment's five)
N_TRAIN ?=
N_TEST ?=
SEEDS ?=
ifneq ($(if $(strip $(N_TRAIN)),1)$(if $(strip $(N_TEST)),1),$(if $(strip $(N_TRAIN)$(N_TEST)),11))
$(error N_TRAIN and N_TEST go together: give both split sizes, or neither for the default rule)
endif
PAPERS_ARGS := $(if $(N_TRAIN),split.n_train=$(N_TRAIN)) $(if $(N_TEST),split.n_test=$(N_TEST)) $(if $(SEEDS),split.seed=$(SEEDS))
# OVERRIDES: more Hydra overrides for every job, e.g. OVERRIDES='cue=haze,baseline cache_dir=DIR'
OVERRIDES ?=
comma := ,
empty :=
space := $(empty) $(empty)

.DEFAULT_GOAL := help
.PHONY: help setup lock test test-slow lint format replicate papers test134 synthetic data prepare prepare-only sweep sweep-only bench bench-short bench-report bench-study bench-prepare bench-jobs bench-compare report sensitivity check baseline clean

help: ## list the targets
	@grep -E '^[a-zA-Z0-9_-]+:.*## ' $(MAKEFILE_LIST) | awk -F':.*## ' '{printf "  %-14s %s\n", $$1, $$2}'

# uv is bootstrapped with pip from its own pin in uv.lock (hashes required; the module reads the
# lock with the standard library alone), then installs the lock exactly (sync: removes what the
# lock does not hold). The package itself is built without build isolation, from the locked
# setuptools, so the first sync installs everything but the package, the second the package.
# Bytecode is compiled at install (uv does not by default): with PYTHONDONTWRITEBYTECODE set, as
# on CI machines, every process would otherwise compile scipy, pandas and matplotlib again (4 s
# of scipy.stats alone, in each test worker, Hydra job and benchmark process).
$(STAMP): $(LOCK) pyproject.toml
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	@$(PY) -m replication.environment --uv-requirement > $(VENV)/uv-requirement.txt
	$(PY) -m pip install -q --disable-pip-version-check --require-hashes --no-deps -r $(VENV)/uv-requirement.txt
	$(UV) sync -q --locked --compile-bytecode --no-install-project
	$(UV) sync -q --locked --compile-bytecode
	@$(PY) -m compileall -q -j 0 replication tests > /dev/null
	@touch $(STAMP)

setup: ## create .venv, or bring it back to uv.lock (uv sync --locked: every file hash-checked); package editable
	@rm -f $(STAMP)
	@$(MAKE) --no-print-directory $(STAMP)

lock: $(SETUP) ## re-resolve uv.lock from pyproject.toml (uv lock; UPGRADE=1: newest allowed versions)
	$(UV) lock $(if $(UPGRADE),--upgrade)

# the tests on TEST_WORKERS processes (pytest-xdist); each file's tests stay on one worker, so a
# file's module and session fixtures are built once. `make test` leaves out the end-to-end tests
# marked slow (whole make jobs, Hydra sweeps in subprocesses, a wheel install); `make test-slow`
# runs those, and CI runs both
TEST_WORKERS ?= auto
# PYTHONDONTWRITEBYTECODE (set on some machines) would make pytest rewrite the asserts of every
# test module again in every worker of every run: its cache is allowed here (in __pycache__)
PYTEST := PYTHONDONTWRITEBYTECODE= $(PY) -m pytest -q -n $(TEST_WORKERS) --dist loadfile
test: $(SETUP) ## run the tests but the slow end-to-end ones (pytest's "no tests collected", exit 5, is a failure)
	@$(PYTEST) -m "not slow"; rc=$$?; \
	if [ $$rc -eq 5 ]; then echo "make test: no tests were collected" >&2; fi; exit $$rc

test-slow: $(SETUP) ## run only the slow end-to-end tests (CI runs them after make test)
	@$(PYTEST) -m slow; rc=$$?; \
	if [ $$rc -eq 5 ]; then echo "make test-slow: no tests were collected" >&2; fi; exit $$rc

lint: $(SETUP) ## ruff check + format check
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

format: $(SETUP) ## apply ruff format and fixes
	$(VENV)/bin/ruff format .
	$(VENV)/bin/ruff check --fix .

# ON_BAD=skip: leave out bad files of a real download (recorded in each run's skipped.json)
ON_BAD ?= raise
ifeq ($(strip $(DATA)),)
DATA_ROOT := $(SYNTH_DIR)
DATA_ARGS := dataset=synthetic dataset.root=$(SYNTH_DIR) dataset.on_bad=$(ON_BAD) $(GEN_ARGS) $(OVERRIDES)
else
DATA_ROOT := $(DATA)
DATA_ARGS := dataset=make3d dataset.root=$(DATA) dataset.on_bad=$(ON_BAD) $(OVERRIDES)
endif
# the arguments of experiment $(1): the papers' protocol's split settings unless its split is fixed
exp_args = $(DATA_ARGS) $(if $(filter $(1),$(FIXED_SPLIT)),,$(PAPERS_ARGS))
commas = $(subst $(space),$(comma),$(strip $(1)))
PAPERS_EXPERIMENTS = $(filter-out $(FIXED_SPLIT),$(EXPERIMENTS))
FIXED_EXPERIMENTS = $(filter $(FIXED_SPLIT),$(EXPERIMENTS))

synthetic: $(SETUP) ## generate the embedded synthetic Make3D set once: Train400 (400) + Test134 (134) parts
	$(PY) -m replication data synthesize --out $(SYNTH_DIR) --n-train 400 --n-test 134 --seed 0 $(SYNTH_OPTS)

data: $(SETUP)
	@if [ -z "$(strip $(DATA))" ]; then $(MAKE) --no-print-directory synthetic; fi

prepare: data prepare-only ## features of every image and the normal equations of every job, one pass per feature set

sweep: prepare sweep-only ## run EXPERIMENTS (Hydra multiruns; two at a time with two cores, else 2 joblib workers) into RUNS_DIR/<experiment>/

# the steps alone, as `make replicate` runs them (each stage once)
# one pass per feature set over every experiment; split settings given for the papers' protocol
# (PAPERS_ARGS) do not apply to the fixed split, whose experiments are then prepared on their own
prepare-only: $(SETUP)
ifeq ($(strip $(PAPERS_ARGS)),)
	$(PY) -m replication prepare +experiment=$(call commas,$(EXPERIMENTS)) $(DATA_ARGS)
else
	$(if $(PAPERS_EXPERIMENTS),$(PY) -m replication prepare +experiment=$(call commas,$(PAPERS_EXPERIMENTS)) $(DATA_ARGS) $(PAPERS_ARGS))
	$(if $(FIXED_EXPERIMENTS),$(PY) -m replication prepare +experiment=$(call commas,$(FIXED_EXPERIMENTS)) $(DATA_ARGS))
endif

# physical cores among the CPUs this process may run on (a cpuset or taskset counts)
PHYSICAL_CORES := $(shell $(PYTHON) -c 'import os; t = "/sys/devices/system/cpu/cpu%d/topology/"; \
  print(len({tuple(open(t % c + f).read() for f in ("physical_package_id", "core_id")) \
  for c in os.sched_getaffinity(0)}))' 2>/dev/null)
TWO_CORES := $(shell test 0$(PHYSICAL_CORES) -ge 2 && echo yes)
# One experiment's multirun into RUNS_DIR/<experiment>/, which it replaces ($(1): the experiment,
# $(2): overrides that the experiment's own and the user's (OVERRIDES) come after, and so win).
sweep_run = $(PY) -m replication.run -m +experiment=$(1) $(2) $(call exp_args,$(1)) hydra.sweep.dir=$(RUNS_DIR)/$(1)
sweep_one = rm -rf $(RUNS_DIR)/$(1) && $(call sweep_run,$(1))
# With two physical cores and several experiments, two experiments run at a time, each one job at
# a time in its own process (the 1st, 3rd, ... experiment, and the 2nd, 4th, ...): one multirun
# at a time with 2 workers left a core idle while each multirun started and while its last
# jobs ran. Each job gets the BLAS threads a 2-worker multirun gives it (cores / 2, as
# replication/run.py divides them), so the numbers are the same either way. OVERRIDES that set
# the launcher or the threads keep one multirun at a time, as they ask. Each multirun runs in the
# background so that a TERM to its stream's shell stops it; a failing one names itself and stops
# its stream; the second stream's output is shown when it is done, or stopped.
SWEEP_STREAM_ARGS = hydra.launcher.n_jobs=1 \
  blas_threads=$(shell $(PYTHON) -c 'import os; print(max(1, (os.cpu_count() or 1) // 2))')
SWEEP_STREAMS := $(if $(TWO_CORES),$(shell test $(words $(EXPERIMENTS)) -ge 2 && echo yes))
ifneq ($(findstring launcher,$(OVERRIDES))$(findstring blas_threads,$(OVERRIDES)),)
SWEEP_STREAMS :=
endif
odd_words = $(foreach i,$(shell seq 1 2 $(words $(1))),$(word $(i),$(1)))
even_words = $(foreach i,$(shell seq 2 2 $(words $(1))),$(word $(i),$(1)))
sweep_stream = job=; trap 'kill $$job 2>/dev/null; exit 143' TERM; \
  $(foreach e,$(1),rm -rf $(RUNS_DIR)/$(e) && { $(call sweep_run,$(e),$(SWEEP_STREAM_ARGS)) & job=$$!; \
  wait $$job || { rc=$$?; echo "sweep: experiment $(e) failed ($$rc)" >&2; exit $$rc; }; job=; } && ) true

sweep-only: $(SETUP)
ifeq ($(SWEEP_STREAMS),yes)
	@log=$$(mktemp); first=; second=; \
	trap 'kill $$first $$second 2>/dev/null; wait; cat $$log; rm -f $$log; exit 130' INT; \
	trap 'kill $$first $$second 2>/dev/null; wait; cat $$log; rm -f $$log; exit 143' TERM; \
	( $(call sweep_stream,$(call even_words,$(EXPERIMENTS))) ) > $$log 2>&1 & second=$$!; \
	( $(call sweep_stream,$(call odd_words,$(EXPERIMENTS))) ) & first=$$!; \
	wait $$first; rc=$$?; wait $$second; rc2=$$?; trap - INT TERM; cat $$log; rm -f $$log; \
	[ $$rc -eq 0 ] && [ $$rc2 -eq 0 ]
else
	@$(foreach e,$(EXPERIMENTS),$(call sweep_one,$(e)) && ) true
endif

bench: $(SETUP) ## run the benchmarks, JSON into reports/benchmarks/
	@mkdir -p $(BENCH_DIR)
	$(PY) -m pytest tests/benchmarks -q -o addopts="" -p no:cacheprovider --benchmark-only \
	  --benchmark-json=$(BENCH_DIR)/benchmarks.json --benchmark-min-rounds=5 \
	  --benchmark-storage=file://$(BENCH_DIR)/storage --benchmark-autosave

bench-short: $(SETUP) ## every benchmark in a short mode (CI): few rounds, reports/benchmarks/benchmarks-short.json
	@mkdir -p $(BENCH_DIR)
	$(PY) -m pytest tests/benchmarks -q -o addopts="" -p no:cacheprovider --benchmark-only \
	  --benchmark-json=$(BENCH_DIR)/benchmarks-short.json --benchmark-min-rounds=1 \
	  --benchmark-max-time=0.5 --benchmark-warmup=off

# The report's timings: each feature set's interleaved depth-map rounds compare its variants with
# one another only, in CPU seconds of one thread, so on two physical cores or more (hardware
# threads of one core would share it) the two feature sets are timed at once, one process each
# (benchmarks-default.json, benchmarks-make3d_code.json); the wall-clock ones (JPEG decode, union
# features) run after them, alone (benchmarks.json). Both timings run in the background so that
# the shell, waiting, stops both at once on an interrupt or a TERM
BENCH_REPORT := $(PY) -m pytest tests/benchmarks -q -o addopts="" -p no:cacheprovider --benchmark-only \
  --benchmark-min-rounds=5
BENCH_WALL := jpeg_decode or bench_union
bench-report: $(SETUP) ## only the timings the report shows (every variant's depth map in interleaved rounds, JPEG decode, union features)
	@mkdir -p $(BENCH_DIR)
	@rm -f $(BENCH_DIR)/benchmarks.json $(BENCH_DIR)/benchmarks-default.json $(BENCH_DIR)/benchmarks-make3d_code.json
ifeq ($(TWO_CORES),yes)
	@log=$(BENCH_DIR)/benchmarks-make3d_code.log; \
	$(BENCH_REPORT) -k "timing_interleaved and make3d_code" \
	  --benchmark-json=$(BENCH_DIR)/benchmarks-make3d_code.json > $$log 2>&1 & second=$$!; \
	$(BENCH_REPORT) -k "timing_interleaved and not make3d_code" \
	  --benchmark-json=$(BENCH_DIR)/benchmarks-default.json & first=$$!; \
	trap 'kill $$first $$second 2>/dev/null; exit 130' INT; \
	trap 'kill $$first $$second 2>/dev/null; exit 143' TERM; \
	wait $$first; rc=$$?; wait $$second; rc2=$$?; trap - INT TERM; cat $$log; rm -f $$log; \
	if [ $$rc2 -ne 0 ]; then echo "bench-report: the make3d_code timing failed ($$rc2)" >&2; fi; \
	[ $$rc -eq 0 ] && [ $$rc2 -eq 0 ]
	$(BENCH_REPORT) -k "$(BENCH_WALL)" --benchmark-json=$(BENCH_DIR)/benchmarks.json
else
	$(BENCH_REPORT) -k "timing_interleaved or $(BENCH_WALL)" --benchmark-json=$(BENCH_DIR)/benchmarks.json
endif

bench-study: $(SETUP) ## the 30-run sweep vs one run, features cached, Grams cold (after `make prepare`); reports/benchmarks/study.json
	@mkdir -p $(BENCH_DIR)
	STUDY=1 BENCH_OVERRIDES="$(DATA_ARGS)" $(PY) -m pytest tests/benchmarks/test_bench_study.py -q -o addopts="" -p no:cacheprovider \
	  --benchmark-only --benchmark-json=$(BENCH_DIR)/study.json

bench-prepare: $(SETUP) ## prepare (features cached, Grams cold) beside its GEMM floor, and its peak memory (after `make prepare`); reports/benchmarks/prepare.json
	@mkdir -p $(BENCH_DIR)
	STUDY=1 PREPARE_EXPERIMENTS=$(call commas,$(EXPERIMENTS)) BENCH_OVERRIDES="$(DATA_ARGS)" \
	  $(PY) -m pytest tests/benchmarks/test_bench_prepare.py -q -s -o addopts="" -p no:cacheprovider \
	  --benchmark-only --benchmark-json=$(BENCH_DIR)/prepare.json

bench-jobs: $(SETUP) ## Hydra's fixed cost per job: the papers' 30-job sweep of a job that does nothing; reports/benchmarks/jobs.json
	@mkdir -p $(BENCH_DIR)
	STUDY=1 $(PY) -m pytest tests/benchmarks/test_bench_hydra.py -q -s -o addopts="" -p no:cacheprovider \
	  --benchmark-only --benchmark-json=$(BENCH_DIR)/jobs.json

BENCH_BASE ?=
bench-compare: $(SETUP) ## compare with the last `make bench` run (or BENCH_BASE=NNNN); fails on +25% median
	$(PY) -m pytest tests/benchmarks -q -o addopts="" -p no:cacheprovider --benchmark-only \
	  --benchmark-storage=file://$(BENCH_DIR)/storage $(if $(BENCH_BASE),--benchmark-compare=$(BENCH_BASE),--benchmark-compare) \
	  --benchmark-compare-fail=median:25% --benchmark-min-rounds=5

# the sensitivity study's runs (SENS_DIR, from `make sensitivity`) join the report when present; the
# report checks they were made on the same data and settings as the main runs
report: $(SETUP) ## build REPORT (reports/REPORT.md; a data set's in its folder) from RUNS_DIR, BENCH_DIR and SENS_DIR
	$(PY) -m replication report --runs $(RUNS_DIR) --out $(REPORT) --benchmarks $(BENCH_DIR) \
	  $(if $(wildcard $(SENS_DIR)),--sensitivity $(SENS_DIR))

# The sensitivity study (replication/conf/sensitivity.yaml): per variation, the papers' protocol with
# its overrides added (prepare, then the multirun) into SENS_DIR/<name>/. A variation's earlier runs
# are removed before it starts, and its sweep writes <name>.part, moved into place only when it
# succeeds: a variation that fails is listed as incomplete in the report (never its older runs),
# the others still run, the report is rebuilt, and make fails naming it. VARIATIONS="a b": only
# those (default: all). Needs the main job's runs (make replicate), made by the same code.
VARIATIONS ?=
SENS_STAGES := $(PY) -m replication.stages --out $(SENS_DIR)/stages.json
sensitivity: data ## every open setting varied alone from the default (papers' protocol each), then the report
	@test -d $(RUNS_DIR) || { echo "make sensitivity: no main runs in $(RUNS_DIR); run make replicate first" >&2; exit 2; }
	@$(PY) -m replication.sensitivity --check > /dev/null
	@mkdir -p $(SENS_DIR) && $(SENS_STAGES) --start
	@set -f; exp=$$($(PY) -m replication.sensitivity --experiment) || exit 2; \
	names="$(VARIATIONS)"; [ -n "$$names" ] || names=$$($(PY) -m replication.sensitivity --list) || exit 2; \
	for v in $$names; do $(PY) -m replication.sensitivity --overrides $$v > /dev/null || exit 2; done; \
	failed=""; \
	for v in $$names; do \
	  mapfile -t ov < <($(PY) -m replication.sensitivity --overrides $$v) && [ $${#ov[@]} -gt 0 ] || exit 2; \
	  echo "sensitivity: $$v (+experiment=$$exp $${ov[*]})"; \
	  rm -rf $(SENS_DIR)/$$v $(SENS_DIR)/$$v.part && mkdir -p $(SENS_DIR)/$$v.part; \
	  if $(SENS_STAGES) --stage $$v -- bash -c "$(PY) -m replication prepare +experiment=$$exp $(DATA_ARGS) $(PAPERS_ARGS) \"\$$@\" && \
	    $(PY) -m replication.run -m +experiment=$$exp $(DATA_ARGS) $(PAPERS_ARGS) \"\$$@\" hydra.sweep.dir=$(SENS_DIR)/$$v.part" _ "$${ov[@]}"; \
	  then mv $(SENS_DIR)/$$v.part $(SENS_DIR)/$$v; \
	  else echo "make sensitivity: variation $$v failed (its runs so far: $(SENS_DIR)/$$v.part)" >&2; failed="$$failed $$v"; fi; \
	done; \
	if [ -z "$$failed" ]; then $(SENS_STAGES) --complete; fi; \
	$(MAKE) --no-print-directory report || exit 1; \
	if [ -n "$$failed" ]; then echo "make sensitivity: failed:$$failed (listed as incomplete in $(REPORT))" >&2; exit 1; fi

# each stage's wall and CPU time goes to BENCH_DIR/replicate-stages.json (shown in the report); it is
# kept aside (.part) until every stage before the report has succeeded
STAGES := $(PY) -m replication.stages --out $(BENCH_DIR)/replicate-stages.json
# BENCH_TARGET=none: no benchmark stage
BENCH_TARGET ?= bench-report
replicate: $(SETUP) ## everything on the synthetic default (or DATA=DIR, a real Make3D folder): both protocols, both feature sets, benchmarks, report
	@echo "replicate: $(JOB) on $(DATA_ROOT); runs in $(RUNS_DIR), report $(REPORT)"
	@$(if $(strip $(DATA)),rm -rf $(RUNS_DIR))
	@$(STAGES) --start
	@$(STAGES) --stage data -- $(MAKE) --no-print-directory data
	@$(STAGES) --stage prepare -- $(MAKE) --no-print-directory prepare-only
	@$(STAGES) --stage sweep -- $(MAKE) --no-print-directory sweep-only
	@$(if $(filter none,$(BENCH_TARGET)),,$(STAGES) --stage benchmarks -- $(MAKE) --no-print-directory $(BENCH_TARGET))
	@$(STAGES) --complete
	@$(STAGES) --stage report -- $(MAKE) --no-print-directory report
	@$(STAGES) --summary --report $(REPORT)

papers: ## the papers' protocol only (Tables 1-2, both feature sets); DATA=DIR for real Make3D
	@$(MAKE) --no-print-directory replicate EXPERIMENTS="all_variants make3d_code" JOB=papers

test134: ## the Train400 -> Test134 benchmark only; DATA=DIR for real Make3D
	@$(MAKE) --no-print-directory replicate EXPERIMENTS="test134" JOB=test134

check: $(SETUP) ## uv.lock vs pyproject.toml and .venv vs uv.lock (uv), then the accuracy gate: every variant vs tests/baselines/
	@$(PY) -m replication.environment --check || { echo "make check: uv.lock or .venv is out of date (fix above)" >&2; exit 1; }
	$(PY) -m replication.check --baseline tests/baselines/check.json

baseline: $(SETUP) ## rewrite the accuracy baseline on purpose (review the diff)
	$(PY) -m replication.check --baseline tests/baselines/check.json --update

clean: ## remove generated runs and caches (keeps .venv and data/)
	rm -rf outputs multirun .cache reports/runs
