"""Measure a training-procedure lever for Table I: variants × seeds with train_sim values changed.

    python benchmarks/sim_design.py --episodes data/sim/episodes --set epochs=50 --set position_noise_m=5e-4 \\
        [--variants baseline oracle ec1] [--seeds 0 1 2 3 4] [--workers 2] [--out results.jsonl]

Each run trains through the pipeline's own `fit`/`evaluate` (1 thread per run, `--workers` runs side
by side) and appends one JSON line to `--out` (rollout force and graph MSE per test textile, the
kept epoch, the validation rollout per epoch). Then, for every set of values in `--out`, a
summary: mean force and graph MSE per variant, baseline/ec1 overall and per seed, the one-sided
paired p over (seed, test textile) pairs, and ec1/oracle. Runs already in `--out` are not redone.
"""

from __future__ import annotations

import argparse
import collections
import json
import multiprocessing
import time
from pathlib import Path

import numpy as np
import yaml

from elastic_context.reports.stats import paired


def run(job: tuple[str, int, dict, str, str]) -> dict:
    variant, seed, overrides, episodes, params = job
    import torch

    from elastic_context.config import load_params
    from elastic_context.data.sim_graphs import load_textiles
    from elastic_context.training.sim import evaluate, fit

    torch.set_num_threads(1)
    cfg = load_params(params).train_sim.model_copy(update=overrides)
    started = time.perf_counter()
    fitted = fit(load_textiles(episodes), cfg, variant, seed)
    result = evaluate(fitted, variant, seed)
    return {"variant": variant, "seed": seed, "set": overrides, "wall_s": time.perf_counter() - started,
            "best_epoch": result.best_epoch, "force_mse": {f"{k:g}": v for k, v in result.force_mse.items()},
            "graph_mse": {f"{k:g}": v for k, v in result.graph_mse.items()},
            "val_rollout_force_mse": [row.get("val/rollout_force_mse") for row in fitted.best.history]}


def summarize(rows: list[dict]) -> dict:
    groups: dict[str, dict[str, dict[int, dict]]] = collections.defaultdict(lambda: collections.defaultdict(dict))
    for row in rows:
        groups[json.dumps(row["set"], sort_keys=True)][row["variant"]][row["seed"]] = row
    summary = {}
    for key, variants in groups.items():
        entry = {"variants": {v: {"seeds": sorted(s), "force_mse_mean": float(np.mean([e for r in s.values() for e in r["force_mse"].values()])),
                                  "graph_mse_mean": float(np.mean([e for r in s.values() for e in r["graph_mse"].values()])),
                                  "best_epochs": [s[seed]["best_epoch"] for seed in sorted(s)],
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
    return summary


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", default="data/sim/episodes")
    parser.add_argument("--params", default="params.yaml")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="a train_sim value (YAML)")
    parser.add_argument("--variants", nargs="+", default=["baseline", "oracle", "ec1"])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", type=Path, default=Path("sim_design.jsonl"))
    args = parser.parse_args()
    overrides = {key: yaml.safe_load(value) for key, value in (item.split("=", 1) for item in args.set)}
    rows = [json.loads(line) for line in args.out.read_text().splitlines()] if args.out.is_file() else []
    done = {(r["variant"], r["seed"], json.dumps(r["set"], sort_keys=True)) for r in rows}
    jobs = [(v, s, overrides, args.episodes, args.params) for s in args.seeds for v in args.variants
            if (v, s, json.dumps(overrides, sort_keys=True)) not in done]
    if jobs:
        with multiprocessing.get_context("spawn").Pool(min(args.workers, len(jobs))) as pool, open(args.out, "a") as out:
            for row in pool.imap_unordered(run, jobs):
                out.write(json.dumps(row) + "\n")
                out.flush()
                rows.append(row)
                print(f"{row['variant']} seed {row['seed']}: force MSE "
                      f"{np.mean(list(row['force_mse'].values())):.3f} N², kept epoch {row['best_epoch']}", flush=True)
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
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
