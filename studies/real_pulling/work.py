"""The real_pulling study's work, importable by the processes that run it (studies/tasks.py)."""

from __future__ import annotations

import json

import numpy as np

from elastic_context.config import load_params
from elastic_context.data.real_dataset import read_dataset
from elastic_context.evaluation import pulling

# What the tasks import as they run: a pool's server imports it once for all its workers (studies/tasks.py)
PRELOAD = ("torch", "elastic_context.training.real")
_STATE: dict = {}


def init(dataset: str, params: str) -> None:
    import torch

    torch.set_num_threads(1)
    textiles, meta = read_dataset(dataset)
    _STATE.update(textiles=textiles, sigma_max=float(meta["sigma_max"]), cfg=load_params(params).train_real)


def pull_row(pull: pulling.Pull) -> dict:
    return {"textile": pull.textile, "actions": pull.actions.tolist(), "forecast": pull.forecast.tolist(),
            "truth": pull.truth.tolist(), "reach": pull.reach}


def run(task: dict) -> dict:
    from elastic_context.training.real import train_and_evaluate

    cfg, textiles = _STATE["cfg"], _STATE["textiles"]
    result = train_and_evaluate(textiles, _STATE["sigma_max"], cfg, task["model"], task["n_ec"], task["seed"],
                                task["split"], calibration_folds=task["folds"], calibration_contexts=task["contexts"])
    test = pulling.real_pulls(result.forecaster.predict, textiles, result.test_textiles, task["seed"],
                              pulling.forecaster_range(result.forecaster))
    calibration = pulling.stored_calibration({"calibration_pulls": result.calibration}, task["seed"])
    return {**task, "train_textiles": result.train_textiles, "test_textiles": result.test_textiles,
            "test": [pull_row(p) for p in test], "calibration": [pull_row(p) for p in calibration]}


def key(task: dict) -> str:
    return json.dumps({k: task[k] for k in ("split", "model", "n_ec", "seed", "folds", "contexts")}, sort_keys=True)


def pulls_of(rows: list[dict], seed: int) -> list[pulling.Pull]:
    return [pulling.Pull(seed, r["textile"], np.asarray(r["actions"]), np.asarray(r["forecast"]), np.asarray(r["truth"]),
                         r["reach"]) for r in rows]


def split_results(rows: list[dict], split: str, n_ecs, params, textiles, sigma_max: float) -> dict:
    """{model: {n_ec: evaluate_model(...)}} of one split, the pull stage's way: pull-level and
    textile-level margins, each with and without the range guard."""
    alphas = list(params.pull.alphas)
    mine = [r for r in rows if r["split"] == split]
    train_ids = {r["seed"]: r["train_textiles"] for r in mine}
    limits = pulling.real_limits(textiles, train_ids, params.pull.limit_percentiles)
    results: dict[str, dict[int, dict]] = {}
    for model in params.train_real.models:
        for n_ec in n_ecs:
            runs = [r for r in mine if r["model"] == model and r["n_ec"] == n_ec]
            test = [p for r in runs for p in pulls_of(r["test"], r["seed"])]
            calibration = {r["seed"]: pulls_of(r["calibration"], r["seed"]) for r in runs}
            results.setdefault(model, {})[n_ec] = pulling.evaluate_model(
                calibration, test, limits, alphas, guard=True,
                textile_calibration={seed: pulling.first_context(pulls) for seed, pulls in calibration.items()})
    for n_ec in n_ecs:
        cubic = pulling.cubic_predictor(n_ec, sigma_max)
        test_ids = {r["seed"]: r["test_textiles"] for r in mine if r["n_ec"] == n_ec}
        test = [p for seed, ids in test_ids.items() for p in pulling.real_pulls(cubic, textiles, ids, seed)]
        contexts = {r["contexts"] for r in mine}.pop()
        calibration = {seed: pulling.reference_calibration(cubic, textiles, train_ids[seed], seed, contexts)
                       for seed in test_ids}
        results.setdefault(pulling.CUBIC, {})[n_ec] = pulling.evaluate_model(
            calibration, test, limits, alphas, guard=True,
            textile_calibration={seed: pulling.first_context(pulls) for seed, pulls in calibration.items()})
    return results
