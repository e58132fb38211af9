"""MLflow SQLite stores for tests that need a store, not its creation: MLflow migrates a new store's
tables (about a second of CPU), so a run migrates one empty store and each test begins with a copy."""

from __future__ import annotations

import contextlib
import shutil
import sqlite3
from pathlib import Path

STORE = "mlflow.db"


def migrated_empty_store(directory: Path) -> Path:
    """A new MLflow store in `directory`, its tables created by MLflow itself and nothing in them but
    the Default experiment."""
    from mlflow.tracking import MlflowClient

    path = directory / STORE
    MlflowClient(tracking_uri=f"sqlite:///{path}").search_experiments()
    return path


def begin_store(template: Path, directory: Path) -> str:
    """`directory`/mlflow.db as MLflow begins a store there (a copy of `template`, its Default
    experiment's artifacts under `directory`/mlruns, where MLflow puts them): the store's URI."""
    path = directory / STORE
    shutil.copyfile(template, path)
    with contextlib.closing(sqlite3.connect(path)) as db, db:
        db.execute("UPDATE experiments SET artifact_location = ? WHERE experiment_id = 0",
                   (str(directory.resolve() / "mlruns" / "0"),))
    return f"sqlite:///{path}"
