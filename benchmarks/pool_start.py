"""What a local pool costs to start and run four tiny tasks: spawned workers against `compute.local_pool`.

    python benchmarks/pool_start.py [--rounds 3] [--out benchmarks/records/pool_start.json]

In a process that has imported what a train_real stage imports, a 2-worker pool runs two tasks at
once that only sleep a second (so that both workers start), so what is measured is the pool, from
its creation to its shutdown: each way in a fresh interpreter of its own, the ways alternating over `--rounds`. A
spawned pool's workers each import the stage's modules; `local_pool`'s are forked from one server
that imported them once. Each round gives the wall time and the CPU the whole machine spent meanwhile
(/proc/stat, so processes nobody waits for, such as a forkserver's workers, are counted too); the
claim is the ratio of the medians, spawned / local_pool. Prints a table and, as its last line, JSON.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

from elastic_context.tracking import machine

ROOT = Path(__file__).resolve().parents[1]
STAGE_MODULES = ("elastic_context.training.stage_runs", "elastic_context.training.real")

ONE_POOL = f"""
import json, multiprocessing, os, sys, time
from concurrent.futures import ProcessPoolExecutor
from elastic_context.cluster import compute
import {", ".join(STAGE_MODULES)}

def machine_cpu_s():
    with open("/proc/stat") as stat:  # CPU seconds the whole machine has spent, idle and I/O wait aside
        ticks = [int(value) for value in stat.readline().split()[1:8]]
    return (sum(ticks) - ticks[3] - ticks[4]) / os.sysconf("SC_CLK_TCK")

if __name__ == "__main__":
    way = sys.argv[1]
    cpu, started = machine_cpu_s(), time.perf_counter()
    pool = (ProcessPoolExecutor(2, mp_context=multiprocessing.get_context("spawn")) if way == "spawn"
            else compute.local_pool(2, {STAGE_MODULES!r}))
    with pool:  # two tasks at once, so that both workers start; then each worker's pid
        for future in [pool.submit(time.sleep, 1.0) for _ in range(2)]:
            future.result()
        assert len({{pool.submit(os.getpid).result() for _ in range(8)}}) == 2
    print(json.dumps([time.perf_counter() - started, machine_cpu_s() - cpu]))
"""


def one_round(way: str, script: Path) -> tuple[float, float]:
    """(wall s, machine CPU s) of the pool alone, in a fresh interpreter that has imported the stage's modules."""
    done = subprocess.run([sys.executable, str(script), way], check=True, cwd=ROOT, capture_output=True, text=True)
    wall, cpu = json.loads(done.stdout.strip().splitlines()[-1])
    return wall, cpu


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--out", type=Path, default=None, help="also write the JSON here")
    args = parser.parse_args(argv)
    rounds: dict[str, list[tuple[float, float]]] = {"spawn": [], "local_pool": []}
    with tempfile.TemporaryDirectory() as scratch:
        script = Path(scratch) / "one_pool.py"
        script.write_text(ONE_POOL)
        for _ in range(args.rounds):
            for way in rounds:
                rounds[way].append(one_round(way, script))
    print("| way | wall s (each round) | machine CPU s (each round) |\n|---|---|---|")
    for way, values in rounds.items():
        print(f"| {way} | {' '.join(f'{w:.2f}' for w, _ in values)} | {' '.join(f'{c:.2f}' for _, c in values)} |")
    median = {way: [statistics.median(v[i] for v in values) for i in (0, 1)] for way, values in rounds.items()}
    result = {"machine": machine.cpu_description(), "cores": os.cpu_count(), "rounds": rounds,
              "wall_ratio": median["spawn"][0] / median["local_pool"][0],
              "cpu_ratio": median["spawn"][1] / median["local_pool"][1]}
    print(f"spawned / local_pool: wall {result['wall_ratio']:.2f}×, CPU {result['cpu_ratio']:.2f}×")
    line = json.dumps(result)
    if args.out is not None:
        args.out.write_text(line + "\n")
    print(line)
    return 0


if __name__ == "__main__":
    sys.exit(main())
