"""benchmarks/pipeline_breakdown.py: training, the gaps between runs, and the span, by hand."""

import importlib.util
from pathlib import Path

SPEC = importlib.util.spec_from_file_location(
    "pipeline_breakdown", Path(__file__).resolve().parents[1] / "benchmarks" / "pipeline_breakdown.py")
breakdown = importlib.util.module_from_spec(SPEC)
SPEC.loader.exec_module(breakdown)


def test_training_gaps_and_span_of_runs_given_out_of_order():
    runs = [(10_000, 13_000), (0, 2_000), (4_000, 5_000)]  # ms: trained 2 s, 1 s, 3 s; gaps 2 s and 5 s
    assert breakdown.matrix_times(runs) == {"runs": 3, "training_s": 6.0, "between_s": 7.0, "median_gap_s": 3.5,
                                            "span_s": 13.0}
    assert breakdown.matrix_times([(0, 1_500)])["median_gap_s"] == 0.0  # one run: no gap


def test_overlapping_runs_leave_a_gap_only_where_no_run_was_training():
    # two processes: runs [0, 4] and [1, 2] overlap, [5, 6] starts 1 s after the latest end (4 s)
    runs = [(0, 4_000), (1_000, 2_000), (5_000, 6_000)]
    times = breakdown.matrix_times(runs)
    assert times["between_s"] == 1.0 and times["median_gap_s"] == 0.5 and times["span_s"] == 6.0
    assert times["training_s"] == 6.0


def test_item_walls_are_the_times_between_consecutive_outputs(tmp_path):
    import os

    files = []
    for name, mtime in (("b.json", 110.0), ("a.json", 100.0), ("c.json", 113.5)):
        files.append(tmp_path / name)
        files[-1].write_text("{}")
        os.utime(files[-1], (mtime, mtime))
    assert breakdown.item_walls(files) == [10.0, 3.5]
