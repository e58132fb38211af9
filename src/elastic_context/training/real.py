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
from elastic_context.models.mlp import mlp
from elastic_context.models.real_module import RealForceModule
from elastic_context.training.batches import batch_loader, float32_tensors, lightning_accelerator, quiet_lightning
from elastic_context.training.progress import EpochProgress


class EpochHistory(pl.Callback):
    def __init__(self):
        self.train_loss: list[float] = []

    def on_train_epoch_end(self, trainer, pl_module):
        self.train_loss.append(float(trainer.callback_metrics["train/loss"]))


@dataclass
class RealForecaster:
    """A trained model with what it needs to turn a context trial and strains into forces."""

    module: RealForceModule
    model: str
    n_ec: int
    sigma_max: float

    def predict(self, textile: Textile, context: Trial, strain: np.ndarray) -> np.ndarray:
        features, base = rs.model_inputs(self.model, strain, context, self.n_ec, self.sigma_max)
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
    train_loss: list[float] = field(default_factory=list)
    forecaster: RealForecaster | None = None
    predictions: dict[str, list[tuple[np.ndarray, np.ndarray, np.ndarray]]] = field(default_factory=dict)


def _tensors(samples: rs.Samples) -> tuple[torch.Tensor, ...]:
    """A training batch: (features, force, width, base stress), the order RealForceModule takes."""
    return float32_tensors(samples.features, samples.force, samples.width, samples.base_stress)


def build_module(model: str, n_ec: int, hidden, lr: float, sigma_max: float) -> RealForceModule:
    n_features = rs.n_features(model, n_ec)
    network = mlp(n_features, hidden, 1)
    optimizer = partial(torch.optim.Adam, lr=lr, fused=True)  # one kernel per step, not one per tensor
    if model == "mlp":
        return RealForceModule(network, n_features=n_features, optimizer=optimizer)
    # ec_curve starts as its no-learning reference: the correction's output layer starts at zero
    nn.init.zeros_(network[-1].weight)
    nn.init.zeros_(network[-1].bias)
    return RealForceModule(network, n_features=n_features, optimizer=optimizer, residual_scale=sigma_max)


def train_and_evaluate(textiles: list[Textile], sigma_max: float, cfg: TrainRealConfig, model: str, n_ec: int,
                       seed: int) -> RealRunResult:
    """Split by `seed`, train `model` for cfg.epochs, evaluate it and the references on the unseen textiles."""
    quiet_lightning()
    pl.seed_everything(seed, workers=True, verbose=False)
    train_ids, test_ids = rs.split_textiles(textiles, seed, cfg.test_per_stitch)
    by_id = {t.sample_id: t for t in textiles}
    train, test = [by_id[i] for i in train_ids], [by_id[i] for i in test_ids]
    tensors = _tensors(rs.training_samples(train, n_ec, model, sigma_max))

    module = build_module(model, n_ec, cfg.hidden, cfg.lr, sigma_max)
    module.fit_normalisers(*tensors[:3])
    history = EpochHistory()
    trainer = pl.Trainer(
        max_epochs=cfg.epochs, accelerator=lightning_accelerator("train_real.accelerator", cfg.accelerator), devices=1,
        logger=False, enable_checkpointing=False,
        enable_progress_bar=False, enable_model_summary=False, deterministic=True,
        callbacks=[history, EpochProgress(f"train_real {model} n_ec {n_ec} seed {seed}")],
    )
    trainer.fit(module, train_dataloaders=batch_loader(tensors, cfg.batch_size, seed))
    module.eval()
    forecaster = RealForecaster(module, model, n_ec, sigma_max)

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
    return RealRunResult(
        model=model, n_ec=n_ec, seed=seed, train_textiles=train_ids, test_textiles=test_ids,
        force_mse=mean(per_textile), per_textile=per_textile,
        reference_mse=mean(reference), reference_per_textile=reference,
        pchip_reference_mse=mean(pchip), pchip_reference_per_textile=pchip,
        floor_mse=mean(floor), floor_per_textile=floor,
        same_trial_context=[t.sample_id for t in test if rs.test_pairs(t)[2]],
        train_loss=history.train_loss, forecaster=forecaster, predictions=predictions,
    )


def save_model(path, result: RealRunResult, cfg: TrainRealConfig) -> None:
    from elastic_context.io import save_torch_atomic

    forecaster = result.forecaster
    save_torch_atomic(path, {"model": result.model, "n_ec": result.n_ec, "seed": result.seed,
                             "sigma_max": forecaster.sigma_max, "hidden": list(cfg.hidden), "lr": cfg.lr,
                             "state_dict": forecaster.module.state_dict(),
                             "train_textiles": result.train_textiles, "test_textiles": result.test_textiles})


def load_model(path) -> tuple[RealForecaster, dict]:
    payload = torch.load(path, map_location="cpu", weights_only=True)
    model, n_ec, sigma_max = str(payload["model"]), int(payload["n_ec"]), float(payload["sigma_max"])
    module = build_module(model, n_ec, tuple(payload["hidden"]), float(payload["lr"]), sigma_max)
    module.load_state_dict(payload["state_dict"])
    module.eval()
    return RealForecaster(module, model, n_ec, sigma_max), payload
