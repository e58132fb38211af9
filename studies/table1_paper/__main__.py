"""Table I against the training budget: baseline and ec1 trained once for the longest budget, scored
with the weights each shorter budget would have kept, so every budget is measured on the same runs.

    elastic-context profile paper --write paper.yaml      # the paper profile's params
    python -m studies.table1_paper --params paper.yaml --episodes <paper episodes> --budgets 50 150 500 \\
        [--variants baseline ec1] [--seeds 0 1 2] [--out studies/table1_paper/table1_budget.jsonl] [--figure studies/table1_paper/table1_budget.png]

A run trains `max(--budgets)` epochs through the pipeline's own `fit` and keeps the
best-validation weights at every budget (`fit`'s milestones: what a run of that many epochs would
have kept, since selection only looks back and every budget is a multiple of val_rollout_every).
Each budget's weights roll out on the run's test textiles. `--workers` runs go side by side at
`--threads` torch threads each (the fused kernels' results do not depend on the thread count:
tests/test_fused.py). Each run is written to `--out` as it ends (one JSON line: per budget the
kept epoch and the rollout force and graph MSE per test textile), and a run already in `--out` is
not redone, so a killed sweep resumes at its next run.

Then, per budget, over every (seed, test textile) pair: each variant's mean force MSE [N²],
baseline/ec1 as a ratio of mean MSEs and as a ratio of mean root-MSEs [N] (the two readings of the
paper's units), each with the 95 % bootstrap interval of stats/comparisons.py, and the one-sided paired
t-test on log MSE (ec1 lower). A markdown table on stdout, the figure at `--figure`; with `--docs`,
the table, the findings chosen by its numbers and the README's one-paragraph summary are written
into table1_paper.md (between its markers) and this study's README.md, beside this script
(tests/test_table1_budget.py checks that the committed ones are what the committed JSONL gives).
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
from pathlib import Path

import numpy as np

from elastic_context.io import atomic_path
from elastic_context.stats.comparisons import paired, ratio_of_means
from studies.table1_paper import work
from studies.tasks import main_guard, read_rows, run_tasks

PAPER_RATIO = 3.169 / 0.269  # the paper's Table I: baseline over ec1, force error
EC1_BAR = 0.015  # N²: the ec1 rollout force MSE that issue #22 asks of the paper-scale training
LATE_FRACTION = 0.9  # a kept epoch in the last tenth of the longest budget: longer training might still help
HERE = Path(__file__).resolve().parent  # this study's folder: its records
SECTION_BEGIN = "<!-- from here to its end marker: written by `python -m studies.table1_paper --docs` -->"
SECTION_END = "<!-- end of what `python -m studies.table1_paper --docs` writes -->"
README_LEAD = "**At the paper's scale**"


def pairs(rows: list[dict], variant: str, budget: str) -> dict[tuple[int, str], float]:
    return {(row["seed"], k): mse for row in rows if row["variant"] == variant
            for k, mse in row["by_budget"][budget]["force_mse"].items()}


def summarize(rows: list[dict], budgets: list[int]) -> list[dict]:
    """Per budget: both variants' means and the baseline/ec1 ratios in both readings, over shared pairs."""
    summary = []
    for budget in map(str, budgets):
        baseline, ec1 = pairs(rows, "baseline", budget), pairs(rows, "ec1", budget)
        shared = sorted(set(baseline) & set(ec1))
        if len(shared) < 2:
            continue
        a, b = np.array([baseline[p] for p in shared]), np.array([ec1[p] for p in shared])
        comparison = paired(b, a)
        summary.append({"budget": int(budget), "pairs": len(shared), "seeds": sorted({s for s, _ in shared}),
                        "baseline_force_mse": float(a.mean()), "ec1_force_mse": float(b.mean()),
                        "mse_ratio": ratio_of_means(a, b), "rms_ratio": ratio_of_means(np.sqrt(a), np.sqrt(b)),
                        "ec1_wins": comparison["wins"], "p_one_sided_ec1_lower": comparison["p_value_one_sided_t"],
                        "best_epochs": {v: [r["by_budget"][budget]["best_epoch"] for r in sorted(rows, key=lambda r: r["seed"])
                                            if r["variant"] == v] for v in ("baseline", "ec1")}})
    return summary


