"""LightningModule for the real-world force forecaster: [strain, log EC] → line stress → force."""

from __future__ import annotations

import pytorch_lightning as pl
import torch
from torch import nn

from elastic_context.models.mlp import Standardizer


class RealForceModule(pl.LightningModule):
    """The network is passed in; inputs and the stress target are standardised with stored,
    training-split statistics, and the loss is the force MSE scaled by the training force spread
    (so the training objective is the reported metric, in a well-conditioned unit).

    Batches are (features (B, F), force (B,) [N], width (B,) [m]).
    """

    def __init__(self, network: nn.Module, n_features: int, lr: float):
        super().__init__()
        self.network = network
        self.lr = lr
        self.input_norm = Standardizer(n_features)
        self.stress_norm = Standardizer(1)
        self.register_buffer("force_scale", torch.ones(()))

    @torch.no_grad()
    def fit_normalisers(self, features: torch.Tensor, force: torch.Tensor, width: torch.Tensor) -> None:
        self.input_norm.fit(features)
        self.stress_norm.fit((force / width).unsqueeze(-1))
        self.force_scale.copy_(force.std(unbiased=False).clamp_min(1e-9))

    def forward(self, features: torch.Tensor, width: torch.Tensor) -> torch.Tensor:
        """Force [N], shape (B,)."""
        stress = self.stress_norm.inverse(self.network(self.input_norm(features))).squeeze(-1)  # (B,) [N/m]
        return stress * width

    def model_step(self, batch) -> tuple[torch.Tensor, torch.Tensor]:
        features, force, width = batch
        predicted = self(features, width)
        loss = torch.mean(((predicted - force) / self.force_scale) ** 2)
        return loss, torch.mean((predicted - force) ** 2)

    def training_step(self, batch, batch_idx):
        loss, _ = self.model_step(batch)  # one log call per step: Lightning's logging costs ~1 ms per call
        self.log("train/loss", loss, on_step=False, on_epoch=True, batch_size=batch[0].shape[0])
        return loss

    def test_step(self, batch, batch_idx):
        loss, mse = self.model_step(batch)
        self.log("test/loss", loss, batch_size=batch[0].shape[0])
        self.log("test/force_mse", mse, batch_size=batch[0].shape[0])

    def configure_optimizers(self):
        return torch.optim.Adam(self.parameters(), lr=self.lr, fused=True)  # one kernel per step, not per tensor
