"""Where a `make repro` spends its time, per stage: wall, training, and the rest.

    python benchmarks/pipeline_breakdown.py --repo CLONE [--out benchmarks/records/pipeline_breakdown.json]
    python benchmarks/pipeline_breakdown.py --outputs-of CLONE --started EPOCH_S   # a run already done

Runs `make repro` in CLONE (a fresh `git clone` beside `shared/`: its install is timed too), then
`make repro` again (the no-op rerun) and `dvc status`. While the first runs, each line DVC prints is
stamped as it arrives, so a stage's wall is the time from its `Running stage '<name>'` line to the
next stage's (or the end); what comes before the first stage is the install and the recordings'
import. *Training* is the union of the MLflow runs' spans (start → end, `mlflow_runs.LiveRun`) inside
the stage's window: time in which some model of the stage was training. The rest of a stage's
wall is process start, imports, reading data, writing outputs, plots, logging and DVC's own work.
Prints a Markdown table per stage and a summary, and writes them as JSON.

`--outputs-of` times a `make repro` that already ran in CLONE (one not started through this
script) from its files instead: install ends when the venv's install stamp was written, and each
stage (a DVC matrix's items taken together) ends at the newest modification time of the outputs
dvc.lock lists for it and starts where the stage before it ended. That needs the outputs to be
the run's own (a fresh clone) and the stages to have run one after another, as `dvc repro` runs them.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import time
from pathlib import Path

from elastic_context.tracking import mlflow_runs

STAGE_LINE = "Running stage '"


def stage_windows(stamped: list[tuple[float, str]], started: float, ended: float) -> list[tuple[str, float, float]]:
    """(name, start, end) of each stage from (time, line) pairs; `install + recordings` before the first."""
    starts = [(t, line.split(STAGE_LINE, 1)[1].split("'", 1)[0]) for t, line in stamped if STAGE_LINE in line]
    windows = [("install + recordings", started, starts[0][0] if starts else ended)]
    for (t, name), following in zip(starts, [*starts[1:], (ended, None)]):
        windows.append((name, t, following[0]))
    return windows


def windows_from_outputs(repo: Path, started: float) -> list[tuple[str, float, float]]:
    """(name, start, end) of install and of each stage of a finished run in `repo` (module docstring)."""
    import yaml

    stages = yaml.safe_load((repo / "dvc.lock").read_text())["stages"]
    ends: dict[str, float] = {}
    for name, stage in stages.items():
        paths = [repo / out["path"] for out in stage.get("outs", [])]
        times = [f.stat().st_mtime for p in paths for f in ([p] if p.is_file() else p.rglob("*")) if f.is_file()]
        if times:
            family = name.split("@")[0]
            ends[family] = max(ends.get(family, 0.0), max(times))
    installed = max(p.stat().st_mtime for p in (repo / ".venv").glob(".installed-*"))
    windows, previous = [("install + recordings", started, installed)], installed
    for name, end in sorted(ends.items(), key=lambda item: item[1]):
        windows.append((name, previous, end))
        previous = end
    return windows


def union_within(spans: list[tuple[float, float]], start: float, end: float) -> float:
    """Seconds of [start, end] covered by at least one of `spans` (each (start, end), seconds)."""
    clipped = sorted((max(a, start), min(b, end)) for a, b in spans if b > start and a < end)
    covered, reach = 0.0, start
    for a, b in clipped:
        if b > reach:
            covered += b - max(a, reach)
            reach = b
    return covered


def run_spans(store: str) -> list[tuple[float, float]]:
    from mlflow.tracking import MlflowClient

    client = MlflowClient(tracking_uri=store)
    spans = []
    for name in mlflow_runs.STAGE_EXPERIMENTS.values():
        experiment = client.get_experiment_by_name(name)
        if experiment is not None:
            spans += [(r.info.start_time / 1000, r.info.end_time / 1000)
                      for r in client.search_runs([experiment.experiment_id], max_results=50_000) if r.info.end_time]
    return spans


def machine() -> str:
    """Cores, CPU model and its widest vector extension (the GNN's numbers differ between AVX2 and AVX-512)."""
    try:
        info = Path("/proc/cpuinfo").read_text()
    except OSError:
        return f"{os.cpu_count()} cores, {platform.machine()}"
    model = next((line.split(":", 1)[1].strip() for line in info.splitlines() if line.startswith("model name")), "?")
    vector = "AVX-512" if " avx512f" in info else "AVX2" if " avx2" in info else "no AVX2"
    return f"{os.cpu_count()} cores, {model}, {vector}"


def timed_make_repro(repo: Path, log: Path) -> tuple[float, float, list[tuple[float, str]], int]:
    # unbuffered: DVC (Python) block-buffers its stdout into a pipe, and a line must arrive when it is printed
    env = {**os.environ, "MLFLOW_TRACKING_URI": f"sqlite:///{repo / 'mlflow.db'}", "PYTHONUNBUFFERED": "1"}
    stamped = []
    started = time.time()
    with open(log, "w") as out:
        process = subprocess.Popen(["make", "repro"], cwd=repo, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                   text=True, bufsize=1)
        for line in process.stdout:
            stamped.append((time.time(), line))
            out.write(f"{stamped[-1][0] - started:9.1f} {line}")
        code = process.wait()
    return started, time.time(), stamped, code


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    which = parser.add_mutually_exclusive_group(required=True)
    which.add_argument("--repo", type=Path, help="a fresh clone of the project, beside shared/: run and time make repro")
    which.add_argument("--outputs-of", type=Path, help="a fresh clone whose make repro already ran: time it from its files")
    parser.add_argument("--started", type=float, help="with --outputs-of: when its make repro started (epoch seconds)")
    parser.add_argument("--out", type=Path, default=None, help="the JSON summary (default: <repo>/pipeline_breakdown.json)")
    args = parser.parse_args()
    repo = (args.repo or args.outputs_of).resolve()
    env = {**os.environ, "MLFLOW_TRACKING_URI": f"sqlite:///{repo / 'mlflow.db'}"}
    if args.repo:
        started, ended, stamped, code = timed_make_repro(repo, repo / "make-repro.log")
        if code != 0:
            raise SystemExit(f"make repro failed ({code}): {repo / 'make-repro.log'}")
        windows = stage_windows(stamped, started, ended)
    else:
        if args.started is None:
            raise SystemExit("--outputs-of needs --started")
        windows = windows_from_outputs(repo, args.started)
        started, ended = args.started, windows[-1][2]
    spans = run_spans(f"sqlite:///{repo / 'mlflow.db'}")
    rows = [{"stage": name, "wall_s": end - start, "training_s": union_within(spans, start, end)}
            for name, start, end in windows]
    rerun_started = time.time()
    subprocess.run(["make", "repro"], cwd=repo, check=True, capture_output=True, env=env)
    rerun_s = time.time() - rerun_started
    status = subprocess.run([".venv/bin/dvc", "status"], cwd=repo, capture_output=True, text=True).stdout.strip()
    after = [row for row in rows if row["stage"] not in ("install + recordings", "simulate")]
    summary = {"machine": machine(),
               "commit": subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=repo, capture_output=True,
                                        text=True).stdout.strip(),
               "wall_s": ended - started, "after_simulate_s": sum(r["wall_s"] for r in after),
               "after_simulate_training_s": sum(r["training_s"] for r in after), "noop_rerun_s": rerun_s,
               "dvc_status": status, "stages": rows}
    print("| stage | wall [s] | training [s] | rest [s] |\n|---|---:|---:|---:|")
    for row in rows:
        print(f"| {row['stage']} | {row['wall_s']:.0f} | {row['training_s']:.0f} | {row['wall_s'] - row['training_s']:.0f} |")
    print(f"\n`make repro` {summary['wall_s']:.0f} s ({summary['wall_s'] / 60:.1f} min) on {summary['machine']}, commit "
          f"{summary['commit']}; after simulate {summary['after_simulate_s']:.0f} s, of which some model trains "
          f"{summary['after_simulate_training_s']:.0f} s; the no-op rerun {rerun_s:.1f} s; dvc status: {status}")
    out = args.out or repo / "pipeline_breakdown.json"
    out.write_text(json.dumps(summary, indent=2) + "\n")


if __name__ == "__main__":
    main()
