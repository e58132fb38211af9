"""Force-limited pulling on real textiles over seeds 0–5 (the default pipeline runs 2 seeds).

    python benchmarks/real_pulling.py [--seeds 0 1 2 3 4 5] [--n-ec 1 5] [--out docs/pulling_real_seeds0-5.md]

Trains the stitch split's paper MLP and ec_curve at each n_EC and seed with the stage's own
`train_and_evaluate` and the default params (data/real/dataset.h5), then plans every unseen test
pull uncalibrated (δ = 0) at the pull stage's limits, beside the monotone cubic through the same
EC points (reports/pulling.py). Prints the table (also written to --out) and, as its last line, JSON.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from tqdm import tqdm

from elastic_context.config import load_params
from elastic_context.data.real_dataset import read_dataset
from elastic_context.io import write_text_atomic
from elastic_context.reports import pulling
from elastic_context.training.real import train_and_evaluate


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4, 5])
    parser.add_argument("--n-ec", type=int, nargs="+", default=[1, 5])
    parser.add_argument("--params", type=Path, default=Path("params.yaml"))
    parser.add_argument("--out", type=Path, default=Path("docs/pulling_real_seeds0-5.md"))
    args = parser.parse_args()
    params = load_params(args.params)
    textiles, meta = read_dataset(Path("data/real/dataset.h5"))
    sigma_max = float(meta["sigma_max"])

    pulls: dict[str, dict[int, list]] = {}
    train_ids: dict[int, list[str]] = {}
    runs = [(model, n_ec, seed) for n_ec in args.n_ec for seed in args.seeds for model in params.train_real.models]
    for model, n_ec, seed in tqdm(runs, desc="real runs", unit="run"):
        result = train_and_evaluate(textiles, sigma_max, params.train_real, model, n_ec, seed, split="stitch")
        train_ids[seed] = result.train_textiles
        pulls.setdefault(model, {}).setdefault(n_ec, []).extend(
            pulling.real_pulls(result.forecaster.predict, textiles, result.test_textiles, seed))
        if model == params.train_real.models[0]:
            pulls.setdefault("monotone cubic", {}).setdefault(n_ec, []).extend(
                pulling.real_pulls(pulling.cubic_predictor(n_ec, sigma_max), textiles, result.test_textiles, seed))
    limits = pulling.real_limits(textiles, train_ids, params.pull.limit_percentiles)
    results = {model: {n_ec: pulling.evaluate_model({}, test, limits, []) for n_ec, test in by_nec.items()}
               for model, by_nec in pulls.items()}
    lines = [f"# Force-limited pulling on real textiles, seeds {args.seeds[0]}–{args.seeds[-1]}", "",
             f"`python benchmarks/real_pulling.py --seeds {' '.join(map(str, args.seeds))}` (stitch split, default params; "
             "docs/pulling.md for the rules).", "", *pulling.real_markdown(results, args.n_ec)[2:], ""]
    write_text_atomic(args.out, "\n".join(lines))
    print("\n".join(lines))
    print(json.dumps({model: {f"nec{n}": pulling.declared({model: by_nec[n]})[model]["uncalibrated"] for n in by_nec}
                      for model, by_nec in results.items()}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
