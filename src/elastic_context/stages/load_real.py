"""Stage load_real: stitch-by-stitch recordings → data/real/{dataset.h5, summary.json, curves.png}."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

# first: in a stage's own process it holds the cyclic collector until the imports below are done (stages/entry.py)
from elastic_context.stages.entry import stage_main

from elastic_context.config import load_params
from elastic_context.data.real import json_ready, load_directory, summarize
from elastic_context.data.real_dataset import write_dataset
from elastic_context.io import remove_stale_temporaries, write_json_atomic
from elastic_context.plots.real import plot_curves


def run(params_path: Path, out_dir: Path) -> dict:
    cfg = load_params(params_path).real
    remove_stale_temporaries(out_dir)
    result = load_directory(cfg.source_dir, cfg)
    write_dataset(out_dir / "dataset.h5", result.textiles, cfg.sigma_max, cfg.n_ec_max, cfg.n_steps)
    summary = json_ready(summarize(result))
    write_json_atomic(out_dir / "summary.json", summary)
    plot_curves(out_dir / "curves.png", result.textiles, cfg.sigma_max, n_ec=cfg.n_ec_max)
    return summary


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--params", type=Path, default=Path("params.yaml"))
    parser.add_argument("--out", type=Path, default=Path("data/real"))

    def work(args) -> str:
        summary = run(args.params, args.out)
        return f"load_real: {summary['n_textiles']} textiles, {summary['n_trials']} trials → {args.out}"

    return stage_main("load_real", parser, argv, work)


if __name__ == "__main__":
    sys.exit(main())
