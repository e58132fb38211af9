"""Measure a training-procedure lever for Table I: variants × seeds with train_sim values changed.

    python -m studies.sim_design --episodes data/sim/episodes --set epochs=50 --set position_noise_m=5e-4 \\
        [--lever noise_gamma=0.1 | --lever pushforward=4 | --lever unroll=3] \\
        [--variants baseline oracle ec1] [--seeds 0 1 2 3 4] [--workers 2] [--out results.jsonl]

Each run trains through the pipeline's own `fit`/`evaluate` (1 thread per run, `--workers` runs side
by side) and appends one JSON line to `--out` (rollout force and graph MSE per test textile, the
kept epoch, the validation rollout per epoch). Then, for every set of values in `--out`, a
summary: mean force and graph MSE per variant, baseline/ec1 overall and per seed, the one-sided
paired p over (seed, test textile) pairs, ec1/oracle, and every setting's ec1 against the run
with no `--set`/`--lever` (paired over the same pairs). Runs already in `--out` are not redone.

`--lever` values are rollout-robust training procedures the pipeline does not have (yet), measured
here without touching it: `LeverModule` replaces the pipeline's SimForceModule inside `fit`. A lever
that passes the bar of its README moves into models/sim_module.py and params.yaml.
"""

from __future__ import annotations

import argparse
import collections
import json
from pathlib import Path

import numpy as np
import yaml

from elastic_context.stats.comparisons import paired, ratio_of_means
from studies.sim_design import work
from studies.sim_design.work import LEVER_DEFAULTS
from studies.tasks import main_guard, read_rows, run_tasks


REFERENCE = "{}"  # the setting with no --set and no --lever: today's training
def kept_validation(row: dict) -> float:
    """The validation rollout force MSE of the kept epoch (selection by rollout keeps the lowest)."""
    return min(value for value in row["val_rollout_force_mse"] if value is not None)


def chosen_on_validation(summary: dict) -> str | None:
    """The setting whose ec1 runs have the lowest mean validation rollout force MSE: chosen on the
    validation textiles, never on the test pairs the rule of its README then checks."""
    scored = {key: entry["variants"]["ec1"]["val_rollout_force_mse_mean"] for key, entry in summary.items()
              if "ec1" in entry["variants"]}
    return min(scored, key=scored.get) if scored else None


def summarize(rows: list[dict]) -> dict:
    groups: dict[str, dict[str, dict[int, dict]]] = collections.defaultdict(lambda: collections.defaultdict(dict))
    for row in rows:
        groups[json.dumps(row["set"], sort_keys=True)][row["variant"]][row["seed"]] = row
    summary = {}
    for key, variants in groups.items():
        entry = {"variants": {v: {"seeds": sorted(s), "force_mse_mean": float(np.mean([e for r in s.values() for e in r["force_mse"].values()])),
                                  "graph_mse_mean": float(np.mean([e for r in s.values() for e in r["graph_mse"].values()])),
                                  "best_epochs": [s[seed]["best_epoch"] for seed in sorted(s)],
                                  "val_rollout_force_mse_mean": float(np.mean([kept_validation(r) for r in s.values()])),
                                  "wall_s_mean": float(np.mean([r["wall_s"] for r in s.values()]))}
                              for v, s in variants.items()}}
        for a, b in (("baseline", "ec1"), ("ec1", "oracle")):
            if a in variants and b in variants:
                seeds = sorted(set(variants[a]) & set(variants[b]))
                x = [variants[a][s]["force_mse"][k] for s in seeds for k in variants[a][s]["force_mse"]]
                y = [variants[b][s]["force_mse"][k] for s in seeds for k in variants[a][s]["force_mse"]]
                entry[f"{a}_over_{b}"] = float(np.mean(x) / np.mean(y))
                entry[f"{a}_over_{b}_per_seed"] = [float(np.mean(list(variants[a][s]["force_mse"].values()))
                                                         / np.mean(list(variants[b][s]["force_mse"].values()))) for s in seeds]
                if (a, b) == ("baseline", "ec1"):
                    entry["p_one_sided_ec1_lower"] = paired(y, x)["p_value_one_sided_t"]
        summary[key] = entry
    reference = groups.get(REFERENCE, {}).get("ec1", {})
    for key, entry in summary.items():
        mine = groups[key].get("ec1", {})
        seeds = sorted(set(reference) & set(mine))
        if key == REFERENCE or not seeds:
            continue
        ks = [(s, k) for s in seeds for k in sorted(mine[s]["force_mse"])]
        a = [mine[s]["force_mse"][k] for s, k in ks]
        b = [reference[s]["force_mse"][k] for s, k in ks]
        comparison = paired(a, b)
        entry["ec1_vs_reference"] = {**ratio_of_means(a, b), "wins": comparison["wins"],
                                     "p_one_sided_lower": comparison["p_value_one_sided_t"],
                                     "p_two_sided": comparison["p_value_log_paired_t"]}
    return summary


