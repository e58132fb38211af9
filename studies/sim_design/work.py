"""The sim_design study's work, importable by the processes that run it (studies/tasks.py)."""

from __future__ import annotations

import functools
import json
import time

# What the tasks import as they run: a pool's server imports it once for all its workers (studies/tasks.py),
# and the study's own process, which only hands out tasks, never does
PRELOAD = ("elastic_context.data.sim_graphs", "elastic_context.training.sim", "studies.sim_design.lever_module")
LEVER_DEFAULTS = {"noise_gamma": 1.0, "pushforward": 1, "unroll": 1}


def run(task: dict) -> dict:
    variant, seed, overrides, levers = task["variant"], task["seed"], task["overrides"], task["levers"]
    episodes, params = task["episodes"], task["params"]
    from unittest import mock

    import torch

    from elastic_context.config import load_params
    from elastic_context.data.sim_graphs import load_textiles
    from elastic_context.training import sim as training_sim
    from studies.sim_design.lever_module import LeverModule

    torch.set_num_threads(1)
    cfg = load_params(params).train_sim.model_copy(update=overrides)
    textiles = load_textiles(episodes)
    module = functools.partial(LeverModule, steps_per_textile=textiles[0].actions.shape[0],
                               **{**LEVER_DEFAULTS, **levers})
    started = time.perf_counter()
    with mock.patch.object(training_sim, "SimForceModule", module):
        fitted = training_sim.fit(textiles, cfg, variant, seed)
    result = training_sim.evaluate(fitted, variant, seed)
    setting = {**overrides, **{f"lever.{k}": v for k, v in levers.items()}}
    return {"variant": variant, "seed": seed, "set": setting, "wall_s": time.perf_counter() - started,
            "best_epoch": result.best_epoch, "force_mse": {f"{k:g}": v for k, v in result.force_mse.items()},
            "graph_mse": {f"{k:g}": v for k, v in result.graph_mse.items()},
            "val_rollout_force_mse": [row.get("val/rollout_force_mse") for row in fitted.best.history]}


def key(row: dict) -> str:
    """A run's key, the same for its task and its row: variant, seed and the setting."""
    return json.dumps([row["variant"], row["seed"], json.dumps(row["set"], sort_keys=True)])
