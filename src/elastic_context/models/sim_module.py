"""LightningModule for the simulated textiles: one-step graph dynamics and force, physical units out.

The network (an ECGraphNet) and the optimiser (a callable: parameters → torch Optimizer) are passed in. Inputs, contexts and both targets are standardised
with stored training-split statistics (`Standardizer` buffers, saved with the model), so
`predict` takes and returns physical units (m, N). Batches are resident tensors of graphs that
share one topology: (inputs (B, V, 7), context (B, C), displacement (B, V, 3), force (B,)).

Training noise (GNS, MeshGraphNets): with `position_noise_m` > 0 every training batch sees its
input positions perturbed by N(0, σ²) per coordinate, and the displacement target is corrected
to x^{t+1} − x̃^t, so the model learns to pull a drifted state back. A rollout feeds the model its
own slightly wrong positions; without noise it has only ever seen exact ones. The noise is drawn
from the module's own generator (seeded), never from global RNG state.
"""

from __future__ import annotations

from typing import Callable

import pytorch_lightning as pl
import torch

from elastic_context.models.gnn import ECGraphNet
from elastic_context.models.graph_inputs import NODE_INPUT
from elastic_context.models.mlp import Standardizer


class SimForceModule(pl.LightningModule):
    def __init__(self, network: ECGraphNet, edge_index: torch.Tensor, context_dim: int,
                 optimizer: Callable[..., torch.optim.Optimizer] | None = None, position_weight: float = 1.0, force_weight: float = 1.0, position_noise_m: float = 0.0,
                 noise_seed: int = 0):
        super().__init__()
        self.network = network
        self.optimizer = optimizer
        self.position_weight, self.force_weight = position_weight, force_weight
        self.position_noise_m = position_noise_m
        self.noise_generator = torch.Generator().manual_seed(noise_seed)
        self.register_buffer("edge_index", edge_index.long())
        self.input_norm = Standardizer(NODE_INPUT)
        self.context_norm = Standardizer(context_dim)
        self.displacement_norm = Standardizer(3)
        self.force_norm = Standardizer(1)

    @torch.no_grad()
    def fit_normalisers(self, inputs, context, displacement, force) -> None:
        self.input_norm.fit(inputs)
        self.context_norm.fit(context)
        self.displacement_norm.fit(displacement)
        self.force_norm.fit(force.unsqueeze(-1))

    def normalised_outputs(self, inputs, context):
        return self.network(self.input_norm(inputs), self.edge_index, self.context_norm(context))

    def predict(self, inputs: torch.Tensor, context: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Physical units: inputs (B, V, 7) [m], context (B, C) → displacement (B, V, 3) [m], force (B,) [N]."""
        displacement, force = self.normalised_outputs(inputs, context)
        return self.displacement_norm.inverse(displacement), self.force_norm.inverse(force.unsqueeze(-1)).squeeze(-1)

    def model_step(self, batch):
        inputs, context, displacement, force = batch
        predicted_displacement, predicted_force = self.normalised_outputs(inputs, context)
        position_loss = torch.mean((predicted_displacement - self.displacement_norm(displacement)) ** 2)
        force_loss = torch.mean((predicted_force - self.force_norm(force.unsqueeze(-1)).squeeze(-1)) ** 2)
        loss = self.position_weight * position_loss + self.force_weight * force_loss
        force_mse = torch.mean((self.force_norm.inverse(predicted_force.unsqueeze(-1)).squeeze(-1) - force) ** 2)
        return loss, force_mse

    def with_position_noise(self, batch):
        """The batch with noisy input positions and the displacement target that undoes the noise."""
        if self.position_noise_m <= 0:
            return batch
        inputs, context, displacement, force = batch
        noise = self.position_noise_m * torch.randn(displacement.shape, generator=self.noise_generator,
                                                    dtype=displacement.dtype).to(displacement.device)  # CPU stream
        noisy = inputs.clone()
        noisy[..., :3] += noise
        return noisy, context, displacement - noise, force

    def training_step(self, batch, batch_idx):
        loss, _ = self.model_step(self.with_position_noise(batch))
        self.log("train/loss", loss, on_step=False, on_epoch=True, batch_size=batch[0].shape[0])
        return loss

    def validation_step(self, batch, batch_idx):
        loss, force_mse = self.model_step(batch)
        self.log("val/loss", loss, on_epoch=True, batch_size=batch[0].shape[0])
        self.log("val/force_mse", force_mse, on_epoch=True, batch_size=batch[0].shape[0])

    def configure_optimizers(self):
        if self.optimizer is None:
            raise RuntimeError("SimForceModule: no optimiser was passed in (a loaded model only predicts)")
        return self.optimizer(self.parameters())