def markdown(summary: list[dict]) -> str:
    lines = ["| budget [epochs] | pairs | baseline [N²] | ec1 [N²] | baseline/ec1, MSE (95 % CI) | "
             "baseline/ec1, RMS (95 % CI) | ec1 better | one-sided p | kept epochs (from 0) baseline; ec1 |",
             "|---:|---:|---:|---:|---:|---:|---:|---:|---|"]
    for row in summary:
        mse, rms = row["mse_ratio"], row["rms_ratio"]
        lines.append(f"| {row['budget']} | {row['pairs']} | {row['baseline_force_mse']:.3f} | {row['ec1_force_mse']:.4f} | "
                     f"{mse['ratio']:.2f}× ({mse['ci95_low']:.2f}–{mse['ci95_high']:.2f}) | "
                     f"{rms['ratio']:.2f}× ({rms['ci95_low']:.2f}–{rms['ci95_high']:.2f}) | "
                     f"{row['ec1_wins']} / {row['pairs']} | {row['p_one_sided_ec1_lower']:.2g} | "
                     f"{row['best_epochs']['baseline']}; {row['best_epochs']['ec1']} |")
    return "\n".join(lines)


def plot(path: Path, summary: list[dict]) -> None:
    from matplotlib.ticker import NullLocator

    from elastic_context.plots.figure import plt, save_figure

    budgets = [row["budget"] for row in summary]
    fig, (errors, ratios) = plt.subplots(1, 2, figsize=(10, 4))
    for variant, marker in (("baseline", "o"), ("ec1", "s")):
        errors.plot(budgets, [row[f"{variant}_force_mse"] for row in summary], marker=marker, label=variant)
    errors.set(xscale="log", yscale="log", xlabel="training budget [epochs]", ylabel="rollout force MSE [N²]",
               title="Mean over (seed, unseen textile) pairs")
    errors.legend()
    for reading, marker in (("mse_ratio", "o"), ("rms_ratio", "s")):
        values = [row[reading] for row in summary]
        centre = np.array([v["ratio"] for v in values])
        spread = np.array([[c - v["ci95_low"] for c, v in zip(centre, values)], [v["ci95_high"] - c for c, v in zip(centre, values)]])
        ratios.errorbar(budgets, centre, yerr=spread, marker=marker, capsize=3,
                        label={"mse_ratio": "ratio of mean MSEs [N²]", "rms_ratio": "ratio of mean RMS errors [N]"}[reading])
    ratios.axhline(PAPER_RATIO, color="grey", linestyle="--", label=f"paper, 2000 epochs ({PAPER_RATIO:.1f}×)")
    ratios.set(xscale="log", xlabel="training budget [epochs]", ylabel="baseline / ec1", title="95 % bootstrap intervals")
    ratios.legend(fontsize=8)
    for axis in (errors, ratios):
        axis.set_xticks(budgets, [str(b) for b in budgets])
        axis.xaxis.set_minor_locator(NullLocator())
    save_figure(fig, path, dpi=120)


def interval(ratio: dict) -> str:
    return f"{ratio['ratio']:.2f}× ({ratio['ci95_low']:.2f}–{ratio['ci95_high']:.2f})"


