"""The real runs' epoch loop trains what Lightning's Trainer trains, bit for bit."""

import pytest
import pytorch_lightning as pl
import torch

from elastic_context.data import real_samples as rs
from elastic_context.errors import ConfigError
from elastic_context.training.batches import batch_loader, make_trainer, quiet_lightning
from elastic_context.training.epoch_loop import device_for, fit_epochs
from elastic_context.training.real import build_module


def batches(n_features: int, seed: int = 0):
    """Three batches an epoch (the last one short): the epoch's loss is a weighted mean."""
    generator = torch.Generator().manual_seed(seed)
    features = torch.rand(20, n_features, generator=generator)
    width = torch.full((20,), 0.05)
    base = torch.rand(20, generator=generator)
    force = (features.sum(dim=1) + base) * width
    return batch_loader((features, force, width, base), 8, seed)


def trained(model: str, use_trainer: bool) -> tuple[list[torch.Tensor], list[float]]:
    quiet_lightning()
    pl.seed_everything(0, workers=True, verbose=False)
    module = build_module(model, 2, [8, 8], 0.01, 180.0)
    loader = batches(rs.n_features(model, 2))
    module.fit_normalisers(*loader.dataset.tensors[:3], loader.dataset.tensors[0][:, 0])
    losses: list[float] = []
    if use_trainer:
        class Logged(type(module)):  # the step as a Trainer logs it
            def training_step(self, batch, batch_idx):
                loss = self.model_step(batch)[0]
                self.log("train/loss", loss, on_step=False, on_epoch=True, batch_size=batch[0].shape[0])
                return loss

        class Losses(pl.Callback):
            def on_train_epoch_end(self, trainer, pl_module):
                losses.append(float(trainer.callback_metrics["train/loss"]))

        module.__class__ = Logged
        make_trainer(6, "train_real.accelerator", "cpu", [Losses()]).fit(module, train_dataloaders=loader)
    else:
        fit_epochs(module, loader, 6, torch.device("cpu"), [lambda epoch, metrics: losses.append(metrics["train/loss"])])
    return [p.detach().clone() for p in module.parameters()], losses


@pytest.mark.parametrize("model", ["mlp", "ec_curve"])
def test_the_loop_gives_the_trainers_weights_and_epoch_losses_exactly(model):
    loop_weights, loop_losses = trained(model, use_trainer=False)
    trainer_weights, trainer_losses = trained(model, use_trainer=True)
    assert len(loop_losses) == 6 and loop_losses == trainer_losses
    assert all(torch.equal(a, b) for a, b in zip(loop_weights, trainer_weights))
    assert loop_losses[-1] < loop_losses[0]


def test_every_listener_hears_each_epoch_in_order():
    module = build_module("mlp", 0, [4], 0.01, 180.0)
    heard = []
    fit_epochs(module, batches(1), 3, torch.device("cpu"), [lambda e, m: heard.append(("a", e)),
                                                          lambda e, m: heard.append(("b", e, sorted(m)))])
    assert heard == [("a", 0), ("b", 0, ["train/loss"]), ("a", 1), ("b", 1, ["train/loss"]),
                     ("a", 2), ("b", 2, ["train/loss"])]


def test_cuda_where_there_is_none_names_the_key(monkeypatch):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    assert device_for("train_real.accelerator", "cpu") == torch.device("cpu")
    with pytest.raises(ConfigError, match="train_real.accelerator"):
        device_for("train_real.accelerator", "cuda")
