"""Train and evaluate one real-world force model for one (model, n_ec, seed): pure library, no tracking here."""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import partial

import numpy as np
import pytorch_lightning as pl
import torch
from torch import nn

from elastic_context.config import TrainRealConfig
from elastic_context.data import real_samples as rs
from elastic_context.data.real_records import Textile, Trial
from elastic_context.errors import ConfigError
from elastic_context.io import load_state_dict_or_fail, load_torch_payload, save_torch_atomic
from elastic_context.models.fused import numerics
from elastic_context.models.mlp import mlp
from elastic_context.models.real_module import RealForceModule
from elastic_context.tracking.mlflow_runs import now_ms
from elastic_context.training.batches import EpochSink, batch_loader, float32_tensors
from elastic_context.training.epoch_loop import device_for, fit_epochs
from elastic_context.training.progress import EpochProgress


class EpochHistory:
    """Each epoch's training loss, handed as the epoch ends to `on_epoch(epoch, metrics, ended_ms)`
    (a live MLflow run's `log_epoch`) where one is given."""

    def __init__(self, on_epoch: EpochSink | None = None):
        self.train_loss: list[float] = []
        self.on_epoch = on_epoch

    def epoch_ended(self, epoch: int, metrics: dict[str, float]) -> None:
        self.train_loss.append(metrics["train/loss"])
        if self.on_epoch is not None:
            self.on_epoch(epoch, {"train/loss": self.train_loss[-1]}, now_ms())


@dataclass
class RealForecaster:
    """A trained model with what it needs to turn a context trial and strains into forces."""

    module: RealForceModule
    model: str
    n_ec: int
    sigma_max: float
    tail: str = "tangent"

    @property
    def train_range(self) -> tuple[float, float]:
        """[min, max] of the range variable u over the training samples."""
        low, high = self.module.train_range.tolist()
        return float(low), float(high)

    def predict(self, textile: Textile, context: Trial, strain: np.ndarray) -> np.ndarray:
        """Force [N] at each strain. Past the training range with `beyond: plateau` (ec_curve), the
        no-learning base curve, but never below the forecast at the range's edge: a loading force
        does not fall as the strain grows, and dropping a positive correction there (`base`) makes
        it fall at the edge."""
        strain = np.asarray(strain, dtype=float)
        force = self._forward(textile, context, strain)
        if self.model == "ec_curve" and self.module.beyond == "plateau":
            u_max = self.train_range[1]
            beyond = rs.relative_strain(strain, context, self.n_ec, self.sigma_max) > u_max
            if beyond.any():
                scale = rs.ec_points(context, self.n_ec, self.sigma_max)[0][-1] if self.n_ec > 0 else 1.0
                edge = self._forward(textile, context, np.array([u_max * scale]))[0]
                force[beyond] = np.maximum(force[beyond], edge)
        return force

    def _forward(self, textile: Textile, context: Trial, strain: np.ndarray) -> np.ndarray:
        features, base = rs.model_inputs(self.model, strain, context, self.n_ec, self.sigma_max, self.tail)
        device = self.module.device
        with torch.no_grad():
            features, base = float32_tensors(features, base, device=device)
            force = self.module(features, torch.full((features.shape[0],), textile.width_m, device=device), base)
        return force.cpu().numpy().astype(float)


