"""Progress of a training run: which run of how many, and a per-epoch bar with an ETA on stderr.

The bar is tqdm's, hidden when stderr is not a terminal (tqdm's `disable=None`), so logs and CI
output stay clean; it never touches what is trained or written.
"""

from __future__ import annotations

import sys
from itertools import product

import pytorch_lightning as pl
from tqdm import tqdm


def run_position(item: tuple, *axes) -> tuple[int, int]:
    """(1-based position, total) of `item` in the product of `axes`, the order of DVC's matrix."""
    items = list(product(*axes))
    return items.index(item) + 1, len(items)


def announce(stage: str, item: tuple, *axes, file=None) -> None:
    """One line naming the run and its place among the stage's runs (`run 4/15`)."""
    try:
        position, total = run_position(item, *axes)
        where = f"run {position}/{total}"
    except ValueError:  # a run outside the params' matrix, started by hand
        where = "run outside the params' matrix"
    print(f"{stage}: {where}: {', '.join(map(str, item))}", file=file or sys.stderr, flush=True)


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
