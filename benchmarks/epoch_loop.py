"""train_real's epoch loop against Lightning's Trainer on the same fit, side by side.

    python benchmarks/epoch_loop.py [--rounds 3] [--params params.yaml] [--dataset data/real/dataset.h5]

One default-profile fit (the stitch split's fold 0 training textiles, n_EC 3, each model, 1000
full-batch epochs at one torch thread, as a train_real worker runs it) is trained `--rounds` times
each way, alternating: by `training.epoch_loop.fit_epochs` (what train_real runs) and by the
Trainer of `training.batches.make_trainer` with the step logged through `self.log` (what it ran
before). The weights and epoch losses are checked equal both ways. The claim is the ratio of fit
times, Trainer / loop: the geometric mean over rounds and models. Prints a table and, as its last
line, JSON.
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import time
from pathlib import Path

import pytorch_lightning as pl
import torch

from elastic_context.config import load_params
from elastic_context.data import real_samples as rs
from elastic_context.data.real_dataset import read_dataset
from elastic_context.training.batches import batch_loader, make_trainer, quiet_lightning
from elastic_context.training.epoch_loop import fit_epochs
from elastic_context.training.real import _tensors, build_module, split_for


class Logged(pl.Callback):
    """The epoch losses as the Trainer logged them."""

    def __init__(self):
        self.losses: list[float] = []

    def on_train_epoch_end(self, trainer, pl_module):
        self.losses.append(float(trainer.callback_metrics["train/loss"]))


def logging_step(self, batch, batch_idx):
    loss = self.model_step(batch)[0]
    self.log("train/loss", loss, on_step=False, on_epoch=True, batch_size=batch[0].shape[0])
    return loss


def one_fit(way: str, model: str, train, sigma_max: float, cfg) -> tuple[float, list[torch.Tensor], list[float]]:
    pl.seed_everything(0, workers=True, verbose=False)
    samples = rs.training_samples(train, 3, model, sigma_max, cfg.ec_curve_tail)
    tensors = _tensors(samples)
    module = build_module(model, 3, cfg.hidden, cfg.lr, sigma_max, cfg.ec_curve_beyond, cfg.ec_curve_fade_width)
    module.fit_normalisers(*tensors[:3], torch.as_tensor(samples.relative_strain))
    loader = batch_loader(tensors, cfg.batch_size, 0)
    started = time.perf_counter()
    if way == "loop":
        losses: list[float] = []
        fit_epochs(module, loader, cfg.epochs, torch.device("cpu"), [lambda epoch, m: losses.append(m["train/loss"])])
    else:
        module.training_step = logging_step.__get__(module)
        logged = Logged()
        make_trainer(cfg.epochs, "train_real.accelerator", "cpu", [logged]).fit(module, train_dataloaders=loader)
        losses = logged.losses
    return time.perf_counter() - started, [p.detach().clone() for p in module.parameters()], losses


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--params", type=Path, default=Path("params.yaml"))
    parser.add_argument("--dataset", type=Path, default=Path("data/real/dataset.h5"))
    args = parser.parse_args()
    quiet_lightning()
    torch.set_num_threads(1)
    cfg = load_params(args.params).train_real
    textiles, meta = read_dataset(args.dataset)
    sigma_max = float(meta["sigma_max"])
    train_ids, _ = split_for(textiles, "stitch", 0, cfg, sigma_max)
    train = [t for t in textiles if t.sample_id in train_ids]
    rows, logs = [], []
    for model in ("mlp", "ec_curve"):
        for round_index in range(args.rounds):
            times = {}
            results = {}
            for way in (("loop", "trainer") if round_index % 2 == 0 else ("trainer", "loop")):
                times[way], weights, losses = one_fit(way, model, train, sigma_max, cfg)
                results[way] = (weights, losses)
            same = (results["loop"][1] == results["trainer"][1]
                    and all(torch.equal(a, b) for a, b in zip(results["loop"][0], results["trainer"][0])))
            if not same:
                raise SystemExit(f"{model} round {round_index}: the loop and the Trainer trained different weights")
            rows.append({"model": model, "round": round_index, "loop_s": times["loop"], "trainer_s": times["trainer"]})
            logs.append(math.log(times["trainer"] / times["loop"]))
    print("| model | round | loop [s] | Trainer [s] | Trainer / loop |\n|---|---:|---:|---:|---:|")
    for row in rows:
        print(f"| {row['model']} | {row['round']} | {row['loop_s']:.2f} | {row['trainer_s']:.2f} | "
              f"{row['trainer_s'] / row['loop_s']:.2f}× |")
    ratio = math.exp(sum(logs) / len(logs))
    print(f"\nTrainer / loop, geometric mean over {len(logs)} fits: {ratio:.2f}× (weights and losses identical)")
    print(json.dumps({"machine": platform.processor() or platform.machine(), "epochs": cfg.epochs, "rows": rows,
                      "trainer_over_loop": ratio, "identical": True}))


if __name__ == "__main__":
    main()