@dataclass
class RealRunResult:
    model: str
    n_ec: int
    seed: int
    split: str
    train_textiles: list[str]
    test_textiles: list[str]
    force_mse: float  # mean over test textiles [N²]
    per_textile: dict[str, float]
    reference_mse: float | None  # piecewise-linear EC reference (None for n_ec = 0)
    reference_per_textile: dict[str, float] | None
    pchip_reference_mse: float | None  # monotone-cubic EC reference (None for n_ec = 0)
    pchip_reference_per_textile: dict[str, float] | None
    floor_mse: float
    floor_per_textile: dict[str, float]
    same_trial_context: list[str]
    train_range: tuple[float, float]  # of the range variable u (real_samples.relative_strain)
    range_scores: dict[str, dict]  # model, reference, pchip_reference, floor → within/beyond MSE and frames
    range_per_textile: dict[str, dict[str, dict]]  # the same per test textile: {name: {textile: scores}}
    beyond_fraction: dict[str, float]  # per test textile: its frames beyond the training range
    numerics: dict[str, str]  # the arithmetic it ran on (models/fused.numerics: these MLPs run eager)
    calibration_folds: int  # of its calibration pulls' inner cross-validation; 0: not calibrated
    train_loss: list[float] = field(default_factory=list)
    forecaster: RealForecaster | None = None
    predictions: dict[str, list[tuple[np.ndarray, np.ndarray, np.ndarray]]] = field(default_factory=dict)
    calibration: list[dict] = field(default_factory=list)  # calibration_pulls


def _tensors(samples: rs.Samples) -> tuple[torch.Tensor, ...]:
    """A training batch: (features, force, width, base stress), the order RealForceModule takes."""
    return float32_tensors(samples.features, samples.force, samples.width, samples.base_stress)


def build_module(model: str, n_ec: int, hidden, lr: float, sigma_max: float, beyond: str = "free",
                 fade_width: float = 1.0) -> RealForceModule:
    n_features = rs.n_features(model, n_ec)
    network = mlp(n_features, hidden, 1)
    optimizer = partial(torch.optim.Adam, lr=lr, fused=True)  # one kernel per step, not one per tensor
    if model == "mlp":
        return RealForceModule(network, n_features=n_features, optimizer=optimizer)
    # ec_curve starts as its no-learning reference: the correction's output layer starts at zero
    nn.init.zeros_(network[-1].weight)
    nn.init.zeros_(network[-1].bias)
    return RealForceModule(network, n_features=n_features, optimizer=optimizer, residual_scale=sigma_max,
                           beyond=beyond, fade_width=fade_width)


def split_for(textiles: list[Textile], split: str, seed: int, cfg: TrainRealConfig, sigma_max: float
              ) -> tuple[list[str], list[str]]:
    """(train ids, test ids) of one split family (`train_real.splits`) and seed."""
    if split == "stitch":
        return rs.split_textiles(textiles, seed, cfg.stitch_folds)
    if split == "stretch":
        if cfg.stretch_test_textiles >= len(textiles):
            raise ConfigError(f"train_real.stretch_test_textiles: {cfg.stretch_test_textiles} is not allowed; allowed: "
                              f"fewer than the dataset's {len(textiles)} textiles, so that some are left to train on")
        return rs.stretch_split(textiles, cfg.stretch_test_textiles, sigma_max)
    raise ValueError(f"split {split!r}: allowed stitch, stretch")


def fit(train: list[Textile], sigma_max: float, cfg: TrainRealConfig, model: str, n_ec: int, seed: int,
        label: str, train_max_relative_strain: float | None = None, on_epoch: EpochSink | None = None
        ) -> tuple[RealForecaster, EpochHistory]:
    """`model` trained on the textiles `train` for cfg.epochs from `seed`, ready to predict, and its
    epochs' losses; `label` names it in the progress bar."""
    pl.seed_everything(seed, workers=True, verbose=False)
    samples = rs.training_samples(train, n_ec, model, sigma_max, cfg.ec_curve_tail)
    if train_max_relative_strain is not None:
        samples = samples.up_to(train_max_relative_strain)
    tensors = _tensors(samples)
    module = build_module(model, n_ec, cfg.hidden, cfg.lr, sigma_max, cfg.ec_curve_beyond, cfg.ec_curve_fade_width)
    module.fit_normalisers(*tensors[:3], torch.as_tensor(samples.relative_strain))
    device = device_for("train_real.accelerator", cfg.accelerator)
    history, progress = EpochHistory(on_epoch), EpochProgress(label)
    progress.start(cfg.epochs)
    try:
        fit_epochs(module, batch_loader(tensors, cfg.batch_size, seed), cfg.epochs, device,
                   [history.epoch_ended, progress.epoch_ended])
    finally:
        progress.close()
    module.eval()
    return RealForecaster(module, model, n_ec, sigma_max, cfg.ec_curve_tail), history


