"""Sim-to-real at the paper's scale: the sim_to_real stage's comparison, with the real-world models
trained on the paper profile's 100 simulated textiles (k = 20…119) instead of the default's 20.

    python -m studies.sim_to_real_paper [--jobs 2] [--stretches FILE.jsonl] [--out DIR]

Only the context stretches are simulated (the dressing task plays no part here); they go to the
stretches JSONL as they finish (a rerun resumes; it is regenerated, so git ignores it). The
real-trained runs are the default run's (data/models/real, results/train_real), so the two sides
differ only in the simulated textiles.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from elastic_context.data.real_dataset import read_dataset
from elastic_context.data.sim_stretch import stretch_textile, stress_scale
from elastic_context.reports import real as real_report
from elastic_context.reports import sim_to_real as report
from elastic_context.training import sim_to_real as transfer
from studies.sim_to_real_paper import work
from studies.tasks import main_guard, run_tasks

HERE = Path(__file__).resolve().parent


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--params", default="params.yaml")
    parser.add_argument("--k", type=float, nargs="+", help="a subset of the paper profile's k (default: all 100)")
    parser.add_argument("--dataset", default="data/real/dataset.h5")
    parser.add_argument("--real-models", default="data/models/real")
    parser.add_argument("--real-results", default="results/train_real")
    parser.add_argument("--stretches", type=Path, default=HERE / "stretches.jsonl")
    parser.add_argument("--out", type=Path, default=HERE)
    args = parser.parse_args()
    params = work.paper_params(args.params)
    cfg, sigma_max, simulate = params.train_real, params.real.sigma_max, params.simulate
    ks = args.k or [float(k) for k in params.simulate.k_values()]
    rows = run_tasks([{"k": k, "params": args.params} for k in ks], work.stretch, args.stretches, args.jobs, work.key,
                     unit="stretches")
    torch.set_num_threads(cfg.threads)
    scale = stress_scale(sigma_max, simulate.sigma_max_pa)
    sim = [stretch_textile(row["k"], np.asarray(row["strain"]), np.asarray(row["stress_pa"]), scale, simulate.side_m,
                           sigma_max, params.real.n_ec_max, params.real.n_steps) for row in rows]
    real, _ = read_dataset(args.dataset)
    seeds = cfg.seeds_of("stitch")  # the default run's, whose runs are on disk
    runs = transfer.transfer_runs(sim, [row["k"] for row in rows], real, sigma_max, cfg, params.train_sim.folds,
                                  args.real_models, seeds,
                                  transfer.mapping_record(sigma_max, simulate.sigma_max_pa, simulate.side_m,
                                                          simulate.area_m2))
    real_runs = real_report.collect(args.real_results, "stitch", cfg.models, cfg.n_ec, seeds)
    summary = report.write_report(runs, real_runs, args.out, params.verdicts.alpha, params.verdicts.margin_ratio,
                                  stem="sim_to_real_paper", figure="sim_to_real_paper_mse_vs_nec.png")
    print(*summary["brief"], sep="\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main_guard("sim_to_real_paper", main))
