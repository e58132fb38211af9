"""Train one (variant, seed) EC-GNN on the simulated textiles and evaluate the force-forecasting
rollout on unseen textiles: pure library, no tracking here.

Rollout (paper Table I): from the first graph of a test textile, the model is applied to its own
predicted positions for every action; per textile, force MSE [N²] over the steps and graph MSE
[m²] (mean squared node-position error over nodes, coordinates and steps).

Model selection (`train_sim.selection`): the weights kept are those of the epoch with the lowest
`rollout` force MSE over the validation textiles (what Table I scores), or the lowest one-step
validation loss (`one_step`, the paper's usual criterion). One-step loss keeps improving while
rollouts get worse (studies/sim_design), which is why `rollout` is the default.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field
from functools import partial

import numpy as np
import pytorch_lightning as pl
import torch

from elastic_context.config import TrainSimConfig, variant_n_ec
from elastic_context.data import sim_graphs as sg
from elastic_context.errors import DataError
from elastic_context.io import load_state_dict_or_fail, load_torch_payload, save_torch_atomic
from elastic_context.models.fused import numerics
from elastic_context.models.gnn import ECGraphNet
from elastic_context.models.sim_module import SimForceModule
from elastic_context.stats.describe import sample_std
from elastic_context.tracking.mlflow_runs import now_ms
from elastic_context.training.batches import EpochSink, batch_loader, float32_tensors, make_trainer, quiet_lightning
from elastic_context.training.flat_parameters import FlatAdam
from elastic_context.training.progress import EpochProgress


SELECTION_METRIC = {"rollout": "val/rollout_force_mse", "one_step": "val/loss"}


class BestValidation(pl.Callback):
    """Keeps the weights of the best validation epoch (in memory) and the per-epoch history.

    Not Lightning's ModelCheckpoint: selection is by a validation *rollout*, computed here after
    the epochs that need it, and the best weights (plus the schedule's milestones) stay in memory
    instead of a checkpoint file per improvement; the stage saves the kept weights once.

    `rollout_textiles`: validation textiles rolled out after every `rollout_every`-th epoch and
    the last (their force and graph MSE join that epoch's history as val/rollout_force_mse and
    val/rollout_graph_mse). `criterion`: the history key whose minimum selects the weights, among
    the epochs that have it. `milestones`: epoch counts at which to keep a
    copy of the best-so-far weights as well, i.e. what a run with `max_epochs = milestone` would
    have kept (used to measure the schedule). `on_epoch(epoch, metrics, ended_ms)` receives each
    epoch's row of the history as it ends (a live MLflow run's `log_epoch`)."""

    def __init__(self, criterion: str = "val/loss", rollout_textiles: list[sg.SimTextile] = (), variant: str = "",
                 milestones: tuple[int, ...] = (), rollout_every: int = 1,
                 on_epoch: EpochSink | None = None):
        self.criterion, self.rollout_textiles, self.variant = criterion, list(rollout_textiles), variant
        self.rollout_every = rollout_every
        self.best_loss, self.best_state, self.best_epoch = float("inf"), None, -1
        self.history: list[dict[str, float]] = []
        self.on_epoch = on_epoch
        self.milestones = set(milestones)
        self.at_milestone: dict[int, tuple[int, dict]] = {}  # epochs → (best epoch, weights)

    def on_train_epoch_end(self, trainer, pl_module):  # runs after the epoch's validation
        metrics = {k: float(v) for k, v in trainer.callback_metrics.items()}
        epochs_done = trainer.current_epoch + 1
        if self.rollout_textiles and (epochs_done % self.rollout_every == 0 or epochs_done == trainer.max_epochs):
            metrics.update(rollout_scores(pl_module, self.rollout_textiles, self.variant, prefix="val/rollout_"))
        self.history.append(metrics)
        if self.on_epoch is not None:
            self.on_epoch(trainer.current_epoch, metrics, now_ms())
        if self.criterion in metrics and metrics[self.criterion] < self.best_loss:
            self.best_loss, self.best_epoch = metrics[self.criterion], trainer.current_epoch
            self.best_state = copy.deepcopy(pl_module.state_dict())
        if trainer.current_epoch + 1 in self.milestones:
            self.at_milestone[trainer.current_epoch + 1] = (self.best_epoch, self.best_state)


@dataclass
class SimRunResult:
    variant: str
    seed: int
    train_ks: list[float]
    val_ks: list[float]
    test_ks: list[float]
    force_mse: dict[float, float]  # rollout, per test textile [N²]
    graph_mse: dict[float, float]  # rollout, per test textile [m²]
    one_step_force_mse: float
    best_epoch: int
    history: list[dict[str, float]] = field(default_factory=list)
    forecasts: dict[float, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)  # k → (true, predicted)
    module: SimForceModule | None = None
    numerics: dict[str, str] = field(default_factory=dict)  # the arithmetic it ran on (models/fused.numerics)

    def aggregate(self) -> dict[str, float]:
        force, graph = np.array(list(self.force_mse.values())), np.array(list(self.graph_mse.values()))
        return {"force_mse_mean": float(force.mean()), "force_mse_std": sample_std(force),
                "graph_mse_mean": float(graph.mean()), "graph_mse_std": sample_std(graph)}


@torch.no_grad()
def rollout_many(module: SimForceModule, textiles: list[sg.SimTextile], variant: str) -> tuple[np.ndarray, np.ndarray]:
    """(predicted positions (N, T + 1, V, 3), predicted forces (N, T)) of N textiles rolled out side
    by side (one batch per step), each fed back on its own predictions. The model runs on its own
    device (`module.device`); positions are fed back in float64 on the CPU."""
    device = module.device
    c = torch.as_tensor(np.stack([sg.context(t, variant) for t in textiles]), dtype=torch.float32, device=device)
    positions = [np.stack([t.positions[0] for t in textiles])]
    forces = []
    for step in range(textiles[0].actions.shape[0]):
        inputs = np.stack([sg.node_inputs(positions[-1][i], t.actions[step], t.grasped) for i, t in enumerate(textiles)])
        displacement, force = module.predict(torch.as_tensor(inputs, dtype=torch.float32, device=device), c)
        positions.append(positions[-1] + displacement.cpu().numpy().astype(float))
        forces.append(force.cpu().numpy().astype(float))
    return np.stack(positions, axis=1), np.stack(forces, axis=1)


def rollout(module: SimForceModule, textile: sg.SimTextile, variant: str) -> tuple[np.ndarray, np.ndarray]:
    """(predicted positions (T + 1, V, 3), predicted force (T,)) of one textile."""
    positions, forces = rollout_many(module, [textile], variant)
    return positions[0], forces[0]


def rollout_errors(module, textiles: list[sg.SimTextile], variant: str):
    """Per textile: rollout force MSE [N²], graph MSE [m²], and the predicted forces."""
    positions, forces = rollout_many(module, textiles, variant)
    true_force = np.stack([t.force[1:] for t in textiles])
    true_positions = np.stack([t.positions[1:] for t in textiles])
    force_mse = np.mean((forces - true_force) ** 2, axis=1)
    graph_mse = np.mean((positions[:, 1:] - true_positions) ** 2, axis=(1, 2, 3))
    return force_mse, graph_mse, forces


def rollout_scores(module, textiles: list[sg.SimTextile], variant: str, prefix: str) -> dict[str, float]:
    force_mse, graph_mse, _ = rollout_errors(module, textiles, variant)
    return {f"{prefix}force_mse": float(force_mse.mean()), f"{prefix}graph_mse": float(graph_mse.mean())}


@dataclass
class FittedModel:
    module: SimForceModule
    by_k: dict[float, sg.SimTextile]
    train_ks: list[float]
    val_ks: list[float]
    test_ks: list[float]
    best: BestValidation


def fit(textiles: list[sg.SimTextile], cfg: TrainSimConfig, variant: str, seed: int,
        milestones: tuple[int, ...] = (), on_epoch: EpochSink | None = None,
        splits: tuple[list[float], list[float], list[float]] | None = None, label: str = "train_sim") -> FittedModel:
    """Train on the seed's training textiles; the module ends with the best validation weights.
    `on_epoch` receives each epoch's metrics as it ends (`BestValidation`). `splits`: (train, val,
    test) lists of k in place of the seed's cross-validation split (an inner fold of it); `label`
    leads its progress bar."""
    quiet_lightning()
    pl.seed_everything(seed, workers=True, verbose=False)
    by_k = {t.k: t for t in textiles}
    train_ks, val_ks, test_ks = splits or sg.split_textiles(sorted(by_k), seed, cfg.folds, cfg.val_textiles)
    train = float32_tensors(*sg.one_step_arrays([by_k[k] for k in train_ks], variant))
    val = float32_tensors(*sg.one_step_arrays([by_k[k] for k in val_ks], variant))

    oracle_width = len(textiles[0].oracle_values())
    network = ECGraphNet(sg.context_width(variant, oracle_width), hidden=cfg.hidden, steps=cfg.message_steps)
    edge_index = torch.as_tensor(textiles[0].edges)
    # FlatAdam: one buffer and one kernel per step, the same numbers as Adam
    module = SimForceModule(network, edge_index, context_dim=train[1].shape[1], optimizer=partial(FlatAdam, lr=cfg.lr),
                            position_weight=cfg.position_weight, force_weight=cfg.force_weight,
                            position_noise_m=cfg.position_noise_m, noise_seed=seed)
    module.fit_normalisers(*train)
    best = BestValidation(SELECTION_METRIC[cfg.selection], [by_k[k] for k in val_ks], variant, milestones,
                          cfg.val_rollout_every, on_epoch)
    trainer = make_trainer(cfg.epochs, "train_sim.accelerator", cfg.accelerator,
                           [best, EpochProgress(f"{label} {variant} seed {seed}")])
    trainer.fit(module, train_dataloaders=batch_loader(train, cfg.batch_size, seed),
                val_dataloaders=batch_loader(val, max(len(val[0]), 1), seed))
    module.load_state_dict(best.best_state)
    module.eval()
    return FittedModel(module, by_k, train_ks, val_ks, test_ks, best)


def evaluate(fitted: FittedModel, variant: str, seed: int) -> SimRunResult:
    """The force-forecasting rollout and one-step errors on the test textiles, in physical units."""
    module, by_k, test_ks = fitted.module, fitted.by_k, fitted.test_ks
    force_errors, graph_errors, predicted = rollout_errors(module, [by_k[k] for k in test_ks], variant)
    force_mse = {k: float(e) for k, e in zip(test_ks, force_errors)}
    graph_mse = {k: float(e) for k, e in zip(test_ks, graph_errors)}
    forecasts = {k: (by_k[k].force[1:], forces) for k, forces in zip(test_ks, predicted)}
    test = float32_tensors(*sg.one_step_arrays([by_k[k] for k in test_ks], variant))
    with torch.no_grad():
        _, one_step_force = module.predict(test[0].to(module.device), test[1].to(module.device))
    one_step_force = one_step_force.cpu()
    return SimRunResult(
        variant=variant, seed=seed, train_ks=fitted.train_ks, val_ks=fitted.val_ks, test_ks=test_ks,
        force_mse=force_mse, graph_mse=graph_mse,
        one_step_force_mse=float(torch.mean((one_step_force - test[3]) ** 2)),
        best_epoch=fitted.best.best_epoch, history=fitted.best.history, forecasts=forecasts, module=module,
        numerics=numerics(module.network.uses_kernel(torch.empty(0, device=module.device))))


def train_and_evaluate(textiles: list[sg.SimTextile], cfg: TrainSimConfig, variant: str, seed: int,
                       on_epoch: EpochSink | None = None) -> SimRunResult:
    return evaluate(fit(textiles, cfg, variant, seed, on_epoch=on_epoch), variant, seed)


def save_model(path, result: SimRunResult, cfg: TrainSimConfig) -> None:
    """The run's kept weights with what rebuilds them and which textiles it saw (`load_model`). A
    plain dict of tensors and values, not a Lightning checkpoint: it loads with weights_only=True
    and is byte-identical run to run."""
    save_torch_atomic(path, {"variant": result.variant, "seed": result.seed, "n_ec": variant_n_ec(result.variant),
                             "hidden": cfg.hidden, "message_steps": cfg.message_steps,
                             "state_dict": result.module.state_dict(), "train_ks": result.train_ks,
                             "val_ks": result.val_ks, "test_ks": result.test_ks})


MODEL_KEYS = ("variant", "seed", "hidden", "message_steps", "state_dict", "train_ks")
RERUN = "rerun `dvc repro train_sim`"


def load_model(path) -> tuple[SimForceModule, dict]:
    """A saved train_sim model, ready to predict, and its checkpoint's metadata; DataError naming
    the file when it is not one of this version."""
    payload = load_torch_payload(path, MODEL_KEYS, RERUN)
    state = payload["state_dict"]
    if "edge_index" not in state or "context_norm.mean" not in state:
        raise DataError(f"{path}: not a model of this version (its weights lack the mesh or the context normaliser); {RERUN}")
    width = state["context_norm.mean"].numel()  # what the run's textiles gave (sg.context_width)
    network = ECGraphNet(width, hidden=int(payload["hidden"]), steps=int(payload["message_steps"]))
    module = SimForceModule(network, state["edge_index"], context_dim=width)
    load_state_dict_or_fail(module, state, path, RERUN)
    module.eval()
    return module, payload