def findings(rows: list[dict], summary: list[dict], planned_seeds: list[int]) -> str:
    """The docs' block: which runs, the table, the figure, and one bullet per finding, each worded
    by the numbers it states (the longest budget against the one before it, and against the paper)."""
    previous, last = summary[-2], summary[-1]
    seeds, budgets = last["seeds"], [row["budget"] for row in summary]
    minutes = sorted(row["wall_s"] / 60 for row in rows)
    late = sum(1 for row in rows if row["by_budget"][str(last["budget"])]["best_epoch"] >= LATE_FRACTION * last["budget"])
    missing = [seed for seed in planned_seeds if seed not in seeds]
    grows, overlaps, where_paper = longest_two(summary)
    ec1 = last["ec1_force_mse"]
    lines = [
        f"{len(rows)} runs (seed{'s' if len(seeds) > 1 else ''} {', '.join(map(str, seeds))}), "
        + (f"{minutes[0]:.0f} min" if f"{minutes[0]:.0f}" == f"{minutes[-1]:.0f}" else f"{minutes[0]:.0f}–{minutes[-1]:.0f} min")
        + " per run."
        + (f" Seed{'s' if len(missing) > 1 else ''} {', '.join(map(str, missing))} of the planned "
           f"{', '.join(map(str, planned_seeds))} {'have' if len(missing) > 1 else 'has'} not run yet: the same command runs {'them' if len(missing) > 1 else 'it'} (runs already in the "
           f"JSONL are not redone), and until then the table is over {last['pairs']} (seed, unseen textile) pairs."
           if missing else ""), "",
        "Force MSE [N²]: means over the (seed, unseen textile) pairs; both readings of the paper's units with 95 % "
        "bootstrap intervals; p: one-sided paired t-test on log MSE, ec1 lower:", "",
        markdown(summary), "",
        "![Table I against the training budget](table1_budget.png)", "",
        f"- ec1's rollout force MSE is " + ", ".join(f"{row['ec1_force_mse']:.4f}" for row in summary)
        + f" N² at {', '.join(map(str, budgets))} epochs: "
        + f"at {budgets[-1]} epochs " + (f"at or below the {EC1_BAR} N² the issue asks for." if ec1 <= EC1_BAR
                                          else f"above the {EC1_BAR} N² the issue asks for."),
        f"- The baseline's is " + ", ".join(f"{row['baseline_force_mse']:.3f}" for row in summary) + " N².",
        f"- Baseline/ec1 as MSEs: " + " → ".join(interval(row["mse_ratio"]) for row in summary)
        + "; as RMS errors: " + " → ".join(interval(row["rms_ratio"]) for row in summary) + ". "
        + f"From {previous['budget']} to {last['budget']} epochs the MSE ratio {'grows' if grows else 'falls'}, "
        + ("but its interval overlaps the shorter budget's." if overlaps else "and the two intervals do not overlap.")
        + f" The paper's {PAPER_RATIO:.1f}× (2000 epochs) lies {where_paper} the {last['budget']}-epoch interval.",
        f"- {late} of the {len(rows)} runs kept an epoch from the last tenth of the {last['budget']} "
        f"(kept epochs in the table)"
        + (f": longer training might still lower {'their' if late > 1 else 'its'} error." if late else "."),
    ]
    return "\n".join(lines)


def longest_two(summary: list[dict]) -> tuple[bool, bool, str]:
    """What the findings and the README say of the two longest budgets: whether the MSE ratio grows
    from the one to the other, whether their intervals overlap, and where the paper's ratio lies
    against the longest one's interval (inside, above or below)."""
    before, mse = summary[-2]["mse_ratio"], summary[-1]["mse_ratio"]
    overlaps = mse["ci95_low"] <= before["ci95_high"] and before["ci95_low"] <= mse["ci95_high"]
    where_paper = ("inside" if mse["ci95_low"] <= PAPER_RATIO <= mse["ci95_high"]
                   else "above" if PAPER_RATIO > mse["ci95_high"] else "below")
    return mse["ratio"] > before["ratio"], overlaps, where_paper


def readme_paragraph(summary: list[dict], planned_seeds: list[int]) -> str:
    """The study README's summary, in words (its numbers are in table1_paper.md), each clause chosen
    by the same numbers as `findings`."""
    import textwrap

    previous, last = summary[-2], summary[-1]
    lower = (last["ec1_force_mse"] < previous["ec1_force_mse"] and last["baseline_force_mse"] < previous["baseline_force_mse"])
    grows, overlaps, where_paper = longest_two(summary)
    errors = "lowers both errors" if lower else "does not lower both errors"
    trend = (f"{errors} and widens the gap (the intervals do not overlap)" if grows and not overlaps else
             f"{errors}, and whether it widens the gap is undecided (the intervals overlap)" if grows
             else f"{errors} and does not widen the gap")
    separates = ("ec1's error stays below the baseline's (the ratio's bootstrap interval over the test textiles "
                 "lies above 1)" if last["mse_ratio"]["ci95_low"] > 1
                 else "EC does not separate clearly from the baseline (the ratio's interval includes 1)")
    against_paper = {"above": "by less than the paper reports (its ratio lies above our interval)",
                     "inside": "consistent with the paper's ratio (inside our interval)",
                     "below": "by more than the paper reports (its ratio lies below our interval)"}[where_paper]
    scope = ("" if last["seeds"] == planned_seeds else
             f", its longest training on {len(last['seeds'])} of {len(planned_seeds)} seeds so far")
    return "\n".join(textwrap.wrap(
        f"{README_LEAD} (`make exp PROFILE=paper`{scope}) {separates}, {against_paper}, and training longer {trend}: "
        "details in [table1_paper.md](table1_paper.md).", 100))


