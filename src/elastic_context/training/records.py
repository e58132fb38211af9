"""The two files every training run writes, and reading them back.

- `metrics/<stage>/<run>/<seed>.json`: the few scalars people compare across runs and experiments,
  declared as DVC metrics (`dvc metrics show`, `dvc exp show`). Keys are stable identifiers: no
  textile names, no spaces, values readable at DVC's default 5-decimal rounding (graph errors in
  mm², not m²). Nothing else lives under metrics/, so `dvc metrics show metrics/<stage>` is a table.
- `results/<stage>/<run>/<seed>.json`: everything the report needs (per test textile, splits,
  units); a plain output that `dvc exp show` does not expand into hundreds of columns.

Also the CSV files a run adds: its per-textile table (an MLflow artifact) and train_sim's rollouts.
No run id goes into any of them: the same inputs give the same files. The run's record
(results/mlflow_runs/<stage>/<run>/<seed>.json) names its MLflow run by experiment, run name and
inputs key, which the run carries as a tag (`mlflow_runs.find_run` finds it): no id either, so the
record, and dvc.lock with it, is the same wherever and whenever the same inputs are trained.
"""

from __future__ import annotations

import json
from pathlib import Path

from elastic_context.tracking import mlflow_runs
from elastic_context.errors import DataError
from elastic_context.io import csv_text, write_json_atomic

MM2_PER_M2 = 1e6


def write_run(metrics_path: Path, scalars: dict, detail_path: Path, detail: dict, record_path: Path,
              client, run_id: str, experiment: str, run_name: str, key: str) -> None:
    """The detail and the metrics first, then the key tagged on MLflow run `run_id`, the run's record
    last (its experiment, name and the key of the inputs it was trained with, at `record_path`): a
    run whose record holds the current key has all its files (training/stage_runs.py), and its
    MLflow run can be found by it. The record is a file of its own, under results/mlflow_runs/, so
    that the report, which reads the details, does not depend on it."""
    write_json_atomic(detail_path, detail)
    write_json_atomic(metrics_path, scalars)
    client.set_tag(run_id, mlflow_runs.INPUTS_KEY_TAG, key)
    write_json_atomic(record_path, {"experiment": experiment, "run_name": run_name, mlflow_runs.INPUTS_KEY_TAG: key})


def sim_detail(result) -> dict:
    """results/train_sim/<variant>/<seed>.json of a training.sim.SimRunResult."""
    return {"variant": result.variant, "seed": result.seed, "units": {"force_mse": "N^2", "graph_mse": "m^2"},
            **result.aggregate(), "one_step_force_mse": result.one_step_force_mse,
            "per_textile": {f"{k:g}": {"force_mse": result.force_mse[k], "graph_mse": result.graph_mse[k]}
                            for k in result.test_ks},
            "test_ks": result.test_ks, "val_ks": result.val_ks, "best_epoch": result.best_epoch}


def sim_per_textile_csv(result) -> str:
    return csv_text(["k", "force_mse_n2", "graph_mse_m2"],
                    ([k, result.force_mse[k], result.graph_mse[k]] for k in result.test_ks))


def sim_forecast_csv(result, a_max_m: float) -> str:
    """The rollout of every test textile: true and predicted force per action (paper Fig. 5 data)."""
    lines = ["k,step,displacement_m,true_force_n,predicted_force_n"]
    for k, (true, predicted) in sorted(result.forecasts.items()):
        for step, (f_true, f_predicted) in enumerate(zip(true, predicted), start=1):
            lines.append(f"{k:g},{step},{a_max_m * step / true.size:.6g},{f_true:.6g},{f_predicted:.6g}")
    return "\n".join(lines) + "\n"


def real_detail(result) -> dict:
    """results/train_real/<split>/<model>/<n_ec>/<seed>.json of a training.real.RealRunResult."""
    return {
        "model": result.model, "n_ec": result.n_ec, "seed": result.seed, "split": result.split, "units": "N^2",
        "force_mse": result.force_mse, "reference_mse": result.reference_mse,
        "pchip_reference_mse": result.pchip_reference_mse, "floor_mse": result.floor_mse,
        "per_textile": result.per_textile, "reference_per_textile": result.reference_per_textile,
        "pchip_reference_per_textile": result.pchip_reference_per_textile,
        "floor_per_textile": result.floor_per_textile, "train_textiles": result.train_textiles,
        "test_textiles": result.test_textiles, "same_trial_context": result.same_trial_context,
        "train_range_u": list(result.train_range), "range_scores": result.range_scores,
        "range_per_textile": result.range_per_textile,
        "beyond_fraction": result.beyond_fraction, "final_train_loss": result.train_loss[-1],
    }


def real_per_textile_csv(result) -> str:
    references = [result.reference_per_textile or {}, result.pchip_reference_per_textile or {}]
    return csv_text(["textile", "force_mse_n2", "reference_mse_n2", "pchip_reference_mse_n2", "floor_mse_n2"],
                    ([textile, value, *(r.get(textile, "") for r in references), result.floor_per_textile[textile]]
                     for textile, value in result.per_textile.items()))


def sim_scalars(detail: dict) -> dict:
    """Per (variant, seed): rollout force MSE [N²] and graph MSE [mm²] over the test textiles (mean,
    std), one-step force MSE [N²] and the epoch whose weights were kept."""
    return {"force_mse": detail["force_mse_mean"], "force_std": detail["force_mse_std"],
            "graph_mse": detail["graph_mse_mean"] * MM2_PER_M2, "graph_std": detail["graph_mse_std"] * MM2_PER_M2,
            "one_step_mse": detail["one_step_force_mse"], "best_epoch": detail["best_epoch"]}


def real_scalars(detail: dict) -> dict:
    """Per (split, model, n_ec, seed): force MSE [N²] of the model, of the two no-learning EC
    references (piecewise-linear and monotone cubic; absent for n_ec = 0) and of the floor, each the
    mean over the test textiles. Within/beyond the training range are in the run's results and
    MLflow, and per split in reports/real_nec.json: four columns keep `dvc metrics show` readable."""
    scalars = {"force_mse": detail["force_mse"], "reference_mse": detail["reference_mse"],
               "pchip_reference_mse": detail["pchip_reference_mse"], "floor_mse": detail["floor_mse"]}
    return {key: value for key, value in scalars.items() if value is not None}


def read_run_detail(path: Path, rerun: str = "run its train stage: dvc repro") -> dict:
    if not path.is_file():
        raise DataError(f"{path}: missing ({rerun})")
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as error:
        raise DataError(f"{path}: not valid JSON ({error})") from None
