"""The table1_paper study's work, importable by the processes that run it (studies/tasks.py)."""

from __future__ import annotations

import json
import time

# What the tasks import as they run: a pool's server imports it once for all its workers (studies/tasks.py)
PRELOAD = ("torch", "elastic_context.data.sim_graphs", "elastic_context.training.sim")


def train(task: dict) -> dict:
    variant, seed, budgets, params, episodes, threads = (task[k] for k in ("variant", "seed", "budgets", "params",
                                                                           "episodes", "threads"))
    import torch

    from elastic_context.config import load_params
    from elastic_context.data.sim_graphs import load_textiles
    from elastic_context.training.sim import evaluate, fit

    cfg = load_params(params).train_sim.model_copy(update={"epochs": max(budgets)})
    torch.set_num_threads(threads)
    started = time.perf_counter()

    def report(epoch: int, metrics: dict, _ended_ms: int) -> None:
        if (epoch + 1) % 50 == 0:
            done = epoch + 1
            elapsed = time.perf_counter() - started
            print(f"  {variant} seed {seed}: epoch {done}/{cfg.epochs}, {elapsed / 60:.1f} min, "
                  f"ETA {elapsed / done * (cfg.epochs - done) / 60:.1f} min", flush=True)

    fitted = fit(load_textiles(episodes), cfg, variant, seed, milestones=tuple(budgets), on_epoch=report)
    by_budget = {}
    for budget in budgets:
        best_epoch, state = fitted.best.at_milestone[budget]
        fitted.module.load_state_dict(state)
        result = evaluate(fitted, variant, seed)
        by_budget[str(budget)] = {"best_epoch": best_epoch, "force_mse": {f"{k:g}": v for k, v in result.force_mse.items()},
                                  "graph_mse": {f"{k:g}": v for k, v in result.graph_mse.items()}}
    return {"variant": variant, "seed": seed, "threads": threads, "wall_s": time.perf_counter() - started,
            "by_budget": by_budget, "val_rollout_force_mse": [row.get("val/rollout_force_mse") for row in fitted.best.history]}


def key(row: dict) -> str:
    """A run's key, the same for its task and its row: variant, seed and the budgets it kept weights at."""
    budgets = sorted(map(int, row["by_budget"])) if "by_budget" in row else sorted(row["budgets"])
    return json.dumps([row["variant"], row["seed"], budgets])
