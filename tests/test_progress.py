"""Training progress: the per-epoch bar."""

import io
import re

import pytorch_lightning as pl
import torch

from elastic_context.training.batches import batch_loader, quiet_lightning
from elastic_context.training.progress import EpochProgress


class Line(pl.LightningModule):
    def __init__(self):
        super().__init__()
        self.weight = torch.nn.Parameter(torch.zeros(1))

    def training_step(self, batch, batch_idx):
        x, y = batch
        loss = torch.mean((self.weight * x - y) ** 2)
        self.log("train/loss", loss, on_epoch=True, on_step=False, batch_size=x.shape[0])
        return loss

    def configure_optimizers(self):
        return torch.optim.SGD(self.parameters(), lr=0.1)


def train(progress: EpochProgress, epochs: int) -> torch.Tensor:
    quiet_lightning()
    pl.seed_everything(0, workers=True, verbose=False)
    module = Line()
    x = torch.linspace(0, 1, 8)
    trainer = pl.Trainer(max_epochs=epochs, accelerator="cpu", logger=False, enable_checkpointing=False,
                         enable_progress_bar=False, enable_model_summary=False, callbacks=[progress])
    trainer.fit(module, train_dataloaders=batch_loader((x, 2 * x), 4, 0))
    return module.weight.detach().clone()


def test_the_bar_counts_epochs_with_a_rate_and_the_loss():
    out = io.StringIO()
    train(EpochProgress("train_sim ec1 seed 0", file=out, disable=False, mininterval=0), epochs=3)
    text = out.getvalue()
    assert "train_sim ec1 seed 0" in text and "3/3" in text
    assert re.search(r"\[\d\d:\d\d<\d\d:\d\d, ", text)  # elapsed<remaining: the ETA
    assert "train=" in text


def test_the_bar_is_silent_off_a_terminal_and_changes_nothing():
    out = io.StringIO()  # not a TTY: tqdm's disable=None hides the bar
    quiet = train(EpochProgress("run", file=out), epochs=3)
    assert out.getvalue() == ""
    shown = train(EpochProgress("run", file=io.StringIO(), disable=False), epochs=3)
    assert torch.equal(quiet, shown)