def replace_between(text: str, begin: str, end: str, block: str, where: Path) -> str:
    if begin not in text or end not in text:
        raise SystemExit(f"{where}: no '{begin}' … '{end}' markers to write between")
    head, rest = text.split(begin, 1)
    return head + begin + "\n" + block + "\n" + end + rest.split(end, 1)[1]


def write_docs(doc: Path, readme: Path, rows: list[dict], summary: list[dict], planned_seeds: list[int]) -> None:
    text = replace_between(doc.read_text(), SECTION_BEGIN, SECTION_END, findings(rows, summary, planned_seeds), doc)
    with atomic_path(doc) as tmp:
        Path(tmp).write_text(text)
    lines = readme.read_text().split("\n")
    start = next((i for i, line in enumerate(lines) if line.startswith(README_LEAD)), None)
    if start is None:
        raise SystemExit(f"{readme}: no paragraph starting with {README_LEAD} to replace")
    stop = next(i for i in range(start, len(lines) + 1) if i == len(lines) or not lines[i].strip())
    lines[start:stop] = readme_paragraph(summary, planned_seeds).split("\n")
    with atomic_path(readme) as tmp:
        Path(tmp).write_text("\n".join(lines))


def exit_on_sigterm() -> None:
    """SIGTERM (`kill`, a session's end) exits through Python as Ctrl-C does, so that the pool's
    clean-up (studies/tasks.py) terminates its worker processes instead of leaving them training."""
    signal.signal(signal.SIGTERM, lambda signum, frame: sys.exit(128 + signum))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--params", required=True, help="a params file, e.g. from `elastic-context profile paper --write`")
    parser.add_argument("--episodes", required=True)
    parser.add_argument("--budgets", type=int, nargs="+", default=[50, 150, 500])
    parser.add_argument("--variants", nargs="+", default=["baseline", "ec1"])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2], help="the seeds to run now")
    parser.add_argument("--workers", type=int, default=2, help="runs side by side")
    parser.add_argument("--threads", type=int, default=1, help="torch threads per run")
    parser.add_argument("--out", type=Path, default=HERE / "table1_budget.jsonl")
    parser.add_argument("--figure", type=Path, default=HERE / "table1_budget.png")
    parser.add_argument("--docs", action="store_true",
                        help="write the findings into table1_paper.md and the summary into README.md, beside this script")
    parser.add_argument("--no-train", action="store_true", help="only summarize the runs already in --out")
    args = parser.parse_args()
    budgets = sorted(args.budgets)

    tasks = [] if args.no_train else [{"variant": v, "seed": seed, "budgets": budgets, "params": args.params,
                                        "episodes": args.episodes, "threads": args.threads}
                                       for seed in args.seeds for v in args.variants]
    if tasks:
        exit_on_sigterm()
        run_tasks(tasks, work.train, args.out, args.workers, work.key, preload=work.PRELOAD)
    rows = [row for row in read_rows(args.out) if sorted(map(int, row["by_budget"])) == budgets]
    summary = summarize(rows, budgets)
    print(markdown(summary))
    if summary:
        plot(args.figure, summary)
    print(json.dumps(summary))
    if args.docs and len(summary) < 2:
        raise SystemExit(f"{args.out}: --docs needs two budgets with both variants scored, found {len(summary)}")
    if args.docs:
        from elastic_context.config import load_params

        planned = list(load_params(args.params).train_sim.seeds)  # the profile's seeds, whichever ran so far
        write_docs(HERE / "table1_paper.md", HERE / "README.md", rows, summary, planned)
    return 0


if __name__ == "__main__":
    raise SystemExit(main_guard("table1_paper", main))
