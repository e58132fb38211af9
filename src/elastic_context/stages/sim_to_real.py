"""Stage sim_to_real: the real-world force models trained on the simulated stretches, tested on the
real textiles, against the real-trained runs, and the reverse → results/sim_to_real.json and
reports/sim_to_real.md (training/sim_to_real.py says the runs, reports/sim_to_real.py the tests).

One process, train_real.threads torch threads: a run is an 8-unit MLP on a few hundred samples (about
1 s), so the whole stage is a minute and a pool would cost more in start-up than it saves.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

# first: in a stage's own process it holds the cyclic collector until the imports below are done (stages/entry.py)
from elastic_context.stages.entry import add_path_options, stage_main

import torch

from elastic_context.config import load_params
from elastic_context.data.real_dataset import read_dataset
from elastic_context.errors import ConfigError
from elastic_context.data.sim_stretch import load_stretch_textiles
from elastic_context.io import remove_stale_temporaries, write_json_atomic
from elastic_context.reports import real as real_report
from elastic_context.reports import sim_to_real as report
from elastic_context.training import sim_to_real as transfer


def run(params_path: Path, episodes: Path, dataset: Path, real_models: Path, real_results: Path, results: Path,
        out: Path) -> dict:
    params = load_params(params_path)
    cfg, sigma_max = params.train_real, params.real.sigma_max
    if "stitch" not in cfg.splits:
        raise ConfigError("train_real.splits: sim_to_real compares with the stitch split's runs; add stitch")
    torch.set_num_threads(cfg.threads)
    remove_stale_temporaries(out, out / "figures", results.parent)
    real, _meta = read_dataset(dataset)
    sim, ks = load_stretch_textiles(episodes, sigma_max, params.simulate.sigma_max_pa, params.simulate.side_m,
                                    params.real.n_ec_max, params.real.n_steps)
    simulate = params.simulate
    runs = transfer.transfer_runs(sim, ks, real, sigma_max, cfg, params.train_sim.folds, real_models,
                                  cfg.seeds_of("stitch"),
                                  transfer.mapping_record(sigma_max, simulate.sigma_max_pa, simulate.side_m,
                                                          simulate.area_m2))
    write_json_atomic(results, runs)
    real_runs = real_report.collect(real_results, "stitch", cfg.models, cfg.n_ec, cfg.seeds_of("stitch"))
    return report.write_report(runs, real_runs, out, params.verdicts.alpha, params.verdicts.margin_ratio)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_path_options(parser, params="params.yaml", episodes="data/sim/episodes", dataset="data/real/dataset.h5",
                     real_models="data/models/real", real_results="results/train_real",
                     results="results/sim_to_real.json", out="reports")

    def work(args) -> str:
        summary = run(args.params, args.episodes, args.dataset, args.real_models, args.real_results, args.results,
                      args.out)
        return (f"sim_to_real: {len(summary['sim_textiles'])} simulated and {len(summary['real_textiles'])} real "
                f"textiles, {len(summary['families'])} comparisons → {args.out}/sim_to_real.md")

    return stage_main("sim_to_real", parser, argv, work)


if __name__ == "__main__":
    sys.exit(main())
