# morpinet-data: the DAG. Every rule has real file targets; `make -j2` runs
# independent recordings in parallel; a second run does nothing.
SHELL := /bin/bash
.DELETE_ON_ERROR:
.SUFFIXES:

PYTHON_SYS ?= python3
VENV       ?= .venv
PY         := $(VENV)/bin/python
CLI        := $(VENV)/bin/morpinet-data
INSTALLED  := $(VENV)/.installed
STAMP      := $(VENV)/.compiled
BUILD      ?= build
PIPELINE   ?= sample
DATA       ?= $(firstword $(wildcard ../shared/datasets/morpinet-public))
SAMPLE     := data/sample

.PHONY: help venv test lint bench evaluate train dataset ingest sync import clean test-min wheel-smoke reference-readers
help:  ## list targets
	@grep -E '^[a-z-]+:.*## ' $(MAKEFILE_LIST) | sed 's/:.*## /\t/'

# --- environment ------------------------------------------------------------
# torch is pinned first: 2.13.0 is a CPU wheel on disk; an unpinned torch would
# pull a multi-GB CUDA build.
$(INSTALLED): pyproject.toml
	test -x $(PY) || $(PYTHON_SYS) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q torch==2.13.0
	$(PY) -m pip install -q -e '.[dev]'
	touch $@
# The package's bytecode, compiled ahead whenever a module changes: an editable install
# leaves none, and where PYTHONDONTWRITEBYTECODE is set (as in many containers, and on
# the reference machine) every process would compile each of its modules from source
# again (paired runs of make dataset PIPELINE=paper: 0.13-0.30 s of 2.6-3.0 s). Every
# rule that runs the package depends on $(STAMP), the installed and compiled environment.
$(STAMP): $(INSTALLED) $(wildcard morpinet_data/*.py morpinet_data/*/*.py morpinet_data/*/*/*.py)
	$(PY) -m compileall -q morpinet_data
	touch $@
venv: $(STAMP)  ## create .venv with everything installed

# --- tests, lint, benchmarks ---------------------------------------------------
test: $(STAMP)  ## unit and end-to-end tests (uses ../shared when present)
	$(PY) -m pytest -q

lint: $(STAMP)  ## ruff and mypy (strict on the package)
	$(VENV)/bin/ruff check morpinet_data tests bench scripts
	$(VENV)/bin/mypy

# --- packaging: the declared floors, and the wheel as a user installs it --------------
# test-min: a second venv with constraints/minimum.txt (the floors of pyproject.toml),
# torch pinned first; the tests that need optional extras (datasets, onnx) skip there.
VENV_MIN ?= .venv-min
test-min:  ## the tests against the declared minimum versions (constraints/minimum.txt)
	test -x $(VENV_MIN)/bin/python || $(PYTHON_SYS) -m venv $(VENV_MIN)
	$(VENV_MIN)/bin/python -m pip install -q torch==2.13.0
	$(VENV_MIN)/bin/python -m pip install -q -c constraints/minimum.txt -e '.[torch,onnx]' pytest hypothesis
	$(VENV_MIN)/bin/python -m pytest -q -p no:cacheprovider $(MIN_TESTS)

wheel-smoke:  ## build the wheel, install it into a fresh venv, run the sample chain from elsewhere
	.ci/wheel-smoke

# The TypeScript MCAP reference reader (@mcap/core, what Foxglove reads MCAP with), pinned
# by its package-lock.json: tests/test_foxglove.py reads every MCAP the sample chain writes
# with it, and skips (saying why) where node or this install is missing.
READERS := tests/reference_readers
reference-readers: $(READERS)/node_modules/.installed  ## npm ci the TypeScript MCAP reader for the tests (needs node)
$(READERS)/node_modules/.installed: $(READERS)/package-lock.json $(READERS)/package.json
	cd $(READERS) && npm ci --no-audit --no-fund --ignore-scripts --fetch-timeout=30000 --fetch-retries=1 >/dev/null
	touch $@

