"""Where MLflow runs go: `MLFLOW_TRACKING_URI` if set, else a SQLite store at the repository root.

Never the `./mlruns` file store (recent MLflow refuses it) and never a relative path: DVC runs
queued experiments in temporary copies of the repository, and their runs must still land in the
one store the user browses with `make ui`.
"""

from __future__ import annotations

import os
from pathlib import Path


def repo_root(start: Path | None = None) -> Path:
    """The nearest directory at or above `start` (default: cwd) that holds dvc.yaml or .git."""
    here = (start or Path.cwd()).resolve()
    for candidate in (here, *here.parents):
        if (candidate / "dvc.yaml").is_file() or (candidate / ".git").exists():
            return candidate
    return here


def default_tracking_uri(root: Path | None = None) -> str:
    return f"sqlite:///{(root or repo_root()) / 'mlflow.db'}"


def tracking_uri() -> str:
    return os.environ.get("MLFLOW_TRACKING_URI") or default_tracking_uri()