def calibration_pulls(train: list[Textile], sigma_max: float, cfg: TrainRealConfig, model: str, n_ec: int, seed: int,
                      folds: int, label: str, train_max_relative_strain: float | None = None,
                      contexts: str = "first") -> list[dict]:
    """The run's calibration pulls: an inner cross-validation over its training textiles
    (`real_samples.inner_folds`). Each fold's model, trained like the run's own on the other
    folds' textiles, forecasts each held-out textile's target trials from a context trial:
    `contexts="first"`, its first trial, as the run forecasts its test textiles; `"every"`, every
    ordered pair of its trials, as training pairs them (more pulls a textile). No test textile
    enters any of them."""
    pulls = []
    for index, held in enumerate(rs.inner_folds(train, seed, folds)):
        inner = [t for t in train if t.sample_id not in held]
        forecaster, _ = fit(inner, sigma_max, cfg, model, n_ec, seed, f"{label} inner fold {index + 1}/{folds}",
                            train_max_relative_strain)
        for textile in (t for t in train if t.sample_id in held):
            for context, target in rs.calibration_pairs(textile, contexts):
                pulls.append({"textile": textile.sample_id, "trial": f"{context.name} → {target.name}", "fold": index,
                              "strain": target.step_strain.tolist(), "true_n": target.step_force.tolist(),
                              "forecast_n": forecaster.predict(textile, context, target.step_strain).tolist()})
    return pulls


def train_and_evaluate(textiles: list[Textile], sigma_max: float, cfg: TrainRealConfig, model: str, n_ec: int,
                       seed: int, split: str = "stitch", train_max_relative_strain: float | None = None,
                       calibration_folds: int = 0, calibration_contexts: str = "first",
                       on_epoch: EpochSink | None = None) -> RealRunResult:
    """Split by `split` and `seed`, train `model` for cfg.epochs, evaluate it and the references on the
    unseen textiles, within and beyond the training range. `train_max_relative_strain` trains on
    the curves truncated at that u (the protocol of studies/real_extrapolation).
    `calibration_folds` > 0 also makes the run's calibration pulls (`calibration_pulls`, with
    `calibration_contexts`). `on_epoch`
    receives each epoch's metrics as it ends (`EpochHistory`)."""
    train_ids, test_ids = split_for(textiles, split, seed, cfg, sigma_max)
    by_id = {t.sample_id: t for t in textiles}
    train, test = [by_id[i] for i in train_ids], [by_id[i] for i in test_ids]
    label = f"train_real {split} {model} n_ec {n_ec} seed {seed}"
    forecaster, history = fit(train, sigma_max, cfg, model, n_ec, seed, label, train_max_relative_strain, on_epoch)
    calibration = (calibration_pulls(train, sigma_max, cfg, model, n_ec, seed, calibration_folds, label,
                                     train_max_relative_strain, calibration_contexts) if calibration_folds else [])

    predictions: dict[str, list] = {}

    def model_predict(textile, context, target):
        force = forecaster.predict(textile, context, target.step_strain)
        predictions.setdefault(textile.sample_id, []).append((target.step_strain, target.step_force, force))
        return force

    per_textile = rs.per_textile_mse(test, model_predict)
    floor = rs.per_textile_mse(test, lambda x, c, t: rs.floor_force(t.step_strain, c, x.width_m))
    reference = pchip = None
    if n_ec > 0:
        reference = rs.per_textile_mse(
            test, lambda x, c, t: rs.ec_reference_force(t.step_strain, c, x.width_m, n_ec, sigma_max))
        pchip = rs.per_textile_mse(
            test, lambda x, c, t: rs.pchip_reference_force(t.step_strain, c, x.width_m, n_ec, sigma_max))
    mean = lambda scores: None if scores is None else float(np.mean(list(scores.values())))  # noqa: E731
    predictors = {"model": lambda x, c, t: forecaster.predict(x, c, t.step_strain),
                  "floor": lambda x, c, t: rs.floor_force(t.step_strain, c, x.width_m)}
    if n_ec > 0:
        predictors["reference"] = lambda x, c, t: rs.ec_reference_force(t.step_strain, c, x.width_m, n_ec, sigma_max)
        predictors["pchip_reference"] = lambda x, c, t: rs.pchip_reference_force(t.step_strain, c, x.width_m, n_ec,
                                                                                 sigma_max)
    u_max = forecaster.train_range[1]
    scores, by_textile = {}, {}
    for name, predict in predictors.items():
        ids, u, errors = rs.frame_errors(test, predict, n_ec, sigma_max)
        scores[name] = rs.range_scores(u, errors, u_max)
        by_textile[name] = {i: rs.range_scores(u[ids == i], errors[ids == i], u_max) for i in test_ids}
    beyond_fraction = {i: float(np.mean(u[ids == i] > u_max)) for i in test_ids}
    return RealRunResult(
        model=model, n_ec=n_ec, seed=seed, split=split, train_textiles=train_ids, test_textiles=test_ids,
        force_mse=mean(per_textile), per_textile=per_textile,
        reference_mse=mean(reference), reference_per_textile=reference,
        pchip_reference_mse=mean(pchip), pchip_reference_per_textile=pchip,
        floor_mse=mean(floor), floor_per_textile=floor,
        same_trial_context=[t.sample_id for t in test if rs.test_pairs(t)[2]],
        train_range=forecaster.train_range, range_scores=scores, range_per_textile=by_textile, beyond_fraction=beyond_fraction, numerics=numerics(False),
        train_loss=history.train_loss, forecaster=forecaster, predictions=predictions,
        calibration_folds=calibration_folds, calibration=calibration,
    )