def setting_name(key: str) -> str:
    return ", ".join(f"{k} {v}" for k, v in json.loads(key).items()) or "today's (params.yaml)"


def markdown(summary: dict) -> str:
    """One row per setting: ec1 against the reference run, and baseline/ec1 where the baseline ran."""
    lines = ["| setting | ec1 validation rollout [N²] | ec1 force MSE [N²] | ec1 / reference (95 % CI) | wins / pairs | one-sided p | "
             "baseline/ec1 | ec1 kept epochs | s per run |", "|---|---:|---:|---:|---:|---:|---:|---|---:|"]
    for key, entry in summary.items():
        ec1 = entry["variants"].get("ec1")
        if ec1 is None:
            continue
        versus = entry.get("ec1_vs_reference")
        ratio = (f"{versus['ratio']:.2f} ({versus['ci95_low']:.2f}–{versus['ci95_high']:.2f})" if versus
                 else "reference" if key == REFERENCE else "—")
        wins = f"{versus['wins']} / {versus['pairs']}" if versus else "—"
        p = f"{versus['p_one_sided_lower']:.2g}" if versus and versus["p_one_sided_lower"] is not None else "—"
        contrast = f"{entry['baseline_over_ec1']:.2f}×" if "baseline_over_ec1" in entry else "—"
        lines.append(f"| {setting_name(key)} | {ec1['val_rollout_force_mse_mean']:.4f} | {ec1['force_mse_mean']:.4f} | {ratio} | {wins} | {p} | {contrast} | "
                     f"{ec1['best_epochs']} | {ec1['wall_s_mean']:.0f} |")
    chosen = chosen_on_validation(summary)
    if chosen is not None:
        lines += ["", f"Lowest ec1 validation rollout: {setting_name(chosen)}."]
    return "\n".join(lines)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", default="data/sim/episodes")
    parser.add_argument("--params", default="params.yaml")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="a train_sim value (YAML)")
    parser.add_argument("--lever", action="append", default=[], metavar="KEY=VALUE",
                        help=f"a LeverModule value ({', '.join(LEVER_DEFAULTS)})")
    parser.add_argument("--variants", nargs="+", default=["baseline", "oracle", "ec1"])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", type=Path, default=Path(__file__).resolve().parent / "sim_design.jsonl")
    args = parser.parse_args()
    overrides = {key: yaml.safe_load(value) for key, value in (item.split("=", 1) for item in args.set)}
    levers = {key: yaml.safe_load(value) for key, value in (item.split("=", 1) for item in args.lever)}
    if unknown := set(levers) - set(LEVER_DEFAULTS):
        parser.error(f"--lever: unknown {sorted(unknown)}; known: {', '.join(LEVER_DEFAULTS)}")
    setting = {**overrides, **{f"lever.{k}": v for k, v in levers.items()}}
    tasks = [{"variant": v, "seed": s, "set": setting, "overrides": overrides, "levers": levers,
              "episodes": args.episodes, "params": args.params} for s in args.seeds for v in args.variants]
    for row in run_tasks(tasks, work.run, args.out, args.workers, work.key, preload=work.PRELOAD):
        print(f"{row['variant']} seed {row['seed']}: force MSE "
              f"{np.mean(list(row['force_mse'].values())):.3f} N², kept epoch {row['best_epoch']}", flush=True)
    rows = read_rows(args.out)  # every setting run so far: the summary compares them
    summary = summarize(rows)
    for key, entry in summary.items():
        print(f"== train_sim {key}")
        for variant, row in entry["variants"].items():
            print(f"  {variant:<9} force {row['force_mse_mean']:.3f} N²  graph {row['graph_mse_mean']:.2e} m²  "
                  f"kept epochs {row['best_epochs']}  {row['wall_s_mean']:.0f} s/run")
        if "baseline_over_ec1" in entry:
            print(f"  baseline/ec1 {entry['baseline_over_ec1']:.2f}× (per seed "
                  f"{', '.join(f'{r:.1f}' for r in entry['baseline_over_ec1_per_seed'])}), "
                  f"one-sided p {entry['p_one_sided_ec1_lower']:.2g}")
        if "ec1_over_oracle" in entry:
            print(f"  ec1/oracle {entry['ec1_over_oracle']:.2f}×")
    print(markdown(summary))
    print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    raise SystemExit(main_guard("sim_design", main))
