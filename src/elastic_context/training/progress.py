"""Progress of a training run: a per-epoch bar with an ETA on stderr.

The bar is tqdm's, hidden when stderr is not a terminal (tqdm's `disable=None`), so logs and CI
output stay clean; it never touches what is trained or written.
"""

from __future__ import annotations

import sys

import pytorch_lightning as pl
from tqdm import tqdm


class EpochProgress(pl.Callback):
    """A bar over the run's epochs; its postfix shows the latest training (and validation) loss. A
    Trainer drives it through its hooks; a loop without one (training/epoch_loop.py) calls `start`,
    `epoch_ended` and `close`."""

    def __init__(self, description: str, file=None, disable: bool | None = None, **tqdm_options):
        self.description, self.file, self.disable, self.tqdm_options = description, file, disable, tqdm_options
        self.bar = None

    def start(self, epochs: int) -> None:
        self.bar = tqdm(total=epochs, desc=self.description, unit="epoch", file=self.file or sys.stderr,
                        disable=self.disable, leave=False, dynamic_ncols=True, **self.tqdm_options)

    def epoch_ended(self, epoch: int, metrics: dict[str, float]) -> None:
        losses = {name.split("/")[0]: float(value) for name, value in metrics.items() if name in ("train/loss", "val/loss")}
        self.bar.set_postfix({name: f"{value:.3g}" for name, value in losses.items()}, refresh=False)
        self.bar.update(1)

    def close(self) -> None:
        self.bar.close()

    def on_train_start(self, trainer, pl_module):
        self.start(trainer.max_epochs)

    def on_train_epoch_end(self, trainer, pl_module):
        self.epoch_ended(trainer.current_epoch, trainer.callback_metrics)

    def on_train_end(self, trainer, pl_module):
        self.close()