def save_model(path, result: RealRunResult, cfg: TrainRealConfig) -> None:
    """The run's weights with what rebuilds them (`load_model`). A plain dict of tensors and values,
    not a Lightning checkpoint: it loads with weights_only=True and is byte-identical run to run."""
    forecaster = result.forecaster
    module = forecaster.module
    save_torch_atomic(path, {"model": result.model, "n_ec": result.n_ec, "seed": result.seed, "split": result.split,
                             "sigma_max": forecaster.sigma_max, "hidden": list(cfg.hidden), "lr": cfg.lr,
                             "tail": forecaster.tail, "beyond": module.beyond, "fade_width": module.fade_width,
                             "relative_strain_range": list(forecaster.train_range), "state_dict": module.state_dict(),
                             "train_textiles": result.train_textiles, "test_textiles": result.test_textiles,
                             "calibration_folds": result.calibration_folds, "calibration_pulls": result.calibration})


MODEL_KEYS = ("model", "n_ec", "sigma_max", "hidden", "lr", "beyond", "fade_width", "tail", "state_dict",
              "calibration_folds", "calibration_pulls")
RERUN = "rerun `dvc repro train_real`"


def load_model(path) -> tuple[RealForecaster, dict]:
    """A saved train_real model, ready to predict, and its checkpoint's metadata; DataError naming
    the file when it is not one of this version."""
    payload = load_torch_payload(path, MODEL_KEYS, RERUN)
    model, n_ec, sigma_max = str(payload["model"]), int(payload["n_ec"]), float(payload["sigma_max"])
    module = build_module(model, n_ec, tuple(payload["hidden"]), float(payload["lr"]), sigma_max,
                          str(payload["beyond"]), float(payload["fade_width"]))
    load_state_dict_or_fail(module, payload["state_dict"], path, RERUN)
    module.eval()
    return RealForecaster(module, model, n_ec, sigma_max, str(payload["tail"])), payload
