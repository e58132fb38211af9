"""`elastic-context prune-lock`: a real DVC repository whose matrix lost an item keeps its other entries."""

import subprocess
import sys
from pathlib import Path

import yaml

from elastic_context.cli import main as cli_main

DVC = str(Path(sys.executable).parent / "dvc")


def sh(cwd: Path, *command: str) -> str:
    return subprocess.run(command, cwd=cwd, check=True, capture_output=True, text=True).stdout


def test_prune_lock_removes_only_the_entries_dvc_yaml_no_longer_defines(tmp_path, capsys):
    sh(tmp_path, "git", "init", "-q")
    sh(tmp_path, DVC, "init", "-q")
    (tmp_path / "dvc.yaml").write_text(yaml.safe_dump({"stages": {"make": {
        "matrix": {"name": "${names}"}, "cmd": "echo ${item.name} > out_${item.name}.txt",
        "outs": ["out_${item.name}.txt"]}}}))
    (tmp_path / "params.yaml").write_text("names: [a, b]\n")
    (tmp_path / "recordings.txt").write_text("raw\n")
    sh(tmp_path, DVC, "add", "-q", "recordings.txt")  # a .dvc file's stage (as the recordings' import): no lock entry
    sh(tmp_path, DVC, "repro", "-q")
    (tmp_path / "params.yaml").write_text("names: [b]\n")  # item a leaves the matrix; its lock entry stays
    assert set(yaml.safe_load((tmp_path / "dvc.lock").read_text())["stages"]) == {"make@a", "make@b"}

    assert cli_main(["prune-lock", "--repo", str(tmp_path)]) == 0
    assert capsys.readouterr().out.strip() == "dvc.lock: 1 entries of stages dvc.yaml no longer defines removed"
    assert set(yaml.safe_load((tmp_path / "dvc.lock").read_text())["stages"]) == {"make@b"}
    assert "up to date" in sh(tmp_path, DVC, "status")  # what stays is still DVC's lock, and current
    assert cli_main(["prune-lock", "--repo", str(tmp_path)]) == 0  # nothing left to remove: unchanged
    assert capsys.readouterr().out.strip().startswith("dvc.lock: 0 entries")
