"""How the real pulls are calibrated (inner folds, calibration contexts), chosen on selection splits.

    python -m studies.real_calibration_folds [--folds 3 4 6 12] [--contexts first every]
        [--seeds 6 7 8 9 10 11] [--jobs 2]

For each fold count K, the stitch split's paper MLP and ec_curve at the pull stage's n_EC values
(`train_real.calibrated_n_ec`) on seeds 6–11, which no reported table uses, each with its
calibration pulls from K inner folds (studies/real_pulling's runs), planned at the pull
stage's limits. More folds train the inner models on more of the run's textiles (K = 12:
leave one textile out), so their forecasts are closer to the run's own; each fold costs one more
fit per calibrated run. `every` context (`train_real.calibration_contexts`) makes a pull of every
ordered pair of a held-out textile's trials instead of its first trial's forecasts only: about 4×
the pulls, so that at α = 5 % the margin is no longer the largest score of ≈ 33.

The rule, fixed before any of these was scored (the contexts after the fold counts were, on
these seeds only): among the settings whose calibrated plans at the smallest `pull.alphas`
violate at most `pull.real_target_violation_rate` for every learned model and n_EC, the one with
the highest worst-case (over n_EC) median efficiency of ec_curve, compared at the table's whole
percent; ties: fewer folds, then `first`. Writes studies/real_calibration_folds/real_calibration_folds.md (runs kept in its
JSONL: it resumes).
"""

from __future__ import annotations

import argparse
from pathlib import Path

HERE = Path(__file__).resolve().parent  # this study's folder: its records
ROOT = HERE.parents[1]

from studies.real_pulling.__main__ import train_all
from studies.real_pulling.work import split_results
from studies.tasks import main_guard

from elastic_context.config import load_params
from elastic_context.data.real_dataset import read_dataset
from elastic_context.io import write_text_atomic
from elastic_context.evaluation import pulling
from elastic_context.reports import pulling as pull_report


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--folds", type=int, nargs="+", default=[3, 4, 6, 12])
    parser.add_argument("--contexts", nargs="+", choices=("first", "every"), default=["first", "every"])
    parser.add_argument("--seeds", type=int, nargs="+", default=[6, 7, 8, 9, 10, 11])
    parser.add_argument("--params", default="params.yaml")
    parser.add_argument("--dataset", default="data/real/dataset.h5")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--out", type=Path, default=HERE / "real_calibration_folds.md")
    args = parser.parse_args()
    params = load_params(args.params)
    textiles, meta = read_dataset(Path(args.dataset))
    n_ecs, alpha = list(params.train_real.calibrated_n_ec), min(params.pull.alphas)
    key, bar = pulling.alpha_key(alpha), params.pull.real_target_violation_rate
    settings = [(folds, contexts) for folds in args.folds for contexts in args.contexts
                if contexts == "first" or folds == min(args.folds)]  # `every`: at the fewest folds only
    tasks = [{"split": "stitch", "model": model, "n_ec": n_ec, "seed": seed, "folds": folds, "contexts": contexts}
             for folds, contexts in settings for model in params.train_real.models for n_ec in n_ecs for seed in args.seeds]
    rows = train_all(tasks, args.out.with_suffix(".jsonl"), args.jobs, args.dataset, args.params)
    lines = [f"# Inner folds of the real calibration, chosen on seeds {args.seeds[0]}–{args.seeds[-1]}", "",
             f"`python -m studies.real_calibration_folds --folds {' '.join(map(str, args.folds))} --contexts "
             f"{' '.join(args.contexts)}`: the stitch split's "
             f"selection seeds (no reported table uses them), calibrated plans at α = {100 * alpha:g} % over the pull "
             "stage's limits (docs/pulling.md). Rule, fixed before these were scored: among the settings whose plans "
             f"violate at most {100 * bar:g} % for every learned model and n_EC, the one with the highest worst-case "
             "median efficiency of ec_curve over n_EC, at whole percent; ties: fewer folds, then `first` contexts.", "",
             "| folds | contexts | model | n_EC | calibration pulls a run | violation rate | median efficiency |",
             "|---:|---|---|---:|---:|---:|---:|"]
    scored = []
    for folds, contexts in settings:
        mine = [r for r in rows if (r["folds"], r["contexts"]) == (folds, contexts)]
        results = split_results(mine, "stitch", n_ecs, params, textiles, float(meta["sigma_max"]))
        worst_rate, worst_efficiency = 0.0, 1.0
        for model in params.train_real.models:
            for n_ec in n_ecs:
                summary = pulling.declared({model: results[model][n_ec]})[model][key]
                pulls = min(len(r["calibration"]) for r in mine if r["model"] == model and r["n_ec"] == n_ec)
                lines.append(f"| {folds} | {contexts} | {model} | {n_ec} | {pulls} | {pull_report.pct(summary['violation_rate'])} | "
                             f"{pull_report.pct(summary['efficiency'])} |")
                worst_rate = max(worst_rate, summary["violation_rate"])
                if model == pulling.LEARNED:
                    worst_efficiency = min(worst_efficiency, summary["efficiency"])
        scored.append((worst_rate <= bar, round(100 * worst_efficiency), -folds, contexts == "first", contexts))
    admissible = [s for s in scored if s[0]]
    lines.append("")
    if admissible:
        _, efficiency, negative, _, contexts = max(admissible)
        lines.append(f"Chosen: {-negative} folds, `{contexts}` contexts (ec_curve's worst-case median efficiency "
                     f"{efficiency} %; every learned model's violation rate at most {100 * bar:g} %).")
    else:
        lines.append(f"No fold count keeps every learned model's violation rate at most {100 * bar:g} %.")
    write_text_atomic(args.out, "\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main_guard("real_calibration_folds", main))
