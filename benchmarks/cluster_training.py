"""train_real's runs trained one after another here against all at once on 2 Dask workers, side by side.

    python benchmarks/cluster_training.py [--profile default] [--runs 12] [--rounds 1]

The first `--runs` of the profile's train_real runs (split × model × n_ec × seed, the params' order)
are trained (a) one after another in this process, and (b) submitted together to a
`distributed.LocalCluster` of 2 single-thread worker processes, as the stage does with a cluster
(training/stage_runs.py). Both pin each run to 1 torch thread, as the stage does. Only the training
is timed: not writing outputs or MLflow logging, which stay on the machine running `dvc repro`
either way.
Checks that every run's scores are bit-identical between the two, prints the wall times, the
speedup and, as its last line, JSON.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time
from functools import partial
from pathlib import Path

from elastic_context.config import profile_params
from elastic_context.data.real_dataset import read_dataset
from elastic_context.training.stage_runs import StageRuns, from_worker, run_on_worker, run_pinned
from elastic_context.training.real import train_and_evaluate
from elastic_context.stages.train_real import AXES


def scores(outcome) -> dict:
    result = outcome.result
    return {"per_textile": result.per_textile, "train_loss": result.train_loss}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--profile", default="default")
    parser.add_argument("--runs", type=int, default=12)
    parser.add_argument("--rounds", type=int, default=1)
    parser.add_argument("--dataset", type=Path, default=Path("data/real/dataset.h5"))
    args = parser.parse_args()
    from distributed import LocalCluster

    _, params = profile_params(args.profile)
    cfg = params.train_real
    textiles, meta = read_dataset(args.dataset)
    items = StageRuns.of("train_real", params, AXES, args.dataset).items
    items = items[: args.runs]
    task = partial(train_and_evaluate, sigma_max=float(meta["sigma_max"]), cfg=cfg)
    times: dict[str, list[float]] = {"sequential": [], "dask_2": []}
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster, \
            cluster.get_client() as client:
        shared = client.scatter([textiles], broadcast=True)[0]
        for _ in range(args.rounds):
            started = time.perf_counter()
            here = [run_pinned(1, task, textiles, item) for item in items]
            times["sequential"].append(time.perf_counter() - started)
            started = time.perf_counter()
            futures = [client.submit(run_on_worker, 1, task, shared, item, pure=False) for item in items]
            there = [from_worker(outcome) for outcome in client.gather(futures)]
            times["dask_2"].append(time.perf_counter() - started)
            mismatched = [item for item, a, b in zip(items, here, there) if scores(a) != scores(b)]
            if mismatched:
                raise SystemExit(f"runs differ between this process and the workers: {mismatched}")
    wall = {name: statistics.median(values) for name, values in times.items()}
    speedup = wall["sequential"] / wall["dask_2"]
    print(f"{len(items)} train_real runs of profile {args.profile!r}, {args.rounds} round(s), {os.cpu_count()} cores, "
          f"{platform.processor() or platform.machine()}; scores bit-identical")
    for name, value in wall.items():
        print(f"  {name:10s} {value:8.1f} s")
    print(f"2 Dask workers over one run at a time: {speedup:.2f}×")
    print(json.dumps({"profile": args.profile, "runs": len(items), "rounds": args.rounds, "wall_s": wall,
                      "speedup": speedup, "bit_identical": True}))


if __name__ == "__main__":
    main()
