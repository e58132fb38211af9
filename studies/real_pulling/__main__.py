"""Force-limited pulling on real textiles over seeds 0–5 (the default pipeline runs 2 seeds), both
splits, calibrated and with the range guard.

    python -m studies.real_pulling [--seeds 0 1 2 3 4 5] [--n-ec 1 5] [--splits stitch stretch] [--jobs 2]
        [--out studies/real_pulling/pulling_real_seeds0-5.md]

Trains the paper MLP and ec_curve of each split, n_EC and seed with the stage's own
`train_and_evaluate` and the default params (data/real/dataset.h5), each with its calibration pulls
(an inner cross-validation over its training textiles, `train_real.calibration_folds` folds), then
plans every unseen test pull at the pull stage's limits, uncalibrated and calibrated per seed, each
without and with the range guard, beside the monotone cubic through the same EC points (calibrated
on the seed's training textiles as they are): the pull stage's rules (evaluation/pulling.py). Finished
runs are kept in the output's JSONL (beside --out) and skipped on a rerun, so it resumes. Writes
the tables to --out and prints, as its last line, the declared scalars as JSON.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

HERE = Path(__file__).resolve().parent  # this study's folder: its records
ROOT = HERE.parents[1]

from elastic_context.config import load_params
from elastic_context.data.real_dataset import read_dataset
from elastic_context.io import write_text_atomic
from elastic_context.evaluation import pulling
from elastic_context.reports import pulling as pull_report
from studies.real_pulling import work
from studies.tasks import main_guard, run_tasks

def train_all(tasks: list[dict], out: Path, jobs: int, dataset: str, params: str) -> list[dict]:
    """Each task's row (`work.run`), trained where `out` (JSONL) does not hold it yet, `jobs` at a time."""
    return run_tasks(tasks, work.run, out, jobs, work.key, work.init, (dataset, params), preload=work.PRELOAD)


def guard_table(results: dict, n_ecs, alphas) -> list[str]:
    """What the range guard costs and buys, per model and n_EC, at the headline α: violations and
    median efficiency without and with it, and how many plans it stopped at the range edge."""
    key = pulling.headline_plan(next(iter(results[pulling.LEARNED][n_ecs[0]].values())), alphas)
    lines = [f"The range guard at {pull_report.plan_label(key, next(iter(results[pulling.LEARNED][n_ecs[0]].values())))}"
             " (calibrated), per model and n_EC:", "",
             "| n_EC | model | violations without / with | median efficiency without / with | stopped at the edge |",
             "|---:|---|---|---|---:|"]
    for n_ec in n_ecs:
        for model, by_nec in results.items():
            if model == pulling.CUBIC:
                continue
            plain = pulling.declared({model: by_nec[n_ec]})[model]
            rows = lambda k: [row for plans in by_nec[n_ec].values() for row in plans[k]["rows"]]  # noqa: E731
            unguarded, guarded = rows(key), rows(key + pulling.GUARDED)
            lines.append(f"| {n_ec} | {model} | {sum(r['violation'] for r in unguarded)} / "
                         f"{sum(r['violation'] for r in guarded)} of {len(guarded)} | "
                         f"{pull_report.pct(plain[key]['efficiency'])} / {pull_report.pct(plain[key + pulling.GUARDED]['efficiency'])} | "
                         f"{sum(r['edge'] for r in guarded)} |")
    return lines


def default_out(seeds: list[int]) -> Path:
    """The write-up's file for `seeds`, named after them (seeds 0–5: the committed record), so a run on
    other seeds writes beside the record instead of over it."""
    ordered = sorted(seeds)
    contiguous = ordered == list(range(ordered[0], ordered[-1] + 1))
    label = f"{ordered[0]}-{ordered[-1]}" if contiguous and len(ordered) > 1 else "_".join(map(str, ordered))
    return HERE / f"pulling_real_seeds{label}.md"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4, 5])
    parser.add_argument("--n-ec", type=int, nargs="+", default=[1, 5])
    parser.add_argument("--splits", nargs="+", default=["stitch", "stretch"])
    parser.add_argument("--params", default="params.yaml")
    parser.add_argument("--dataset", default="data/real/dataset.h5")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--folds", type=int, help="inner folds of the calibration (default train_real.calibration_folds)")
    parser.add_argument("--out", type=Path, help="the write-up; its rows go beside it as .jsonl (default: named "
                                                  "after the seeds, pulling_real_seeds0-5.md for the default ones)")
    args = parser.parse_args()
    args.out = args.out or default_out(args.seeds)
    params = load_params(args.params)
    textiles, meta = read_dataset(Path(args.dataset))
    sigma_max = float(meta["sigma_max"])
    folds, contexts = args.folds or params.train_real.calibration_folds, params.train_real.calibration_contexts
    tasks = [{"split": split, "model": model, "n_ec": n_ec, "seed": seed, "folds": folds, "contexts": contexts}
             for split in args.splits
             for model in params.train_real.models for n_ec in args.n_ec for seed in args.seeds]
    rows = train_all(tasks, args.out.with_suffix(".jsonl"), args.jobs, args.dataset, args.params)
    pull = params.pull
    lines = [f"# Force-limited pulling on real textiles, seeds {args.seeds[0]}–{args.seeds[-1]}", "",
             f"`python -m studies.real_pulling --seeds {' '.join(map(str, args.seeds))}` (default params, "
             f"{folds} inner folds, calibration contexts `{contexts}`; the pull stage's rules, docs/pulling.md). Every margin is calibrated per seed; the "
             "range guard's rule was fixed before any plan was scored.", ""]
    declared = {}
    for split in args.splits:
        results = work.split_results(rows, split, args.n_ec, params, textiles, sigma_max)
        section = pull_report.real_markdown(results, args.n_ec, pull.alphas, pull.real_target_violation_rate,
                                        pull.real_target_efficiency,
                                        f"the run's calibration pulls (an inner cross-validation over its training "
                                        f"textiles, {folds} folds stratified by stitch; for the monotone cubic, its "
                                        f"training textiles as they are; `{contexts}` contexts)")
        lines += [f"## The {split} split", "", *section[2:], "", *guard_table(results, args.n_ec, pull.alphas), ""]
        declared[split] = {model: {f"nec{n}": pulling.declared({model: by_nec[n]})[model] for n in by_nec}
                           for model, by_nec in results.items()}
    write_text_atomic(args.out, "\n".join(lines))
    print("\n".join(lines))
    print(json.dumps(declared))
    return 0


if __name__ == "__main__":
    raise SystemExit(main_guard("real_pulling", main))
