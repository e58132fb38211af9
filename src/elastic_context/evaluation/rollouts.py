"""The simulated textiles' pulls and limits: each seed's saved EC-GNN rolled out on the textiles its
run never trained on (the splits training used), forecasts against the simulated force."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from elastic_context.data.sim_graphs import split_textiles
from elastic_context.evaluation.pulling import Pull
from elastic_context.training.sim import load_model, rollout_many


def sim_pulls(textiles, models_dir, variant: str, seeds, folds: int, val_textiles: int, a_max_m: float
              ) -> tuple[list[Pull], list[Pull]]:
    """(validation, test) pulls of one variant: each seed's saved model rolled out on its validation
    and on its test textiles (the splits training used), forecasts against the simulated force."""
    by_k = {t.k: t for t in textiles}
    steps = textiles[0].actions.shape[0]
    actions = np.arange(1, steps + 1) * a_max_m / steps  # the gripper's displacement after each action
    validation, test = [], []
    for seed in seeds:
        module, _ = load_model(Path(models_dir) / variant / f"{seed}.pt")
        _, val_ks, test_ks = split_textiles(sorted(by_k), seed, folds, val_textiles)
        ks = list(val_ks) + list(test_ks)
        _, forces = rollout_many(module, [by_k[k] for k in ks], variant)
        for k, forecast in zip(ks, forces):
            pull = Pull(seed, f"k{k:g}", actions, forecast, by_k[k].force[1:])
            (validation if k in val_ks else test).append(pull)
    return validation, test


def sim_limits(textiles, seeds, folds: int, val_textiles: int, percentiles, fixed_n) -> dict[str, dict[int, float]]:
    """Limits per seed: percentiles of the force at the end of the pull over that seed's training
    textiles, and fixed values [N]."""
    by_k = {t.k: t for t in textiles}
    limits = {}
    for q in percentiles:
        limits[f"p{q:g} of training F(a_max)"] = {
            seed: float(np.percentile([by_k[k].force[-1] for k in split_textiles(sorted(by_k), seed, folds, val_textiles)[0]], q))
            for seed in seeds}
    for value in fixed_n:
        limits[f"{value:g} N"] = dict.fromkeys(seeds, float(value))
    return limits
