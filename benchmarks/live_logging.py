"""Training throughput with live MLflow logging against the same run untracked, side by side.

    python benchmarks/live_logging.py [--stage real|sim] [--rounds 5] [--params params.yaml]

One default-profile run (train_real: stitch, ec_curve, n_EC 5, seed 0 on data/real/dataset.h5;
train_sim: ec1 seed 0 on data/sim/episodes) is trained `--rounds` times each way, alternating, in
this process at the stage's thread count, through `stage_runs.run_pinned` as the stages call it:
- *live*: with a `mlflow_runs.RunSpec`, into a fresh SQLite store in a scratch directory: the run is
  opened when training starts, its newest epoch is written once a second and the others when it
  ends (`mlflow_runs.LiveRun`);
- *untracked*: without one (no MLflow at all).
Per round it times the training itself (the task, `train_and_evaluate`) and the whole call, so the
fixed cost of opening and closing the run shows apart from the throughput. The claim is the ratio
of training times, live / untracked: the geometric mean over the rounds with a 95 % t-interval
(paired per round, on log ratios, ddof = 1). The results are checked equal both ways. Prints a
table and, as its last line, JSON.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import tempfile
import time
from functools import partial
from pathlib import Path

import torch
from scipy import stats

from elastic_context.tracking import mlflow_runs
from elastic_context.config import load_params
from elastic_context.training.stage_runs import run_pinned


def real_run(params):
    from elastic_context.data.real_dataset import read_dataset
    from elastic_context.stages import train_real
    from elastic_context.training.real import train_and_evaluate

    cfg = params.train_real
    textiles, meta = read_dataset(Path("data/real/dataset.h5"))
    item = {"split": "stitch", "model": "ec_curve", "n_ec": 5, "seed": 0}
    task = partial(train_and_evaluate, sigma_max=float(meta["sigma_max"]), cfg=cfg)
    spec_for = lambda target: train_real.run_spec(item, cfg, meta["sigma_max"], target)  # noqa: E731
    return task, textiles, item, cfg.threads, spec_for, lambda result: result.per_textile


def sim_run(params):
    from elastic_context.data.sim_graphs import load_textiles
    from elastic_context.stages import train_sim
    from elastic_context.training.sim import train_and_evaluate

    cfg = params.train_sim
    textiles = load_textiles(Path("data/sim/episodes"))
    item = {"variant": "ec1", "seed": 0}
    spec_for = lambda target: train_sim.run_spec(item, cfg, target)  # noqa: E731
    return (partial(train_and_evaluate, cfg=cfg), textiles, item, cfg.threads, spec_for,
            lambda result: result.force_mse)


def timed(task):
    """`task`, recording how long each call of it took."""
    spans = []

    def call(*args, **kwargs):
        started = time.perf_counter()
        result = task(*args, **kwargs)
        spans.append(time.perf_counter() - started)
        return result

    return call, spans


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--stage", choices=("real", "sim"), default="real")
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--params", type=Path, default=Path("params.yaml"))
    args = parser.parse_args()
    params = load_params(args.params)
    task, data, item, threads, spec_for, scores = (real_run if args.stage == "real" else sim_run)(params)

    rows = {"live": [], "untracked": []}
    results = {}
    with tempfile.TemporaryDirectory() as scratch:
        client, experiment_id = mlflow_runs.open_experiment("live-logging-benchmark", f"sqlite:///{scratch}/mlflow.db")
        datasets = {"data/sim/episodes": mlflow_runs.dvc_out_hash("data/sim/episodes")} if args.stage == "sim" else {}
        target = mlflow_runs.RunTarget(f"sqlite:///{scratch}/mlflow.db", experiment_id, {}, datasets)
        run_pinned(threads, task, data, item)  # warm-up: imports, kernels, caches
        live_run = None
        for round_ in range(args.rounds):
            for mode in ("live", "untracked") if round_ % 2 == 0 else ("untracked", "live"):
                call, spans = timed(task)
                started = time.perf_counter()
                outcome = run_pinned(threads, call, data, item, spec_for(target) if mode == "live" else None)
                rows[mode].append((spans[0], time.perf_counter() - started))
                results[mode] = scores(outcome.result)
                live_run = outcome.run_id or live_run
                print(f"round {round_ + 1}/{args.rounds} {mode:>9}: training {spans[0]:.3f} s, whole call "
                      f"{rows[mode][-1][1]:.3f} s", flush=True)
        epochs = len(client.get_metric_history(live_run, "train/loss"))
    assert results["live"] == results["untracked"], "live logging changed the result"

    logs = [math.log(live[0] / plain[0]) for live, plain in zip(rows["live"], rows["untracked"])]
    mean = statistics.fmean(logs)
    half = stats.t.ppf(0.975, len(logs) - 1) * statistics.stdev(logs) / math.sqrt(len(logs)) if len(logs) > 1 else math.nan
    ratio, low, high = math.exp(mean), math.exp(mean - half), math.exp(mean + half)
    median = {mode: (statistics.median(t for t, _ in r), statistics.median(w - t for t, w in r)) for mode, r in rows.items()}
    print(f"\n| {args.stage} run, {args.rounds} rounds | training, median [s] | opening and closing the run, median [s] |")
    print("|---|---:|---:|")
    for mode in ("untracked", "live"):
        print(f"| {mode} | {median[mode][0]:.3f} | {median[mode][1]:.3f} |")
    print(f"\ntraining time live / untracked: {ratio:.4f} (95 % CI {low:.4f}–{high:.4f}); epochs logged live: {epochs}")
    print(json.dumps({"stage": args.stage, "rounds": args.rounds, "threads": threads, "torch_threads": torch.get_num_threads(),
                      "ratio": ratio, "ci95": [low, high], "median_training_s": {m: v[0] for m, v in median.items()},
                      "median_fixed_s": {m: v[1] for m, v in median.items()}, "epochs_logged": epochs}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
