# ursafe — make targets. Every target creates .venv from the project's own files if needed.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
OUT ?= out
DATA ?= ../shared/data/ur10e-real

.PHONY: run test test-slow bench lint format regenerate sweep reproduce reproduce-real crossval \
	results results-real results-crossval doc-numbers docs clean

$(STAMP): pyproject.toml
	@echo "creating $(VENV) and installing ursafe with its dependencies (a few minutes the first time)"
	$(PY) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --progress-bar off -e '.[test]'
	touch $(STAMP)

run: $(STAMP)
	$(BIN)/ursafe run -o $(OUT)/run

test: $(STAMP)
	$(BIN)/pytest

test-slow: $(STAMP)
	$(BIN)/pytest -m "slow or not slow"

bench: $(STAMP)
	$(BIN)/python benchmarks/run_all.py --output docs/performance.md

lint: $(STAMP)
	$(BIN)/ruff check ursafe tests benchmarks docs/tools
	$(BIN)/ruff format --check ursafe tests benchmarks docs/tools
	$(BIN)/mypy

format: $(STAMP)
	$(BIN)/ruff format ursafe tests benchmarks docs/tools

regenerate: $(STAMP)
	$(BIN)/ursafe regressor

sweep: $(STAMP)
	$(BIN)/ursafe trajectory sweep -o $(OUT)/sweep

# User runs: everything lands in $(OUT), the committed files are never touched.
reproduce: $(STAMP)
	$(BIN)/ursafe reproduce -o $(OUT)/reproduce

reproduce-real: $(STAMP)
	$(BIN)/ursafe reproduce-real --data $(DATA) -o $(OUT)/reproduce-real

# Leave-one-run-out on the real runs against the published model (about 11 minutes).
crossval: $(STAMP)
	$(BIN)/ursafe crossval -c configs/ur10e-real.toml --data $(DATA) -o $(OUT)/crossval

# Developer targets: regenerate the committed reports in docs/results*/.
results: $(STAMP)
	$(BIN)/ursafe reproduce -o docs/results

results-real: $(STAMP)
	$(BIN)/ursafe reproduce-real --data $(DATA) -o docs/results-real

results-crossval: $(STAMP)
	$(BIN)/ursafe crossval -c configs/ur10e-real.toml --data $(DATA) -o docs/crossval

# After results / results-real: the numbers docs/*.md quote from them.
doc-numbers: $(STAMP)
	$(BIN)/python docs/tools/docnumbers.py

docs: $(STAMP)
	$(BIN)/python -m ursafe.cli.reference > docs/cli-reference.md

clean:
	rm -rf $(VENV) $(OUT) build *.egg-info
