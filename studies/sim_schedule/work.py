"""The sim_schedule study's work, importable by the processes that run it (studies/tasks.py)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from elastic_context.config import load_params

PLATEAU_TOLERANCE = 0.05
# What the tasks import as they run: a pool's server imports it once for all its workers (studies/tasks.py),
# and the study's own process, which only hands out tasks, never does
PRELOAD = ("torch", "elastic_context.data.sim_graphs", "elastic_context.training.sim")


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


def measure(task: dict) -> dict:
    import torch

    from elastic_context.data.sim_graphs import load_textiles
    from elastic_context.training.sim import evaluate, fit

    variant, seed, epochs, params_path, episodes = (task[k] for k in ("variant", "seed", "epochs", "params", "episodes"))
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


def key(row: dict) -> str:
    return json.dumps([row["variant"], row["seed"]])
