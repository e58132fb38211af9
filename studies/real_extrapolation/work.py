"""The real_extrapolation study's work, importable by the processes that run it (studies/tasks.py)."""

from __future__ import annotations

import json

import numpy as np

from elastic_context.config import load_params
from elastic_context.data import real_samples as rs
from elastic_context.data.real_dataset import read_dataset

BEYOND = (("free", None), ("hold", None), ("fade", 0.1), ("fade", 0.25), ("fade", 0.5), ("base", None), ("plateau", None))  # (ec_curve_beyond, fade width)
# What the tasks import as they run: a pool's server imports it once for all its workers (studies/tasks.py)
PRELOAD = ("torch", "elastic_context.training.real", "elastic_context.training.records")
_STATE: dict = {}


def init(dataset: str, params: str) -> None:
    import torch

    torch.set_num_threads(1)
    textiles, meta = read_dataset(dataset)
    _STATE.update(textiles=textiles, sigma_max=float(meta["sigma_max"]), cfg=load_params(params).train_real)


def select_run(task: dict) -> list[dict]:
    from elastic_context.training.real import train_and_evaluate

    cfg = _STATE["cfg"].model_copy(update={"ec_curve_tail": task["tail"], "ec_curve_beyond": "free"})
    textiles, sigma_max = _STATE["textiles"], _STATE["sigma_max"]
    cut, split = task["cut"], task["split"]
    if split == "inner_stretch":  # the stretch protocol on the textiles the reported stretch split trains on
        reported_test = set(rs.stretch_split(textiles, cfg.stretch_test_textiles, sigma_max)[1])
        textiles, split = [t for t in textiles if t.sample_id not in reported_test], "stretch"
    result = train_and_evaluate(textiles, sigma_max, cfg, task["model"], task["n_ec"], task["seed"], split, cut)
    test = [t for t in textiles if t.sample_id in result.test_textiles]
    u_max = result.train_range[1]
    reference = result.range_scores["pchip_reference"]
    rows = []
    for beyond, width in (BEYOND if task["model"] == "ec_curve" else (("free", None),)):
        module = result.forecaster.module
        module.beyond, module.fade_width = beyond, width or 1.0
        forecasts = []

        def predict(x, c, t):
            forecasts.append(force := result.forecaster.predict(x, c, t.step_strain))
            return force

        _, u, errors = rs.frame_errors(test, predict, task["n_ec"], sigma_max)
        rows.append({**task, "beyond": beyond if width is None else f"{beyond}{width:g}", "train_u_max": u_max,
                     "model_scores": rs.range_scores(u, errors, u_max), "pchip_scores": reference,
                     "softening_forecasts": sum(bool(np.any(np.diff(f) < 0)) for f in forecasts),
                     "forecasts": len(forecasts)})
    return rows


def report_run(task: dict) -> dict:
    from elastic_context.training.records import real_detail
    from elastic_context.training.real import train_and_evaluate

    result = train_and_evaluate(_STATE["textiles"], _STATE["sigma_max"], _STATE["cfg"], task["model"], task["n_ec"],
                                task["seed"], task["split"])
    return {**task, "detail": real_detail(result)}


def task_key(task: dict) -> dict:
    return {k: task.get(k, "stitch" if k == "split" else None) for k in ("protocol", "model", "tail", "n_ec", "seed", "split")}


def key(task: dict) -> str:
    return json.dumps(task_key(task), sort_keys=True)
