"""Progress of a training run: a per-epoch bar with an ETA on stderr.

The bar is tqdm's, hidden when stderr is not a terminal (tqdm's `disable=None`), so logs and CI
output stay clean; it never touches what is trained or written.
"""

from __future__ import annotations

import sys

import pytorch_lightning as pl
from tqdm import tqdm


class EpochProgress(pl.Callback):
    """A bar over the run's epochs; its postfix shows the latest training (and validation) loss."""

    def __init__(self, description: str, file=None, disable: bool | None = None, **tqdm_options):
        self.description, self.file, self.disable, self.tqdm_options = description, file, disable, tqdm_options
        self.bar = None

    def on_train_start(self, trainer, pl_module):
        self.bar = tqdm(total=trainer.max_epochs, desc=self.description, unit="epoch", file=self.file or sys.stderr,
                        disable=self.disable, leave=False, dynamic_ncols=True, **self.tqdm_options)

    def on_train_epoch_end(self, trainer, pl_module):
        losses = {name.split("/")[0]: float(value) for name, value in trainer.callback_metrics.items()
                  if name in ("train/loss", "val/loss")}
        self.bar.set_postfix({name: f"{value:.3g}" for name, value in losses.items()}, refresh=False)
        self.bar.update(1)

    def on_train_end(self, trainer, pl_module):
        self.bar.close()
