"""LightningModule for the real-world force forecasters: inputs → line stress → force."""

from __future__ import annotations

from typing import Callable

import pytorch_lightning as pl
import torch
from torch import nn

from elastic_context.models.mlp import Standardizer


class RealForceModule(pl.LightningModule):
    """The network and the optimiser (a callable: parameters → torch Optimizer) are passed in; inputs are standardised with stored, training-split statistics,
    and the loss is the force MSE scaled by the training force spread (so the training objective is
    the reported metric, in a well-conditioned unit).

    Two readings of the network's output:
    - `residual_scale=None` (the paper's MLP): the standardised stress itself.
    - `residual_scale=σ_max` (`ec_curve`): a correction of the batch's base stress,
      stress = base + σ_max · u · network(u), where u = features[:, 0] is the relative strain; the
      factor u keeps the prediction zero at zero strain.

    Batches are (features (B, F), force (B,) [N], width (B,) [m], base stress (B,) [N/m]).
    """

    def __init__(self, network: nn.Module, n_features: int, optimizer: Callable[..., torch.optim.Optimizer],
                 residual_scale: float | None = None):
        super().__init__()
        self.network = network
        self.optimizer = optimizer
        self.residual_scale = residual_scale
        self.input_norm = Standardizer(n_features)
        self.stress_norm = Standardizer(1)
        self.register_buffer("force_scale", torch.ones(()))

    @torch.no_grad()
    def fit_normalisers(self, features: torch.Tensor, force: torch.Tensor, width: torch.Tensor) -> None:
        self.input_norm.fit(features)
        self.stress_norm.fit((force / width).unsqueeze(-1))
        self.force_scale.copy_(force.std(unbiased=False).clamp_min(1e-9))

    def forward(self, features: torch.Tensor, width: torch.Tensor, base: torch.Tensor) -> torch.Tensor:
        """Force [N], shape (B,)."""
        output = self.network(self.input_norm(features)).squeeze(-1)
        if self.residual_scale is None:
            stress = self.stress_norm.inverse(output.unsqueeze(-1)).squeeze(-1)  # (B,) [N/m]
        else:
            stress = base + self.residual_scale * features[:, 0] * output
        return stress * width

    def model_step(self, batch) -> tuple[torch.Tensor, torch.Tensor]:
        features, force, width, base = batch
        predicted = self(features, width, base)
        loss = torch.mean(((predicted - force) / self.force_scale) ** 2)
        return loss, torch.mean((predicted - force) ** 2)

    def training_step(self, batch, batch_idx):
        loss, _ = self.model_step(batch)  # one log call per step: Lightning's logging costs ~1 ms per call
        self.log("train/loss", loss, on_step=False, on_epoch=True, batch_size=batch[0].shape[0])
        return loss

    def configure_optimizers(self):
        return self.optimizer(self.parameters())
