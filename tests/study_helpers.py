"""Helpers for the studies' tests: tasks that studies/tasks.py's spawned workers can import, and a
study's own command."""

import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def square(task: dict) -> dict:
    time.sleep(task.get("sleep", 0.0))
    if task["n"] < 0:
        raise ValueError(f"negative: {task['n']}")
    return {"n": task["n"], "square": task["n"] ** 2, "pid": os.getpid()}


def loaded(task: dict) -> dict:
    """Whether `task["module"]` was imported in this worker before its task began."""
    return {"n": task["n"], "loaded": task["module"] in sys.modules}


def key(row: dict) -> str:
    return str(row["n"])


def study_env() -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT / "src"), str(ROOT)])}


def study(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    """`python -m studies.<name> …` from the repository root, as its README says."""
    return subprocess.run([sys.executable, "-m", *args], cwd=ROOT, env=study_env(), capture_output=True, text=True,
                          timeout=timeout)
