# Two commands for a new user: `make repro` and `make test`. Both create .venv on first use and
# reinstall only when pyproject.toml changed (the stamp is keyed on its hash).
SHELL := /bin/bash
PYTHON ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
PYPROJECT_HASH := $(shell sha256sum pyproject.toml | cut -c1-16)
STAMP := $(VENV)/.installed-$(PYPROJECT_HASH)
TEST_STAMP := $(VENV)/.installed-test-$(PYPROJECT_HASH)
export MLFLOW_TRACKING_URI ?= sqlite:///$(CURDIR)/mlflow.db
PROFILE ?= default
JOBS ?= 2
# DVC runs stage commands through the shell: the venv's python must come first on PATH.
DVC := PATH="$(CURDIR)/$(BIN):$$PATH" $(BIN)/dvc

.PHONY: install install-test repro exp queue-start test ui clean-venv

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip

$(STAMP): | $(BIN)/python
	rm -f $(VENV)/.installed-*
	$(BIN)/pip install --quiet -e .
	touch $@

$(TEST_STAMP): | $(BIN)/python
	rm -f $(VENV)/.installed-*
	$(BIN)/pip install --quiet -e '.[test]'
	touch $@ $(STAMP)

install: $(STAMP)

install-test: $(TEST_STAMP)

repro: $(STAMP)
	$(DVC) repro
	@echo
	@echo "Results: reports/index.html (every table and figure), reports/*.md, metrics/ (per-run scalars), results/ (per-run detail)."
	@echo "MLflow runs: $(MLFLOW_TRACKING_URI)  (browse them with: make ui)"

# One DVC experiment with a profile's params (default = params.yaml as it is; others: profiles/*.yaml)
# and any further values in SET:
#   make exp PROFILE=paper                          run it now
#   make exp SET="train_sim.lr=1e-3" QUEUE=1        queue one point of a sweep; `make queue-start` runs them
exp: $(STAMP)
	@set -f; args=$$($(BIN)/elastic-context profile $(PROFILE)) || exit 2; \
	args="$$args $(foreach value,$(SET),-S $(value))"; \
	echo "dvc exp run $(if $(QUEUE),--queue )$$(echo $$args) $(EXP_ARGS)"; \
	$(DVC) exp run $(if $(QUEUE),--queue) $$args $(EXP_ARGS)

# Queued experiments run in temporary copies of the repo, JOBS at a time; their MLflow runs land in
# this repo's mlflow.db (the URI is absolute) and their results come back as DVC experiments.
queue-start: $(STAMP)
	$(DVC) queue start -j $(JOBS)
	@echo "Follow with: $(BIN)/dvc queue status; results: $(BIN)/dvc exp show"

test: $(TEST_STAMP)
	$(BIN)/python -m pytest

ui: $(STAMP)
	@echo "MLflow UI on http://127.0.0.1:5000 (store: $(MLFLOW_TRACKING_URI))"
	$(BIN)/mlflow ui --backend-store-uri "$(MLFLOW_TRACKING_URI)" --host 127.0.0.1 --port 5000

clean-venv:
	rm -rf $(VENV)
