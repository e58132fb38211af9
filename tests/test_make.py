"""The Makefile's guards, run as a user would on a copy of the project: what `make repro` says, and
leaves, where the recordings are missing."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
GENERATED = ("metrics", "results", "reports", "dvc.lock")


def copy_of_the_project(directory: Path) -> Path:
    """The project's files in `directory/project`, with no shared/ beside it and an empty DVC remote."""
    listed = subprocess.run(["git", "ls-files", "-co", "--exclude-standard", "-z"], cwd=ROOT, capture_output=True,
                            text=True, check=True).stdout.split("\0")
    repo = directory / "project"
    for name in listed:
        if name and (ROOT / name).is_file() and not name.startswith(GENERATED):
            (repo / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(ROOT / name, repo / name)
    (repo / ".venv").symlink_to(Path(sys.executable).parents[1])  # `make` finds this environment's tools
    (directory / "empty-remote").mkdir()
    (repo / ".dvc/config.local").write_text(f'[\'remote "local"\']\n    url = {directory / "empty-remote"}\n')
    subprocess.run(["git", "init", "-q"], cwd=repo, check=True)
    return repo


def test_without_the_recordings_make_repro_names_them_and_where_they_come_from_in_one_line(tmp_path):
    repo = copy_of_the_project(tmp_path)
    assert not (tmp_path / "shared").exists()
    env = {**os.environ, "MLFLOW_TRACKING_URI": f"sqlite:///{repo / 'mlflow.db'}"}
    done = subprocess.run(["make", "repro", "STAMP="], cwd=repo, env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode != 0
    said = [line for line in done.stderr.splitlines() if not line.startswith("make")]
    assert len(said) == 1 and said[0].startswith("data/raw/stitch-by-stitch: the real recordings are missing"), said
    assert "sabetta/stitch-by-stitch" in said[0] and "0ed27f35dcf5c3bda874f214bbcab0455055edf0" in said[0]
    assert "dvc pull" in said[0] and "real.source_dir" in said[0]
    assert not (repo / "data/raw/stitch-by-stitch").exists() and not (repo / "dvc.lock").exists()
