"""Where a `make repro` spends its time: training, per-run overhead, and the rest, from the MLflow store.

    python benchmarks/pipeline_breakdown.py [--store sqlite:///mlflow.db] [--since EPOCH_S] [--until EPOCH_S]

Each training run's MLflow record spans its training and evaluation (tracking.LiveRun), and DVC
starts a matrix's items one after another. So, per matrix (experiment), over the current runs
(`superseded = false`) that started within [--since, --until]:
- *training*: the sum of the runs' end − start;
- *between runs*: the gaps in which no run was training, from the end of the runs started so far
  to the next run's start (for runs one after another: one's end to the next one's start); they
  hold what an item does besides training (process start, imports, DVC's bookkeeping, reading
  data, rollouts and plots after training, logging) where that delays the next training; the
  median gap is the overhead per run;
- *span*: first start to last end.
With --since and --until (e.g. `date +%s` before and after `make repro`), the rest of the wall
time (simulate, load_real, report, install) is printed as *outside the matrices*.

MLflow's times are those of training. What DVC's items cost from start to end, training ahead
included, comes from their outputs: with --metrics metrics/, each matrix's per-run metrics files
are ordered by modification time, and the time from one to the next is an item's wall time
(*item wall*, median over the items after the first of each matrix).
"""

from __future__ import annotations

import argparse
import statistics
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

from elastic_context import tracking  # noqa: E402

EXPERIMENTS = {name: stage for stage, name in tracking.STAGE_EXPERIMENTS.items()}


def matrix_times(runs: list[tuple[int, int]]) -> dict:
    """{runs, training_s, between_s, median_gap_s, span_s} of (start_ms, end_ms) runs.

    Runs may overlap (trained ahead in several processes). A gap is the time no run was training
    between one run's start and the end of every run that started before it (clipped at 0): for
    runs one after another, the time from one's end to the next one's start."""
    runs = sorted(runs)
    gaps, latest_end = [], runs[0][1] if runs else 0
    for start, end in runs[1:]:
        gaps.append(max(0, start - latest_end) / 1000)
        latest_end = max(latest_end, end)
    return {"runs": len(runs), "training_s": sum(end - start for start, end in runs) / 1000,
            "between_s": sum(gaps), "median_gap_s": statistics.median(gaps) if gaps else 0.0,
            "span_s": (max(end for _, end in runs) - runs[0][0]) / 1000 if runs else 0.0}


def item_walls(files: list[Path]) -> list[float]:
    """Seconds between consecutive modification times of `files`: each item's wall time after the first."""
    times = sorted(f.stat().st_mtime for f in files)
    return [b - a for a, b in zip(times, times[1:])]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--store", default=f"sqlite:///{Path.cwd() / 'mlflow.db'}")
    parser.add_argument("--since", type=float, default=0.0, help="epoch seconds: runs that started before are left out")
    parser.add_argument("--until", type=float, default=None, help="epoch seconds: the end of the timed command")
    parser.add_argument("--metrics", type=Path, default=None, help="the per-run metrics folder (metrics/): item walls")
    args = parser.parse_args()
    from mlflow.tracking import MlflowClient

    client = MlflowClient(tracking_uri=args.store)
    print("| matrix | runs | training, sum [s] | between runs, sum [s] | median gap per run [s] | span [s] |")
    print("|---|---:|---:|---:|---:|---:|")
    spans = 0.0
    for name, stage in EXPERIMENTS.items():
        experiment = client.get_experiment_by_name(name)
        if experiment is None:
            continue
        found = client.search_runs([experiment.experiment_id], filter_string="tags.superseded = 'false'",
                                   max_results=50_000)
        runs = [(r.info.start_time, r.info.end_time) for r in found
                if r.info.end_time and r.info.start_time >= args.since * 1000
                and (args.until is None or r.info.end_time <= args.until * 1000)]
        if not runs:
            continue
        times = matrix_times(runs)
        spans += times["span_s"]
        print(f"| {stage} | {times['runs']} | {times['training_s']:.0f} | {times['between_s']:.0f} | "
              f"{times['median_gap_s']:.1f} | {times['span_s']:.0f} |")
    if args.metrics is not None:
        print("\n| matrix | items | item wall, median [s] | item wall after the first, sum [s] |")
        print("|---|---:|---:|---:|")
        for stage in EXPERIMENTS.values():
            files = [f for f in (args.metrics / stage).rglob("*.json") if f.stat().st_mtime >= args.since]
            walls = item_walls(files)
            if walls:
                print(f"| {stage} | {len(files)} | {statistics.median(walls):.1f} | {sum(walls):.0f} |")
    if args.until is not None and args.since:
        wall = args.until - args.since
        print(f"\nwall {wall:.0f} s; outside the matrices (simulate, load_real, report, install, and the "
              f"first item's start of each matrix) {wall - spans:.0f} s")


if __name__ == "__main__":
    main()
