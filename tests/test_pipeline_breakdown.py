"""benchmarks/pipeline_breakdown.py: stage windows from DVC's stamped lines, and training as the union of run spans."""

import importlib.util
from pathlib import Path

SPEC = importlib.util.spec_from_file_location(
    "pipeline_breakdown", Path(__file__).resolve().parents[1] / "benchmarks" / "pipeline_breakdown.py")
breakdown = importlib.util.module_from_spec(SPEC)
SPEC.loader.exec_module(breakdown)


def test_each_stage_runs_from_its_line_to_the_next_and_install_comes_first():
    stamped = [(1.0, "pip …\n"), (5.0, "Running stage 'simulate':\n"), (9.0, "> PYTHONPATH=src …\n"),
               (20.0, "Running stage 'train_sim':\n"), (30.0, "Updating lock file 'dvc.lock'\n")]
    assert breakdown.stage_windows(stamped, 0.0, 32.0) == [("install + recordings", 0.0, 5.0), ("simulate", 5.0, 20.0),
                                                            ("train_sim", 20.0, 32.0)]
    assert breakdown.stage_windows([], 0.0, 3.0) == [("install + recordings", 0.0, 3.0)]


def test_training_is_the_union_of_overlapping_spans_clipped_to_the_window():
    spans = [(0.0, 4.0), (1.0, 2.0), (5.0, 6.0), (9.0, 12.0)]  # two processes: [0, 4] and [1, 2] overlap
    assert breakdown.union_within(spans, 0.0, 10.0) == 4.0 + 1.0 + 1.0
    assert breakdown.union_within(spans, 3.0, 5.5) == 1.0 + 0.5
    assert breakdown.union_within(spans, 6.0, 9.0) == 0.0


def test_a_finished_runs_stages_end_at_their_newest_output_and_a_matrix_counts_as_one(tmp_path):
    import os

    import yaml

    def touch(name: str, mtime: float) -> None:
        path = tmp_path / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text("x")
        os.utime(path, (mtime, mtime))

    touch(".venv/.installed-abc", 100.0)
    for name, mtime in (("episodes/k20.h5", 150.0), ("episodes/k25.h5", 400.0), ("m/a.json", 420.0),
                        ("m/b.json", 460.0), ("report.md", 470.0)):
        touch(name, mtime)
    stages = {"simulate": {"outs": [{"path": "episodes"}]}, "train@a": {"outs": [{"path": "m/a.json"}]},
              "train@b": {"outs": [{"path": "m/b.json"}]}, "report": {"outs": [{"path": "report.md"}]}}
    (tmp_path / "dvc.lock").write_text(yaml.safe_dump({"schema": "2.0", "stages": stages}))
    assert breakdown.windows_from_outputs(tmp_path, 0.0) == [
        ("install + recordings", 0.0, 100.0), ("simulate", 100.0, 400.0), ("train", 400.0, 460.0), ("report", 460.0, 470.0)]
