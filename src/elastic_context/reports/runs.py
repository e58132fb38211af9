"""The two files every training run writes, and reading them back.

- `metrics/<stage>/<run>/<seed>.json`: the few scalars people compare across runs and experiments,
  declared as DVC metrics (`dvc metrics show`, `dvc exp show`). Keys are stable identifiers: no
  textile names, no spaces, values readable at DVC's default 5-decimal rounding (graph errors in
  mm², not m²). Nothing else lives under metrics/, so `dvc metrics show metrics/<stage>` is a table.
- `results/<stage>/<run>/<seed>.json`: everything the report needs (per test textile, splits,
  units); a plain output that `dvc exp show` does not expand into hundreds of columns.
"""

from __future__ import annotations

import json
from pathlib import Path

from elastic_context.errors import DataError
from elastic_context.io import write_json_atomic

MM2_PER_M2 = 1e6


def write_run(metrics_path: Path, scalars: dict, detail_path: Path, detail: dict) -> None:
    """The detail first: a run whose metrics file exists has its detail too."""
    write_json_atomic(detail_path, detail)
    write_json_atomic(metrics_path, scalars)


def sim_scalars(detail: dict) -> dict:
    """Per (variant, seed): rollout force MSE [N²] and graph MSE [mm²] over the test textiles (mean,
    std), one-step force MSE [N²] and the epoch whose weights were kept."""
    return {"force_mse": detail["force_mse_mean"], "force_std": detail["force_mse_std"],
            "graph_mse": detail["graph_mse_mean"] * MM2_PER_M2, "graph_std": detail["graph_mse_std"] * MM2_PER_M2,
            "one_step_mse": detail["one_step_force_mse"], "best_epoch": detail["best_epoch"]}


def real_scalars(detail: dict) -> dict:
    """Per (model, n_ec, seed): force MSE [N²] of the model, of the two no-learning EC references
    (piecewise-linear and monotone cubic; absent for n_ec = 0) and of the floor, each the mean over
    the test textiles."""
    scalars = {"force_mse": detail["force_mse"], "reference_mse": detail["reference_mse"],
               "pchip_reference_mse": detail["pchip_reference_mse"], "floor_mse": detail["floor_mse"]}
    return {key: value for key, value in scalars.items() if value is not None}


def read_run_detail(path: Path) -> dict:
    if not path.is_file():
        raise DataError(f"{path}: missing (run its train stage: dvc repro)")
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as error:
        raise DataError(f"{path}: not valid JSON ({error})") from None
