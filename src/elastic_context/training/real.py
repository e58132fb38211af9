"""Train and evaluate the real-world MLP for one (n_ec, seed): pure library, no tracking here."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pytorch_lightning as pl
import torch

from elastic_context.config import TrainRealConfig
from elastic_context.data import real_samples as rs
from elastic_context.data.real import Textile
from elastic_context.models.mlp import mlp
from elastic_context.models.real_module import RealForceModule
from elastic_context.training.batches import batch_loader, quiet_lightning
from elastic_context.training.progress import EpochProgress


class EpochHistory(pl.Callback):
    def __init__(self):
        self.train_loss: list[float] = []

    def on_train_epoch_end(self, trainer, pl_module):
        self.train_loss.append(float(trainer.callback_metrics["train/loss"]))


@dataclass
class RealRunResult:
    n_ec: int
    seed: int
    train_textiles: list[str]
    test_textiles: list[str]
    force_mse: float  # mean over test textiles [N²]
    per_textile: dict[str, float]
    reference_mse: float | None  # piecewise-linear EC reference (None for n_ec = 0)
    reference_per_textile: dict[str, float] | None
    floor_mse: float
    floor_per_textile: dict[str, float]
    same_trial_context: list[str]
    train_loss: list[float] = field(default_factory=list)
    module: RealForceModule | None = None
    predictions: dict[str, list[tuple[np.ndarray, np.ndarray, np.ndarray]]] = field(default_factory=dict)


def _tensors(samples: rs.Samples) -> tuple[torch.Tensor, ...]:
    as_float = lambda a: torch.as_tensor(np.asarray(a, dtype=np.float32))  # noqa: E731
    return as_float(samples.features), as_float(samples.force), as_float(samples.width)


def build_module(n_ec: int, cfg: TrainRealConfig) -> RealForceModule:
    return RealForceModule(mlp(1 + n_ec, cfg.hidden, 1), n_features=1 + n_ec, lr=cfg.lr)


def predict_force(module: RealForceModule, textile: Textile, context, strain: np.ndarray, n_ec: int) -> np.ndarray:
    features = np.column_stack([strain, np.tile(rs.context_features(context, n_ec), (strain.size, 1))])
    with torch.no_grad():
        force = module(torch.as_tensor(features, dtype=torch.float32),
                       torch.full((strain.size,), textile.width_m, dtype=torch.float32))
    return force.numpy().astype(float)


def train_and_evaluate(textiles: list[Textile], sigma_max: float, cfg: TrainRealConfig, n_ec: int, seed: int) -> RealRunResult:
    """Split by `seed`, train the MLP for cfg.epochs, evaluate on the unseen textiles."""
    quiet_lightning()
    pl.seed_everything(seed, workers=True, verbose=False)
    train_ids, test_ids = rs.split_textiles(textiles, seed, cfg.test_per_stitch)
    by_id = {t.sample_id: t for t in textiles}
    train, test = [by_id[i] for i in train_ids], [by_id[i] for i in test_ids]
    tensors = _tensors(rs.training_samples(train, n_ec))

    module = build_module(n_ec, cfg)
    module.fit_normalisers(*tensors)
    history = EpochHistory()
    trainer = pl.Trainer(
        max_epochs=cfg.epochs, accelerator="cpu", devices=1, logger=False, enable_checkpointing=False,
        enable_progress_bar=False, enable_model_summary=False, deterministic=True,
        callbacks=[history, EpochProgress(f"train_real n_ec {n_ec} seed {seed}")],
    )
    trainer.fit(module, train_dataloaders=batch_loader(tensors, cfg.batch_size, seed))
    module.eval()

    predictions: dict[str, list] = {}

    def model_predict(textile, context, target):
        force = predict_force(module, textile, context, target.step_strain, n_ec)
        predictions.setdefault(textile.sample_id, []).append((target.step_strain, target.step_force, force))
        return force

    per_textile = rs.per_textile_mse(test, model_predict)
    floor = rs.per_textile_mse(test, lambda x, c, t: rs.floor_force(t.step_strain, c, x.width_m))
    reference = None
    if n_ec > 0:
        reference = rs.per_textile_mse(
            test, lambda x, c, t: rs.ec_reference_force(t.step_strain, c, x.width_m, n_ec, sigma_max))
    return RealRunResult(
        n_ec=n_ec, seed=seed, train_textiles=train_ids, test_textiles=test_ids,
        force_mse=float(np.mean(list(per_textile.values()))), per_textile=per_textile,
        reference_mse=None if reference is None else float(np.mean(list(reference.values()))),
        reference_per_textile=reference,
        floor_mse=float(np.mean(list(floor.values()))), floor_per_textile=floor,
        same_trial_context=[t.sample_id for t in test if rs.test_pairs(t)[2]],
        train_loss=history.train_loss, module=module, predictions=predictions,
    )


def save_model(path, result: RealRunResult, cfg: TrainRealConfig) -> None:
    from elastic_context.io import save_torch_atomic

    save_torch_atomic(path, {"n_ec": result.n_ec, "seed": result.seed, "hidden": list(cfg.hidden), "lr": cfg.lr,
                             "state_dict": result.module.state_dict(), "test_textiles": result.test_textiles})


def load_model(path) -> tuple[RealForceModule, dict]:
    payload = torch.load(path, map_location="cpu", weights_only=True)
    n_ec = int(payload["n_ec"])
    module = build_module(n_ec, TrainRealConfig(hidden=tuple(payload["hidden"]), lr=float(payload["lr"])))
    module.load_state_dict(payload["state_dict"])
    module.eval()
    return module, payload
