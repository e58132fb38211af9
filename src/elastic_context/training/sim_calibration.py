"""Calibration pulls for force-limited pulling (stage calibrate_sim): an inner cross-validation over
one train_sim run's training textiles.

A calibrated margin needs forecasts of textiles that the forecasting model never trained on and that
no test textile is among. The run's validation textiles are such (3 per run), but too few to certify
a violation rate of 5 % even pooled over the seeds (n ≥ 19 is needed). So the run's training
textiles are cut into `folds` inner folds, stratified over k (`sim_graphs.fold_of`, drawn from the
seed); for each, a model of the same variant, seed and settings trains on the other training
textiles, its epoch chosen on the run's own validation textiles, and forecasts the held-out fold by
rollout. The test textiles are neither trained on, selected on nor forecast here. An inner model
trains on (folds − 1)/folds of the run's training textiles, so its forecasts are, if anything,
worse than the run's own model's on an unseen textile, and the margins they give err on the safe
side (the argument of cross-validation conformal methods such as CV+).
"""

from __future__ import annotations

from elastic_context.config import TrainSimConfig
from elastic_context.data import sim_graphs as sg
from elastic_context.errors import ConfigError
from elastic_context.training.batches import EpochSink
from elastic_context.training.sim import fit, rollout_many


def inner_splits(train_ks: list[float], seed: int, folds: int) -> list[tuple[list[float], list[float]]]:
    """(training, held-out) lists of k for each inner fold of a run's training textiles; none for
    `folds` = 0."""
    if folds == 0:
        return []
    if not 2 <= folds <= len(train_ks):
        raise ConfigError(f"pull.calibration_folds = {folds}: a run's {len(train_ks)} training textiles allow 0 "
                          f"(no inner cross-validation) or 2 … {len(train_ks)} inner folds")
    assignment = sg.fold_of(train_ks, seed, folds)
    return [([k for k in train_ks if assignment[k] != fold], [k for k in train_ks if assignment[k] == fold])
            for fold in range(folds)]


def calibration_forecasts(textiles: list[sg.SimTextile], cfg: TrainSimConfig, folds: int, variant: str, seed: int,
                          on_epoch: EpochSink | None = None) -> dict:
    """The inner cross-validation of run (variant, seed): its splits and, per held-out training
    textile, the inner model's rollout force forecast [N] beside the simulated force."""
    by_k = {t.k: t for t in textiles}
    train_ks, val_ks, test_ks = sg.split_textiles(sorted(by_k), seed, cfg.folds, cfg.val_textiles)
    pulls = []
    for fold, (inner_train, held_out) in enumerate(inner_splits(train_ks, seed, folds)):
        fitted = fit(textiles, cfg, variant, seed, on_epoch=on_epoch, splits=(inner_train, val_ks, held_out),
                     label=f"calibrate_sim fold {fold + 1}/{folds}")
        _, forces = rollout_many(fitted.module, [by_k[k] for k in held_out], variant)
        pulls += [{"k": k, "fold": fold, "kept_epoch": fitted.best.best_epoch, "forecast_n": forecast.tolist(),
                   "true_n": by_k[k].force[1:].tolist()} for k, forecast in zip(held_out, forces)]
    return {"variant": variant, "seed": seed, "folds": folds, "train_ks": train_ks, "val_ks": val_ks,
            "test_ks": test_ks, "pulls": pulls}
