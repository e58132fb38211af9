"""Stage calibrate_sim (DVC matrix variant × seed): the calibration pulls of one train_sim run, from an
inner cross-validation over its training textiles → results/calibrate_sim/<variant>/<seed>.json.

The pull stage pools these with the runs' validation textiles to calibrate its margins
(training/sim_calibration.py says why they may be pooled). The inner models are a means to their
forecasts, so neither their weights nor MLflow runs are kept; the file records every split and
each held-out textile's forecast and kept epoch. `pull.calibration_folds` = 0 writes no pulls.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from functools import partial
from pathlib import Path

from elastic_context.config import load_params, variant_n_ec
from elastic_context.data.sim_graphs import load_textiles, split_textiles
from elastic_context.errors import ConfigError
from elastic_context.io import remove_stale_temporaries, write_json_atomic
from elastic_context.stages.entry import stage_main
from elastic_context.training.matrix_runs import Matrix, outcome_for
from elastic_context.training.progress import announce
from elastic_context.training.sim_calibration import calibration_forecasts, inner_splits


def run(params_path: Path, variant: str, seed: int, episodes: Path, out: Path) -> dict:
    params = load_params(params_path)
    cfg, folds = params.train_sim, params.pull.calibration_folds
    try:
        variant_n_ec(variant)
    except ConfigError as error:
        raise ConfigError(f"--variant: {error}") from None
    remove_stale_temporaries(out / variant)
    announce("calibrate_sim", (variant, seed), cfg.variants, cfg.seeds)
    textiles = load_textiles(episodes)
    train_ks = split_textiles(sorted(t.k for t in textiles), seed, cfg.folds, cfg.val_textiles)[0]
    inner_splits(train_ks, seed, folds)  # a fold count the textiles cannot take fails before any training
    matrix = Matrix.of("calibrate_sim", cfg, {"variant": "variants", "seed": "seeds"}, episodes)
    matrix = dataclasses.replace(matrix, inputs={**matrix.inputs, "calibration_folds": folds})
    outcome = outcome_for(matrix, {"variant": variant, "seed": seed},
                          partial(calibration_forecasts, cfg=cfg, folds=folds), textiles, cfg.threads, cfg.workers)
    write_json_atomic(out / variant / f"{seed}.json", outcome.result)
    return outcome.result


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--variant", required=True)
    parser.add_argument("--seed", type=int, required=True)
    parser.add_argument("--params", type=Path, default=Path("params.yaml"))
    parser.add_argument("--episodes", type=Path, default=Path("data/sim/episodes"))
    parser.add_argument("--out", type=Path, default=Path("results/calibrate_sim"))

    def work(args) -> str:
        payload = run(args.params, args.variant, args.seed, args.episodes, args.out)
        return (f"calibrate_sim {args.variant} seed={args.seed}: {len(payload['pulls'])} calibration pulls from "
                f"{payload['folds']} inner folds → {args.out}/{args.variant}/{args.seed}.json")

    return stage_main("calibrate_sim", parser, argv, work)


if __name__ == "__main__":
    sys.exit(main())
