"""The real-textile runs' training loop: Lightning's automatic optimisation, without the Trainer.

A real run fits a 2×8 MLP for 1000 full-batch epochs. The Trainer's bookkeeping around each step
(hooks, batch transfer, metric logging) costs more than the step itself: a fit takes 2.15× as long
under the Trainer (benchmarks/README.md, "train_real's epoch loop"). This loop runs what the Trainer runs for one
optimiser and no validation, in its order: per batch zero_grad(set_to_none), `training_step`,
backward, step; the epoch's loss is the batch-size-weighted mean Lightning's `self.log(...,
on_epoch=True)` computes, in float32. The weights and losses are the Trainer's, bit for bit
(tests/test_epoch_loop.py).
"""

from __future__ import annotations

from typing import Callable, Sequence

import pytorch_lightning as pl
import torch
from torch.utils.data import DataLoader

from elastic_context.training.batches import lightning_accelerator

# Told each epoch's metrics as it ends: (epoch, name → value).
EpochListener = Callable[[int, dict[str, float]], None]


def device_for(accelerator_key: str, accelerator: str) -> torch.device:
    """The params accelerator's device; CUDA where there is none is an error naming the key."""
    return torch.device("cuda" if lightning_accelerator(accelerator_key, accelerator) == "gpu" else "cpu")


def fit_epochs(module: pl.LightningModule, batches: DataLoader, epochs: int, device: torch.device,
               listeners: Sequence[EpochListener] = ()) -> None:
    """Train `module` for `epochs` over `batches`; each listener hears every epoch's `train/loss`."""
    module.to(device)
    module.train()
    optimizer = module.configure_optimizers()
    for epoch in range(epochs):
        weighted, count = torch.zeros((), device=device), torch.zeros((), device=device)
        for index, batch in enumerate(batches):
            batch = tuple(tensor.to(device) for tensor in batch)
            optimizer.zero_grad(set_to_none=True)
            loss = module.training_step(batch, index)
            loss.backward()
            optimizer.step()
            size = batch[0].shape[0]
            weighted, count = weighted + loss.detach() * size, count + size
        metrics = {"train/loss": float(weighted / count)}
        for listener in listeners:
            listener(epoch, metrics)