bench: $(STAMP)  ## speed benchmarks -> $(BUILD)/bench/bench.json
	$(PY) bench/run.py --data "$(DATA)" --out $(BUILD)/bench/bench.json

# --- documentation -------------------------------------------------------------------
# The site from docs/ and mkdocs.yml (MkDocs + Material + mkdocstrings: the docs extra,
# installed on first use), strict: a broken link or anchor, a page missing from the nav or
# a docstring mkdocstrings cannot read fails. The performance page's tables come from
# $(BUILD)/bench/bench.json (scripts/bench_table.py; "no bench run yet" without one).
.PHONY: docs test-docs-slow test-docs-long
DOCS_INSTALLED := $(VENV)/.docs-installed
$(DOCS_INSTALLED): pyproject.toml | $(STAMP)
	$(PY) -m pip install -q -e '.[docs]'
	touch $@
docs: $(DOCS_INSTALLED)  ## the documentation site: mkdocs build --strict -> $(BUILD)/site
	MORPINET_BENCH_JSON=$(BUILD)/bench/bench.json NO_MKDOCS_2_WARNING=1 $(VENV)/bin/mkdocs build --strict --site-dir $(BUILD)/site

# The documented commands marked slow (the public dataset's paper pipeline, full training);
# make test runs the others (tests/docs).
test-docs-slow: $(STAMP)  ## the slow documented commands of README.md and docs/ (paper pipeline)
	$(PY) -m pytest -q tests/docs -m docs_slow
# The long ones: full training of the paper recipe and the benchmarks (tens of minutes).
test-docs-long: $(STAMP)  ## the long documented commands (full training, make bench)
	$(PY) -m pytest -q tests/docs -m docs_long

# --- the pipeline's own rules (ingest, import, windows), generated from its YAML ---
# `morpinet-data plan` writes one rule per stage with real file targets; make
# re-generates the fragment when the pipeline file changes.
PIPELINE_FILE := pipelines/$(PIPELINE).yaml
PLAN := $(BUILD)/pipelines/$(PIPELINE).mk
JOBS ?= $(or $(patsubst -j%,%,$(filter -j%,$(MAKEFLAGS))),2)
# --- engine of the per-recording stages: local (JOBS processes) or ray --------------
# ENGINE=ray: one Ray task per recording (import, windows); a local Ray of JOBS CPUs,
# or the cluster at RAY_ADDRESS. Needs the scale extra (pip install -e '.[scale]').
ENGINE ?= local
export MORPINET_ENGINE := $(ENGINE)
# `morpinet-data plan` through its lean entry (no typer, rich or numpy: ~0.15 s less per
# fresh build; the same output and errors, tested).
$(PLAN): $(PIPELINE_FILE) | $(STAMP)
	@mkdir -p $(@D)
	$(PY) -m morpinet_data.dataset.plan $< --data "$(DATA)" --stamps $(@D) > $@.tmp && mv $@.tmp $@
# Written by `plan` only when the hashed sections change (no recipe of their own).
$(BUILD)/pipelines/%.sha256: ;
ifneq ($(filter dataset evaluate train ingest sync import $(BUILD)/%,$(or $(MAKECMDGOALS),help)),)
include $(PLAN)
endif

# --- sync: raw MCAP -> synced MCAP (UTC, body frame, NED), with its evidence ------
$(BUILD)/mcap/synced/%.mcap: $(BUILD)/mcap/raw/%.mcap | $(STAMP)
	@mkdir -p $(BUILD)/reports/sync
	$(CLI) sync $< --out $@ --report $(BUILD)/reports/sync/$*.json --plot $(BUILD)/reports/sync/$*.png

dataset: $(DATASET_$(PIPELINE))  ## windowed Parquet + dataset.json of PIPELINE (default sample)
sync: $(BUILD)/mcap/synced/g.mcap  ## sync the embedded sample (report and plot in $(BUILD)/reports/sync)
ingest: $(BUILD)/mcap/raw/g.mcap  ## ingest the embedded sample

