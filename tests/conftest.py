"""What the whole pytest run shares: servers where the tests only add to them, and a migrated empty
MLflow store that each test's new store copies."""

from __future__ import annotations

import gc
import os
import sys

import pytest

import servers
import stores

# The tests start hundreds of Python processes (DVC stages, their pool workers, servers), many in
# copies of the project whose sources have never been compiled. Where a machine sets
# PYTHONDONTWRITEBYTECODE, each of them would compile every module it imports (about a second a
# stage process); written once, the bytecode is read by the rest.
os.environ.pop("PYTHONDONTWRITEBYTECODE", None)
sys.dont_write_bytecode = False
# Each DVC command otherwise starts a daemon that imports DVC again to send a usage report (about a
# hundred in a run, 30 s of CPU): the tests' commands are no one's usage.
os.environ["DVC_NO_ANALYTICS"] = "1"


def pytest_collection_finish(session):
    """The test modules' imports (torch, MLflow, DVC, Dask: about 600,000 objects) live as long as the
    run: frozen, the collector's full passes during the tests and at exit leave them out."""
    gc.freeze()


@pytest.fixture(scope="session")
def postgres():
    """One PostgreSQL cluster for the run; each test or module takes a new database of it."""
    with servers.postgres_cluster() as cluster:
        yield cluster


@pytest.fixture(scope="session")
def empty_store_template(tmp_path_factory):
    """One MLflow store migrated for the run, the template each test's new store copies."""
    return stores.migrated_empty_store(tmp_path_factory.mktemp("empty-store"))


@pytest.fixture()
def mlflow_store(tmp_path, empty_store_template) -> str:
    """A new, empty MLflow store at `tmp_path`/mlflow.db: its sqlite:/// URI."""
    return stores.begin_store(empty_store_template, tmp_path)
