"""Servers shared by the whole pytest run where the tests only add to them."""

from __future__ import annotations

import pytest

import servers


@pytest.fixture(scope="session")
def postgres():
    """One PostgreSQL cluster for the run; each test or module takes a new database of it."""
    with servers.postgres_cluster() as cluster:
        yield cluster