# --- import: every published trajectory with IMU files (outside any pipeline) -----
import: | $(STAMP)  ## import every published trajectory with IMU files -> $(BUILD)/mcap/synced/published/
	$(CLI) import-published --root $(DATA) $(foreach t,$(shell ls $(DATA)/dataset/syncdata/imu 2>/dev/null | sed -n 's/^IMU_\([a-z]*\)_.*/\1/p' | sort -u),--recording $(t)) --out-dir $(BUILD)/mcap/synced/published --jobs $(JOBS)

# --- train and evaluate --------------------------------------------------------------
# MODEL=dir (weights.pt + model.json) or WEIGHTS=file.pth skip training. Default model:
# the shipped models/paper for the sample; $(BUILD)/models/$(PIPELINE) (trained) otherwise.
MODEL_DIR := $(or $(MODEL),$(if $(filter sample,$(PIPELINE)),models/paper,$(BUILD)/models/$(PIPELINE)))
MODEL_ARG := $(if $(WEIGHTS),--weights $(WEIGHTS),--model $(MODEL_DIR))
MODEL_DEP := $(if $(WEIGHTS),$(WEIGHTS),$(MODEL_DIR)/model.json)
REPORT    := $(BUILD)/reports/$(PIPELINE)/metrics.json
# PROTOCOL=honest (default) or publisher: the publisher's evaluation quirk for quirk.
PROTOCOL  ?=
EVAL_ARGS := $(MODEL_ARG)$(if $(PROTOCOL), --protocol $(PROTOCOL))
# The evaluate arguments as a file that changes only when they do: a new MODEL,
# WEIGHTS or PROTOCOL re-runs evaluate (file times alone cannot tell).
$(BUILD)/reports/$(PIPELINE)/evaluate.args: FORCE
	@mkdir -p $(@D); echo '$(EVAL_ARGS)' | cmp -s - $@ || echo '$(EVAL_ARGS)' > $@
.PHONY: FORCE
FORCE:

$(BUILD)/models/%/model.json: $(BUILD)/datasets/%/dataset.json $(BUILD)/pipelines/%.training.sha256 | $(STAMP)
	$(CLI) train pipelines/$*.yaml --build $(BUILD) --out $(@D)
	$(CLI) export-onnx --model $(@D)

train: $(BUILD)/models/$(PIPELINE)/model.json  ## train D-Net on PIPELINE (paper: about 20 min on 2 cores, pinned numerics)

# seeds: PIPELINE's recipe over SEEDS seeds (the paper's 210, then 211, ...; or a list
# 1,2,3), each trained and evaluated (honest) -> $(BUILD)/seeds/$(PIPELINE)/seed_spread.{json,md}
# with mean ± std, min-max and the candidate (median validation L1). Resumes where it stopped.
SEEDS ?= 5
.PHONY: seeds
seeds: | $(STAMP)  ## train and evaluate PIPELINE over SEEDS seeds (default 5) -> seed_spread.md
	$(MAKE) --no-print-directory dataset PIPELINE=$(PIPELINE) BUILD=$(BUILD)
	$(PY) scripts/seed_spread.py $(PIPELINE_FILE) --seeds $(SEEDS) --build $(BUILD) --data "$(DATA)"

$(REPORT): $(DATASET_$(PIPELINE)) $(MODEL_DEP) $(PIPELINE_FILE) $(BUILD)/reports/$(PIPELINE)/evaluate.args | $(STAMP)
	$(CLI) evaluate $(PIPELINE_FILE) $(EVAL_ARGS) --data "$(DATA)" --build $(BUILD) --out $(@D)

evaluate: $(REPORT)  ## the main job: dataset, (model), metrics.json + report.md + plots for PIPELINE
	@sed -n '1,/^## MoRPI vs/p' $(BUILD)/reports/$(PIPELINE)/report.md

clean:  ## remove build outputs (keeps .venv)
	rm -rf $(BUILD)
