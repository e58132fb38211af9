"""Rollout-robust training procedures for the EC-GNN, measured by studies/sim_design (`python -m studies.sim_design`).

`LeverModule` is the pipeline's SimForceModule with three levers the pipeline does not have:

- `noise_gamma` γ (MeshGraphNets): the displacement target corrects only the share γ of the input
  noise, x^{t+1} − x^t − γ·n, so 1 − γ of it stays in the target (γ = 1 is the pipeline's full
  correction; MeshGraphNets' cloth uses σ = 3 mm with γ = 0.1);
- `pushforward` k (Brandstetter et al. 2022): the input of a training step is the model's own
  rollout of u − 1 steps from the true state, without gradient through it, and the loss is that of
  the next step against the truth; u grows from 1 to k over the epochs (u = 1 + ⌊k·epoch/epochs⌋);
- `unroll` w: the loss is the mean one-step loss over a window of w steps rolled out on the model's
  own predictions, with gradient through the whole window.

Window and pushforward samples come from the training set that `fit_normalisers` receives (the
pipeline's one-step samples, textile after textile, `steps_per_textile` each): a sample whose
step t leaves room for the window in its textile starts one. Each training batch draws as many
window starts as the pipeline's batch holds, from the module's seeded generator, so a run still
takes one optimiser step per batch of the pipeline's loader. Targets are in the pipeline's units:
the displacement from the model's own position to the true next position, and the true force.
"""

from __future__ import annotations

import torch

from elastic_context.models.sim_module import SimForceModule


class LeverModule(SimForceModule):
    def __init__(self, *args, steps_per_textile: int, noise_gamma: float = 1.0, pushforward: int = 1,
                 unroll: int = 1, **kwargs):
        super().__init__(*args, **kwargs)
        if pushforward > 1 and unroll > 1:
            raise ValueError("LeverModule: pushforward and unroll are separate levers; set one of them")
        if not 0.0 <= noise_gamma <= 1.0 or pushforward < 1 or unroll < 1:
            raise ValueError(f"LeverModule: noise_gamma in [0, 1], pushforward ≥ 1, unroll ≥ 1 "
                             f"(got {noise_gamma}, {pushforward}, {unroll})")
        self.steps_per_textile = steps_per_textile
        self.noise_gamma, self.pushforward, self.unroll = noise_gamma, pushforward, unroll
        self.samples: tuple[torch.Tensor, ...] = ()

    def fit_normalisers(self, inputs, context, displacement, force) -> None:
        super().fit_normalisers(inputs, context, displacement, force)
        self.samples = (inputs, context, displacement, force)

    def with_position_noise(self, batch):
        if self.position_noise_m <= 0:
            return batch
        inputs, context, displacement, force = batch
        noise = self.position_noise_m * torch.randn(displacement.shape, generator=self.noise_generator,
                                                    dtype=displacement.dtype).to(displacement.device)
        noisy = inputs.clone()
        noisy[..., :3] += noise
        return noisy, context, displacement - self.noise_gamma * noise, force

    def unroll_at(self, epoch: int, epochs: int) -> int:
        """The window length of an epoch: `unroll`, or pushforward's u, 1 for the first 1/k of the epochs and k for the last."""
        if self.pushforward == 1:
            return self.unroll
        return min(self.pushforward, 1 + self.pushforward * epoch // epochs)

    def window_starts(self, count: int, length: int) -> torch.Tensor:
        """`count` sample indices whose step leaves `length` steps in its textile."""
        steps = self.steps_per_textile
        textiles = self.samples[0].shape[0] // steps
        textile = torch.randint(textiles, (count,), generator=self.noise_generator)
        step = torch.randint(steps - length + 1, (count,), generator=self.noise_generator)
        return textile * steps + step

    def step_batch(self, index: torch.Tensor, positions: torch.Tensor):
        """The one-step batch at samples `index`, from the model's `positions` instead of the true ones."""
        inputs, context, displacement, force = (t[index] for t in self.samples)
        true_next = inputs[..., :3] + displacement
        return torch.cat([positions, inputs[..., 3:]], dim=-1), context, true_next - positions, force

    def step_loss(self, predicted_displacement, predicted_force, displacement, force) -> torch.Tensor:
        """SimForceModule.model_step's loss, on outputs already computed (a window needs them twice)."""
        position_loss = torch.mean((predicted_displacement - self.displacement_norm(displacement)) ** 2)
        force_loss = torch.mean((predicted_force - self.force_norm(force.unsqueeze(-1)).squeeze(-1)) ** 2)
        return self.position_weight * position_loss + self.force_weight * force_loss

    def window_losses(self, start: torch.Tensor, length: int) -> list[torch.Tensor]:
        """The scored steps' losses of the windows beginning at samples `start`: every step of an unrolled
        window, with gradient through the model's own positions; pushforward's last step only, its input
        rolled out without gradient."""
        positions = self.samples[0][start][..., :3]
        losses = []
        for offset in range(length):
            inputs, context, displacement, force = self.step_batch(start + offset, positions)
            scored = self.pushforward == 1 or offset == length - 1
            with torch.set_grad_enabled(scored and torch.is_grad_enabled()):
                predicted_displacement, predicted_force = self.normalised_outputs(inputs, context)
            if scored:
                losses.append(self.step_loss(predicted_displacement, predicted_force, displacement, force))
            positions = positions + self.displacement_norm.inverse(predicted_displacement)
        return losses

    def training_step(self, batch, batch_idx):
        if self.pushforward == 1 and self.unroll == 1:
            return super().training_step(batch, batch_idx)
        length = self.unroll_at(self.current_epoch, self.trainer.max_epochs)
        loss = torch.stack(self.window_losses(self.window_starts(batch[0].shape[0], length), length)).mean()
        self.log("train/loss", loss, on_step=False, on_epoch=True, batch_size=batch[0].shape[0])
        return loss
