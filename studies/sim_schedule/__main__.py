"""Where does the EC-GNN's validation loss flatten, and what does a shorter schedule cost?

    python -m studies.sim_schedule [--epochs 400] [--variants baseline oracle ec1] [--seed 0]

Trains each variant once on the `simulate` stage's episodes (data/sim/episodes, so run
`dvc repro simulate` first) for `--epochs`, with the train_sim params otherwise. Along the way it
keeps the best-validation weights a run of 25, 50, 100, ... epochs would have kept, and rolls each
of them out on the test textiles. Reports per variant: the epoch where validation loss flattens
(the first epoch whose best-so-far is within 5 % of the whole run's best) and the rollout force
MSE [N²] per schedule length. Writes <out>/sim_schedule.json and <out>/sim_schedule.png; prints
a table and, as its last line, the JSON.
"""

from __future__ import annotations

import argparse
import importlib.metadata
import json
import os
import platform
from pathlib import Path

import numpy as np

from elastic_context.io import atomic_path, write_json_atomic
from studies.sim_schedule import work
from studies.sim_schedule.work import PLATEAU_TOLERANCE
from studies.tasks import main_guard, run_tasks

def plot(path: Path, runs: list[dict]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.5, 4))
    for run in runs:
        line, = ax.plot(np.arange(1, len(run["val_loss"]) + 1), run["val_loss"], label=f"{run['variant']} val")
        ax.plot(np.arange(1, len(run["train_loss"]) + 1), run["train_loss"], color=line.get_color(), alpha=0.4,
                linestyle=":", label=f"{run['variant']} train")
        ax.axvline(run["plateau_epoch"], color=line.get_color(), linestyle="--", linewidth=0.8)
    ax.set_yscale("log")
    ax.set_xlabel("epoch")
    ax.set_ylabel("loss (standardised units)")
    ax.set_title(f"EC-GNN loss per epoch (dashed: within {PLATEAU_TOLERANCE:.0%} of the best)")
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=120, format="png")
    plt.close(fig)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--epochs", type=int, default=400)
    parser.add_argument("--variants", nargs="+", default=["baseline", "oracle", "ec1"])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--params", default="params.yaml")
    parser.add_argument("--episodes", default="data/sim/episodes")
    parser.add_argument("--out", type=Path, default=Path(__file__).resolve().parent)
    args = parser.parse_args()

    tasks = [{"variant": variant, "seed": args.seed, "epochs": args.epochs, "params": args.params,
              "episodes": args.episodes} for variant in args.variants]
    runs = run_tasks(tasks, work.measure, None, args.workers, work.key,  # side by side in one run: no resume
                     preload=work.PRELOAD)

    print(f"{'variant':<10}{'flattens at':>12}" + "".join(f"{'F MSE @' + m:>13}" for m in runs[0]["by_schedule"]))
    for run in runs:
        print(f"{run['variant']:<10}{run['plateau_epoch']:>12}"
              + "".join(f"{row['force_mse_mean']:>13.3f}" for row in run["by_schedule"].values()))
    summary = {"epochs": args.epochs, "seed": args.seed, "plateau_tolerance": PLATEAU_TOLERANCE,
               "machine": f"{platform.machine()}, {os.cpu_count()} cores, torch {importlib.metadata.version('torch')}, "
                          "1 thread per run",
               "runs": [{k: v for k, v in run.items() if k not in ("val_loss", "train_loss")} for run in runs]}
    args.out.mkdir(parents=True, exist_ok=True)
    write_json_atomic(args.out / "sim_schedule.json", {**summary, "curves": {
        run["variant"]: {"val_loss": run["val_loss"], "train_loss": run["train_loss"]} for run in runs}})
    plot(args.out / "sim_schedule.png", runs)
    print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    raise SystemExit(main_guard("sim_schedule", main))
