"""LightningModule for the real-world force forecasters: inputs → line stress → force."""

from __future__ import annotations

from typing import Callable

import pytorch_lightning as pl
import torch
from torch import nn

from elastic_context.models.mlp import Standardizer

BEYOND_RANGE = ("free", "hold", "fade", "base", "plateau")  # what ec_curve's correction does past its training range


class RealForceModule(pl.LightningModule):
    """The network and the optimiser (a callable: parameters → torch Optimizer) are passed in; inputs are standardised with stored, training-split statistics,
    and the loss is the force MSE scaled by the training force spread (so the training objective is
    the reported metric, in a well-conditioned unit).

    Two readings of the network's output:
    - `residual_scale=None` (the paper's MLP): the standardised stress itself.
    - `residual_scale=σ_max` (`ec_curve`): a correction of the batch's base stress,
      stress = base + c(u), c(u) = σ_max · u · network(u), where u = features[:, 0] is the relative
      strain; the factor u keeps the prediction zero at zero strain.

    `train_range` stores the [min, max] of the range variable u over the training samples (fitted
    with the normalisers). Past its max, `beyond` says what the correction does where it has never
    seen data: `free` evaluates the network there; `hold` keeps c at its value at the max (bounded,
    continuous; the base's own slope continues); `fade` takes a negative edge value to zero
    linearly over `fade_width` in u and holds a positive one, so that the forecast returns towards
    its base curve without ever softening (the base is monotone); `base` drops the correction
    there, so the forecast is its no-learning base curve (with the end-tangent tail, the monotone
    cubic itself); `plateau` drops it too, and `training.real.RealForecaster.predict` then keeps
    the forecast from falling below its value at the range's edge. Within the range all five are the same
    function, so training is too.

    Batches are (features (B, F), force (B,) [N], width (B,) [m], base stress (B,) [N/m]).
    """

    def __init__(self, network: nn.Module, n_features: int, optimizer: Callable[..., torch.optim.Optimizer],
                 residual_scale: float | None = None, beyond: str = "free", fade_width: float = 1.0):
        super().__init__()
        if beyond not in BEYOND_RANGE:
            raise ValueError(f"beyond {beyond!r}: allowed {', '.join(BEYOND_RANGE)}")
        self.network = network
        self.optimizer = optimizer
        self.residual_scale = residual_scale
        self.beyond = beyond
        self.fade_width = fade_width
        self.input_norm = Standardizer(n_features)
        self.stress_norm = Standardizer(1)
        self.register_buffer("force_scale", torch.ones(()))
        # float64: the range is compared with float64 frames when forecasts are scored
        self.register_buffer("train_range", torch.tensor([0.0, float("inf")], dtype=torch.float64))

    @torch.no_grad()
    def fit_normalisers(self, features: torch.Tensor, force: torch.Tensor, width: torch.Tensor,
                        relative_strain: torch.Tensor) -> None:
        self.input_norm.fit(features)
        self.stress_norm.fit((force / width).unsqueeze(-1))
        self.force_scale.copy_(force.std(unbiased=False).clamp_min(1e-9))
        self.train_range.copy_(torch.stack([relative_strain.min(), relative_strain.max()]))

    def forward(self, features: torch.Tensor, width: torch.Tensor, base: torch.Tensor) -> torch.Tensor:
        """Force [N], shape (B,)."""
        if self.residual_scale is None:
            output = self.network(self.input_norm(features)).squeeze(-1)
            stress = self.stress_norm.inverse(output.unsqueeze(-1)).squeeze(-1)  # (B,) [N/m]
        else:
            stress = base + self.correction(features)
        return stress * width

    def correction(self, features: torch.Tensor) -> torch.Tensor:
        """ec_curve's c(u) [N/m], (B,); features = u, (B, 1)."""
        u = features[:, 0]
        if self.beyond != "free":
            features = torch.minimum(features, self.train_range[1])  # the inputs within the range, unchanged
        correction = self.residual_scale * features[:, 0] * self.network(self.input_norm(features)).squeeze(-1)
        if self.beyond == "fade":
            fade = torch.clamp(1.0 - (u - self.train_range[1]) / self.fade_width, 0.0, 1.0)
            # a positive correction is held: fading it would make the force fall as the strain grows
            correction = torch.where(correction > 0, correction, correction * fade)
        if self.beyond in ("base", "plateau"):
            correction = torch.where(u <= self.train_range[1], correction, torch.zeros_like(correction))
        return correction

    def model_step(self, batch) -> tuple[torch.Tensor, torch.Tensor]:
        features, force, width, base = batch
        predicted = self(features, width, base)
        loss = torch.mean(((predicted - force) / self.force_scale) ** 2)
        return loss, torch.mean((predicted - force) ** 2)

    def training_step(self, batch, batch_idx):
        """The step's loss; the loop that drives it (training/epoch_loop.py) logs the epoch's mean."""
        return self.model_step(batch)[0]

    def configure_optimizers(self):
        return self.optimizer(self.parameters())
