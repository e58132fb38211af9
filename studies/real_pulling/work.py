"""The real_pulling study's work, importable by the processes that run it (studies/tasks.py)."""

from __future__ import annotations

import json

from elastic_context.config import load_params
from elastic_context.data.real_dataset import read_dataset
from elastic_context.evaluation import pulling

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
