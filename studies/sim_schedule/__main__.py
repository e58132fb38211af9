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
import json
import multiprocessing
import os
import platform
from pathlib import Path

import numpy as np
import torch

from elastic_context.config import load_params
from elastic_context.data.sim_graphs import load_textiles
from elastic_context.io import atomic_path, write_json_atomic
from elastic_context.training.sim import evaluate, fit

PLATEAU_TOLERANCE = 0.05


def plateau_epoch(val_loss: list[float], tolerance: float = PLATEAU_TOLERANCE) -> int:
    """First epoch (1-based count) whose best-so-far validation loss is within `tolerance` of the best."""
    best_so_far = np.minimum.accumulate(np.asarray(val_loss))
    return int(np.argmax(best_so_far <= (1 + tolerance) * best_so_far[-1])) + 1


def milestones_up_to(epochs: int) -> tuple[int, ...]:
    marks, mark = [], 25
    while mark < epochs:
        marks.append(mark)
        mark *= 2
    return tuple(marks + [epochs])


def measure(job: tuple[str, int, int, str, str]) -> dict:
    variant, seed, epochs, params_path, episodes = job
    torch.set_num_threads(1)
    cfg = load_params(Path(params_path)).train_sim.model_copy(update={"epochs": epochs})
    milestones = milestones_up_to(epochs)
    fitted = fit(load_textiles(episodes), cfg, variant, seed, milestones)
    schedule = {}
    for mark in milestones:
        best_epoch, state = fitted.best.at_milestone[mark]
        fitted.module.load_state_dict(state)
        result = evaluate(fitted, variant, seed)
        schedule[str(mark)] = {"best_epoch": best_epoch + 1, **result.aggregate()}
    val_loss = [row["val/loss"] for row in fitted.best.history]
    return {"variant": variant, "seed": seed, "test_ks": fitted.test_ks, "plateau_epoch": plateau_epoch(val_loss),
            "val_loss": val_loss, "train_loss": [row["train/loss"] for row in fitted.best.history],
            "by_schedule": schedule}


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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--epochs", type=int, default=400)
    parser.add_argument("--variants", nargs="+", default=["baseline", "oracle", "ec1"])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--params", default="params.yaml")
    parser.add_argument("--episodes", default="data/sim/episodes")
    parser.add_argument("--out", type=Path, default=Path(__file__).resolve().parent)
    args = parser.parse_args()

    jobs = [(variant, args.seed, args.epochs, args.params, args.episodes) for variant in args.variants]
    with multiprocessing.get_context("spawn").Pool(min(args.workers, len(jobs))) as pool:
        runs = pool.map(measure, jobs)

    print(f"{'variant':<10}{'flattens at':>12}" + "".join(f"{'F MSE @' + m:>13}" for m in runs[0]["by_schedule"]))
    for run in runs:
        print(f"{run['variant']:<10}{run['plateau_epoch']:>12}"
              + "".join(f"{row['force_mse_mean']:>13.3f}" for row in run["by_schedule"].values()))
    summary = {"epochs": args.epochs, "seed": args.seed, "plateau_tolerance": PLATEAU_TOLERANCE,
               "machine": f"{platform.machine()}, {os.cpu_count()} cores, torch {torch.__version__}, 1 thread per run",
               "runs": [{k: v for k, v in run.items() if k not in ("val_loss", "train_loss")} for run in runs]}
    args.out.mkdir(parents=True, exist_ok=True)
    write_json_atomic(args.out / "sim_schedule.json", {**summary, "curves": {
        run["variant"]: {"val_loss": run["val_loss"], "train_loss": run["train_loss"]} for run in runs}})
    plot(args.out / "sim_schedule.png", runs)
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
