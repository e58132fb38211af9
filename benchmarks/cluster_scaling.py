"""simulate's textiles on a Dask cluster against the local process pool, side by side in one run.

    python benchmarks/cluster_scaling.py [--profile tiny] [--textiles 4] [--rounds 1]

The same textiles (the first `--textiles` k values of the profile) are simulated, each time into an
empty directory, by: the local process pool with 2 workers (what `dvc repro` uses by default);
a Dask cluster of 1 worker; a Dask cluster of 2 workers (`distributed.LocalCluster`, worker
processes of 1 thread, the README's `--nthreads 1`). Rounds run the three in turn, so a slow
spell of the machine hits all of them. Prints each wall time, the 2-over-1-worker speedup, Dask's
overhead over the process pool at 2 workers (total and per textile), and, as its last line, JSON.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import tempfile
import time
from pathlib import Path

from elastic_context.cluster import compute
from elastic_context.config import profile_params
from elastic_context.sim.dataset import episode_config, simulate_all


def timed_simulate(ks, cfg, workers: int, address: str | None) -> float:
    if address:
        os.environ[compute.SCHEDULER_ENV] = address
    else:
        os.environ.pop(compute.SCHEDULER_ENV, None)
    with tempfile.TemporaryDirectory() as scratch:
        started = time.perf_counter()
        run = simulate_all(ks, cfg, Path(scratch) / "episodes", workers)
        elapsed = time.perf_counter() - started
    if run.failures:
        raise SystemExit(f"a textile failed: {run.failures}")
    return elapsed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--profile", default="tiny")
    parser.add_argument("--textiles", type=int, default=4)
    parser.add_argument("--rounds", type=int, default=1)
    args = parser.parse_args()
    from distributed import LocalCluster

    _, params = profile_params(args.profile)
    ks = [float(k) for k in params.simulate.k_values()][: args.textiles]
    cfg = episode_config(params.simulate)
    times: dict[str, list[float]] = {"pool_2": [], "dask_1": [], "dask_2": []}
    clusters = {name: LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None)
                for name, n in (("dask_1", 1), ("dask_2", 2))}
    try:
        for _ in range(args.rounds):
            times["pool_2"].append(timed_simulate(ks, cfg, 2, None))
            for name, cluster in clusters.items():
                times[name].append(timed_simulate(ks, cfg, 2, cluster.scheduler_address))
    finally:
        for cluster in clusters.values():
            cluster.close()
    wall = {name: statistics.median(values) for name, values in times.items()}
    speedup = wall["dask_1"] / wall["dask_2"]
    overhead = wall["dask_2"] / wall["pool_2"] - 1
    per_textile = (wall["dask_2"] - wall["pool_2"]) / len(ks) * 2  # 2 workers: each ran half the textiles
    print(f"{len(ks)} textiles of profile {args.profile!r}, {args.rounds} round(s), {os.cpu_count()} cores, "
          f"{platform.processor() or platform.machine()}")
    for name, value in wall.items():
        print(f"  {name:7s} {value:8.1f} s")
    print(f"Dask 2 workers over 1: {speedup:.2f}×; Dask over the process pool at 2 workers: {overhead:+.1%} "
          f"({per_textile:+.2f} s per textile)")
    print(json.dumps({"profile": args.profile, "textiles": len(ks), "rounds": args.rounds, "wall_s": wall,
                      "speedup_2_over_1": speedup, "overhead_over_pool": overhead,
                      "overhead_per_textile_s": per_textile}))


if __name__ == "__main__":
    main()
