"""What both training loops share: batches from resident tensors, the accelerator, a quiet Lightning and
the one Trainer they train with."""

from __future__ import annotations

import logging
import warnings
from typing import Callable

import numpy as np
import pytorch_lightning as pl
import torch
from torch.utils.data import DataLoader, Dataset, Sampler

from elastic_context.errors import ConfigError

# Receives each epoch's metrics as the epoch ends: (epoch, name → value, when it ended in epoch ms).
EpochSink = Callable[[int, dict[str, float], int], None]


class ResidentBatches(Dataset):
    """Tensors kept in memory; indexed by a whole batch of indices at once (no per-sample collate)."""

    def __init__(self, *tensors: torch.Tensor):
        self.tensors = tensors

    def __len__(self) -> int:
        return self.tensors[0].shape[0]

    def __getitem__(self, index):
        return tuple(t[index] for t in self.tensors)


class ShuffledIndexBatches(Sampler):
    """Index tensors of a seeded permutation, `batch_size` at a time: one tensor index per batch
    instead of a Python list of ints (which costs milliseconds per batch at these sizes)."""

    def __init__(self, size: int, batch_size: int, seed: int):
        self.size, self.batch_size = size, batch_size
        self.generator = torch.Generator().manual_seed(seed)

    def __len__(self) -> int:
        return -(-self.size // self.batch_size)

    def __iter__(self):
        order = torch.randperm(self.size, generator=self.generator)
        yield from torch.split(order, self.batch_size)


def float32_tensors(*arrays, device=None) -> tuple[torch.Tensor, ...]:
    """Arrays as float32 tensors (on `device`): what both trainers feed their modules."""
    return tuple(torch.as_tensor(np.asarray(a, dtype=np.float32), device=device) for a in arrays)


def batch_loader(tensors: tuple[torch.Tensor, ...], batch_size: int, seed: int) -> DataLoader:
    dataset = ResidentBatches(*tensors)
    return DataLoader(dataset, sampler=ShuffledIndexBatches(len(dataset), batch_size, seed), batch_size=None)


def quiet_lightning() -> None:
    for name in ("pytorch_lightning", "lightning.pytorch", "lightning_fabric"):
        logging.getLogger(name).setLevel(logging.ERROR)
    warnings.filterwarnings("ignore", ".*does not have many workers.*")
    warnings.filterwarnings("ignore", ".*LeafSpec.*")


def lightning_accelerator(key: str, accelerator: str) -> str:
    """Lightning's name for a params accelerator (`cpu`, `cuda`); asking for CUDA where there is none
    is an error naming the key, before anything is trained."""
    if accelerator != "cuda":
        return "cpu"
    if not torch.cuda.is_available():
        raise ConfigError(f"{key}: 'cuda' is not available on this machine (torch.cuda.is_available() is False); "
                          "allowed here: cpu")
    return "gpu"


def make_trainer(max_epochs: int, accelerator_key: str, accelerator: str, callbacks: list[pl.Callback]) -> pl.Trainer:
    """The Trainer of every run: deterministic, silent (progress comes from the callbacks), no
    Lightning logger or checkpoints (runs are tracked and saved by the stages), no sanity check."""
    return pl.Trainer(max_epochs=max_epochs, accelerator=lightning_accelerator(accelerator_key, accelerator), devices=1,
                      logger=False, enable_checkpointing=False, enable_progress_bar=False, enable_model_summary=False,
                      deterministic=True, callbacks=callbacks, num_sanity_val_steps=0)
