"""Safe pulls whose guarantee is about the next textile: the textile-level margin beside today's
pull-level one, on the same plans, over fold repetitions of the stitch split (README: the rule).

    python -m studies.real_textile_calibration [--seeds 0 1 2 3 200 … 231] [--n-ec 1 5] [--jobs 2]
        [--out studies/real_textile_calibration/real_textile_calibration.md]

Trains every (model, n_EC, seed) run of the stitch split with its calibration pulls, as
studies/real_pulling does (its `work`), kept in the output's JSONL so that a rerun resumes; plans
every unseen test pull at the pull stage's limits with the range guard, calibrated per seed by pull
(α = the smallest of `pull.alphas`) and by textile (evaluation/pulling.py); and writes the rates of
violated textiles, per repetition and per limit, with their textile bootstrap, and the efficiencies.
Its last line is the verdict's numbers as JSON.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
DEFAULT_SEEDS = [0, 1, 2, 3, *range(200, 232)]  # the default's repetition and 8 more (README)
EFFICIENCY_FLOOR = 0.60  # the rule's: a margin that never pulls must not pass

from elastic_context.config import load_params  # noqa: E402
from elastic_context.data.real_dataset import read_dataset  # noqa: E402
from elastic_context.evaluation import pulling  # noqa: E402
from elastic_context.io import write_text_atomic  # noqa: E402
from elastic_context.reports import pulling as pull_report  # noqa: E402
from elastic_context.reports import words  # noqa: E402
from elastic_context.stats.verdicts import format_p  # noqa: E402
from studies.real_pulling import work  # noqa: E402
from studies.tasks import main_guard, run_tasks  # noqa: E402


def plan_keys(by_limit: dict, alphas) -> tuple[str, str]:
    """(today's pull-level plan, the textile-level plan), both with the range guard."""
    first = next(iter(by_limit.values()))
    return f"{pulling.alpha_key(min(alphas))}{pulling.GUARDED}", pulling.textile_headline_key(first, alphas, guarded=True)


def count_units(rows: list[dict]) -> tuple[int, int]:
    """(violated units, units) over `rows`' (seed, limit, textile) units."""
    units = pulling.textile_units(rows)
    return sum(violated for _t, violated in units), len(units)


def units_by(rows: list[dict], group) -> dict:
    """{group value: count_units} of `rows` grouped by `group(row)`."""
    out: dict = {}
    for row in rows:
        out.setdefault(group(row), []).append(row)
    return {g: count_units(rs) for g, rs in sorted(out.items())}


def judge(by_limit: dict, alphas, folds: int, alpha: float) -> dict:
    """The rule's numbers for one model and n_EC (README)."""
    pull_key, textile_key = plan_keys(by_limit, alphas)
    level = next(iter(by_limit.values()))[textile_key]["alpha"]
    out = {"level": level, "calibration_textiles": next(iter(by_limit.values()))[textile_key]["calibration_textiles"]}
    for name, key, target in (("pull", pull_key, min(alphas)), ("textile", textile_key, level)):
        rows = pulling.all_rows(by_limit, key)
        rate = pulling.textile_rate_verdict(rows, target, alpha)
        out[name] = {"plan": key, "target": target, "violated": rate.violations, "units": rate.plans,
                     "cluster_low": rate.cluster_low, "cluster_high": rate.cluster_high, "word": words.rate_phrase(rate),
                     "worst": rate.worst_textile, "plans_violated": int(sum(r["violation"] for r in rows)),
                     "plans": len(rows), "median_efficiency": float(np.median([r["efficiency"] for r in rows])),
                     "by_repetition": units_by(rows, lambda r: r["seed"] // folds),
                     "by_limit": {limit: count_units(plans[key]["rows"]) for limit, plans in by_limit.items()}}
    cost = pulling.efficiency_verdict(pulling.all_rows(by_limit, textile_key), pulling.all_rows(by_limit, pull_key), alpha)
    out["cost"] = {"word": words.test_word(cost), "p": cost.p, "mean_difference": cost.effect,
                   "wins": cost.detail.get("wins", 0), "losses": cost.detail.get("nonzero", 0) - cost.detail.get("wins", 0)}
    low = out["textile"]["cluster_low"]
    rate = out["textile"]["violated"] / out["textile"]["units"]
    out["holds"] = bool((rate <= level if low is None else low <= level)
                        and out["textile"]["median_efficiency"] >= EFFICIENCY_FLOOR)
    return out


def pct(value: float | None) -> str:
    return "—" if value is None else f"{100 * value:.1f} %"


def markdown(verdicts: dict, seeds: list[int], folds: int, n_ecs, command: str) -> list[str]:
    repetitions = sorted({s // folds for s in seeds})
    lines = ["# Safe pulls whose guarantee is about the next textile", "",
             f"`{command}`: {len(seeds)} seeds, {len(repetitions)} repetitions of the {folds}-fold stitch "
             f"cross-validation (repetitions {', '.join(map(str, repetitions))}); the rule is the README's, fixed "
             "before these runs. A unit is a test textile at a seed and a limit, violated when any of its plans there "
             "exceeds the limit; intervals resample the 16 textiles (the repetitions reuse them). Today's margin "
             "promises plans, so its violated textiles are held to its 5 % as a reader of \"α = 5 %\" would hold them; "
             "its plans' own rate is the violated-plans column.", "",
             "## The promise, over every repetition", "",
             "| n_EC | model | margin | promise | violated textiles (units) | one-sided 95 % bounds (textiles) | word | "
             "violated plans | median efficiency | holds |",
             "|---:|---|---|---:|---:|---:|---|---:|---:|---|"]
    for (model, n_ec), v in verdicts.items():
        for name, label in (("pull", "by pull (today's)"), ("textile", "by textile")):
            r = v[name]
            unit = "of plans" if name == "pull" else "of textiles"
            holds = ("yes" if v["holds"] else "no") if name == "textile" else ""
            lines.append(f"| {n_ec} | {model} | {label} | {pct(r['target'])} {unit} | {r['violated']} / {r['units']} | "
                         f"{pct(r['cluster_low'])}–{pct(r['cluster_high'])} | {r['word']} | {r['plans_violated']} / "
                         f"{r['plans']} | {100 * r['median_efficiency']:.0f} % | {holds} |")
    lines += ["", "## What the textile guarantee costs, on the same plans", "",
              "Each test textile's mean efficiency over its plans, paired across the two margins (textile − pull):", "",
              "| n_EC | model | textiles more / less efficient | mean difference | p | word |", "|---:|---|---|---:|---:|---|"]
    for (model, n_ec), v in verdicts.items():
        c = v["cost"]
        lines.append(f"| {n_ec} | {model} | {c['wins']} / {c['losses']} | {100 * (c['mean_difference'] or 0):+.1f} points | "
                     f"{format_p(c['p'], 3)} | {c['word']} |")
    lines += ["", "## Violated units per repetition (of 48) and per limit (of 16 × repetitions)", "",
              "| n_EC | model | margin | " + " | ".join(f"rep. {r}" for r in repetitions) + " | per limit |",
              "|---:|---|---|" + "---:|" * len(repetitions) + "---|"]
    for (model, n_ec), v in verdicts.items():
        for name in ("pull", "textile"):
            r = v[name]
            reps = [f"{r['by_repetition'].get(rep, (0, 0))[0]}" for rep in repetitions]
            limits = "; ".join(f"{limit}: {bad} / {total}" for limit, (bad, total) in r["by_limit"].items())
            lines.append(f"| {n_ec} | {model} | {name} | " + " | ".join(reps) + f" | {limits} |")
    held = [key for key, v in verdicts.items() if v["holds"]]
    lines += ["", "## Verdict", "",
              f"The textile-level margins hold their promise (rule: lower bound not above the level, median efficiency "
              f"≥ {100 * EFFICIENCY_FLOOR:.0f} %) for {len(held)} of {len(verdicts)} model × n_EC: "
              + ("every one." if len(held) == len(verdicts) else
                 "not for " + ", ".join(f"{m} at n_EC = {n}" for (m, n) in verdicts if (m, n) not in held) + ".")]
    return lines


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=DEFAULT_SEEDS)
    parser.add_argument("--n-ec", type=int, nargs="+", default=[1, 5])
    parser.add_argument("--params", default="params.yaml")
    parser.add_argument("--dataset", default="data/real/dataset.h5")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--folds", type=int, help="inner folds of the calibration (default train_real.calibration_folds)")
    parser.add_argument("--out", type=Path, default=HERE / "real_textile_calibration.md",
                        help="the write-up; its runs go beside it as .jsonl")
    args = parser.parse_args()
    params = load_params(args.params)
    textiles, meta = read_dataset(Path(args.dataset))
    folds, contexts = args.folds or params.train_real.calibration_folds, params.train_real.calibration_contexts
    tasks = [{"split": "stitch", "model": model, "n_ec": n_ec, "seed": seed, "folds": folds, "contexts": contexts}
             for model in params.train_real.models for n_ec in args.n_ec for seed in args.seeds]
    rows = run_tasks(tasks, work.run, args.out.with_suffix(".jsonl"), args.jobs, work.key, work.init,
                     (args.dataset, args.params), preload=work.PRELOAD)
    results = work.split_results(rows, "stitch", args.n_ec, params, textiles, float(meta["sigma_max"]))
    stitch_folds, alphas, alpha = params.train_real.stitch_folds, list(params.pull.alphas), params.verdicts.alpha
    verdicts = {(model, n_ec): judge(by_nec[n_ec], alphas, stitch_folds, alpha)
                for n_ec in args.n_ec for model, by_nec in results.items() if n_ec in by_nec}
    command = "python -m studies.real_textile_calibration" + (
        "" if args.seeds == DEFAULT_SEEDS else f" --seeds {' '.join(map(str, args.seeds))}")
    lines = markdown(verdicts, args.seeds, stitch_folds, args.n_ec, command)
    lines += ["", "## Every plan (the pull stage's table, over all the seeds)", "",
              *pull_report.real_markdown(results, args.n_ec, alphas, params.pull.real_target_violation_rate,
                                         params.pull.real_target_efficiency, "the run's calibration pulls")[2:]]
    write_text_atomic(args.out, "\n".join(lines) + "\n")
    print("\n".join(lines))
    print(json.dumps({f"{m}/nec{n}": {"holds": v["holds"], "level": v["level"],
                                       "textile_low": v["textile"]["cluster_low"],
                                       "textile_rate": v["textile"]["violated"] / v["textile"]["units"],
                                       "textile_efficiency": v["textile"]["median_efficiency"],
                                       "pull_efficiency": v["pull"]["median_efficiency"]} for (m, n), v in verdicts.items()}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main_guard("real_textile_calibration", main))
