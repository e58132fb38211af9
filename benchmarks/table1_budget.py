"""Table I against the training budget: baseline and ec1 trained once for the longest budget, scored
with the weights each shorter budget would have kept, so every budget is measured on the same runs.

    elastic-context profile paper --write paper.yaml      # the paper profile's params
    python benchmarks/table1_budget.py --params paper.yaml --episodes <paper episodes> --budgets 50 150 500 \\
        [--variants baseline ec1] [--seeds 0 1 2] [--out docs/table1_budget.jsonl] [--figure docs/table1_budget.png]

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
paper's units), each with the 95 % bootstrap interval of reports/stats.py, and the one-sided paired
t-test on log MSE (ec1 lower). A markdown table on stdout, the figure at `--figure`.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import time
from pathlib import Path

import numpy as np

from elastic_context.io import atomic_path
from elastic_context.reports.stats import paired, ratio_of_means

PAPER_RATIO = 3.169 / 0.269  # the paper's Table I: baseline over ec1, force error


def train(job: tuple[str, int, list[int], str, str, int]) -> dict:
    variant, seed, budgets, params, episodes, threads = job
    import torch

    from elastic_context.config import load_params
    from elastic_context.data.sim_graphs import load_textiles
    from elastic_context.training.sim import evaluate, fit

    cfg = load_params(params).train_sim.model_copy(update={"epochs": max(budgets)})
    torch.set_num_threads(threads)
    started = time.perf_counter()

    def report(epoch: int, metrics: dict, _ended_ms: int) -> None:
        if (epoch + 1) % 50 == 0:
            done = epoch + 1
            elapsed = time.perf_counter() - started
            print(f"  {variant} seed {seed}: epoch {done}/{cfg.epochs}, {elapsed / 60:.1f} min, "
                  f"ETA {elapsed / done * (cfg.epochs - done) / 60:.1f} min", flush=True)

    fitted = fit(load_textiles(episodes), cfg, variant, seed, milestones=tuple(budgets), on_epoch=report)
    by_budget = {}
    for budget in budgets:
        best_epoch, state = fitted.best.at_milestone[budget]
        fitted.module.load_state_dict(state)
        result = evaluate(fitted, variant, seed)
        by_budget[str(budget)] = {"best_epoch": best_epoch, "force_mse": {f"{k:g}": v for k, v in result.force_mse.items()},
                                  "graph_mse": {f"{k:g}": v for k, v in result.graph_mse.items()}}
    return {"variant": variant, "seed": seed, "threads": threads, "wall_s": time.perf_counter() - started,
            "by_budget": by_budget, "val_rollout_force_mse": [row.get("val/rollout_force_mse") for row in fitted.best.history]}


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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--params", required=True, help="a params file, e.g. from `elastic-context profile paper --write`")
    parser.add_argument("--episodes", required=True)
    parser.add_argument("--budgets", type=int, nargs="+", default=[50, 150, 500])
    parser.add_argument("--variants", nargs="+", default=["baseline", "ec1"])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--workers", type=int, default=2, help="runs side by side")
    parser.add_argument("--threads", type=int, default=1, help="torch threads per run")
    parser.add_argument("--out", type=Path, default=Path("table1_budget.jsonl"))
    parser.add_argument("--figure", type=Path, default=Path("table1_budget.png"))
    args = parser.parse_args()
    budgets = sorted(args.budgets)

    stored = [json.loads(line) for line in args.out.read_text().splitlines()] if args.out.is_file() else []
    rows = [row for row in stored if sorted(map(int, row["by_budget"])) == budgets]
    done = {(row["variant"], row["seed"]) for row in rows}
    todo = [(variant, seed) for seed in args.seeds for variant in args.variants if (variant, seed) not in done]
    started = time.perf_counter()
    jobs = [(variant, seed, budgets, args.params, args.episodes, args.threads) for variant, seed in todo]
    with multiprocessing.get_context("spawn").Pool(max(1, min(args.workers, len(jobs)))) as pool:
        for position, row in enumerate(pool.imap_unordered(train, jobs), 1):
            stored.append(row)
            rows.append(row)
            with atomic_path(args.out) as tmp:
                Path(tmp).write_text("".join(json.dumps(r) + "\n" for r in stored))
            elapsed = time.perf_counter() - started
            print(f"run {position}/{len(todo)} ({row['variant']} seed {row['seed']}) done in {row['wall_s'] / 60:.1f} min; "
                  f"ETA {elapsed / position * (len(todo) - position) / 60:.0f} min", flush=True)
    summary = summarize(rows, budgets)
    print(markdown(summary))
    if summary:
        plot(args.figure, summary)
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
