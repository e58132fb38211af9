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
