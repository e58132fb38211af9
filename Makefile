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

.PHONY: install install-test repro test ui clean-venv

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

# DVC runs stage commands through the shell: the venv's python must come first on PATH.
repro: $(STAMP)
	PATH="$(CURDIR)/$(BIN):$$PATH" $(BIN)/dvc repro
	@echo
	@echo "Results: data/ (datasets), metrics/ (per-run JSON), reports/ (tables and figures)."
	@echo "MLflow runs: $(MLFLOW_TRACKING_URI)  (browse them with: make ui)"

test: $(TEST_STAMP)
	$(BIN)/python -m pytest

ui: $(STAMP)
	@echo "MLflow UI on http://127.0.0.1:5000 (store: $(MLFLOW_TRACKING_URI))"
	$(BIN)/mlflow ui --backend-store-uri "$(MLFLOW_TRACKING_URI)" --host 127.0.0.1 --port 5000

clean-venv:
	rm -rf $(VENV)
