"""Table I: rollout force and graph errors of the simulated-textile GNNs beside the paper's numbers."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from elastic_context.io import write_text_atomic

PAPER_TABLE_1 = {  # force error [N], graph error [m], mean ± std over 20 test textiles (paper Table I)
    "oracle": ((0.207, 0.239), (0.885, 0.301)),
    "baseline": ((3.169, 2.434), (0.921, 0.292)),
    "ec1": ((0.269, 0.301), (0.896, 0.234)),
    "ec2": ((0.235, 0.108), (1.108, 0.411)),
    "ec5": ((0.246, 0.247), (1.206, 0.409)),
}
ORDER = ["oracle", "baseline", "ec1", "ec2", "ec5"]


def collect(metrics_dir: str | Path) -> dict[str, dict[int, dict]]:
    runs: dict[str, dict[int, dict]] = {}
    for path in sorted(Path(metrics_dir).glob("*/*.json")):
        payload = json.loads(path.read_text())
        runs.setdefault(payload["variant"], {})[int(payload["seed"])] = payload
    return runs


def summarize(runs: dict[str, dict[int, dict]]) -> dict:
    rows = {}
    for variant, seeds in runs.items():
        force = [v["force_mse"] for run in seeds.values() for v in run["per_textile"].values()]
        graph = [v["graph_mse"] for run in seeds.values() for v in run["per_textile"].values()]
        rows[variant] = {"seeds": sorted(seeds), "n": len(force),
                         "force_mse_mean": float(np.mean(force)), "force_mse_std": float(np.std(force)),
                         "graph_mse_mean": float(np.mean(graph)), "graph_mse_std": float(np.std(graph))}
    ratios = {}
    if "baseline" in rows and "ec1" in rows:
        ratios["baseline_over_ec1"] = rows["baseline"]["force_mse_mean"] / rows["ec1"]["force_mse_mean"]
    if "ec1" in rows and "oracle" in rows:
        ratios["ec1_over_oracle"] = rows["ec1"]["force_mse_mean"] / rows["oracle"]["force_mse_mean"]
    return {"rows": rows, "ratios": ratios,
            "paper_ratios": {"baseline_over_ec1": 3.169 / 0.269, "ec1_over_oracle": 0.269 / 0.207}}


def markdown(summary: dict) -> str:
    lines = ["# Table I: force-forecasting rollout on unseen simulated textiles", "",
             "Rollout from the first graph of each test textile over the 33 actions, predictions fed back.",
             "Ours: mean ± std over test textiles and seeds; force MSE [N²], graph MSE [m²] (mean squared",
             "node-position error). Paper: its Table I (units as printed there: [N] and [m]).", "",
             "| model | force error (ours) | graph error (ours) | force error (paper) | graph error (paper) |",
             "|---|---:|---:|---:|---:|"]
    rows = summary["rows"]
    for variant in [v for v in ORDER if v in rows] + sorted(set(rows) - set(ORDER)):
        row = rows[variant]
        paper = PAPER_TABLE_1.get(variant)
        paper_cells = (f"{paper[0][0]:.3f} ± {paper[0][1]:.3f} | {paper[1][0]:.3f} ± {paper[1][1]:.3f}"
                       if paper else "— | —")
        lines.append(f"| {variant} | {row['force_mse_mean']:.3f} ± {row['force_mse_std']:.3f} | "
                     f"{row['graph_mse_mean']:.2e} ± {row['graph_mse_std']:.1e} | {paper_cells} |")
    lines += [""]
    for key, label in (("baseline_over_ec1", "baseline / ec1"), ("ec1_over_oracle", "ec1 / oracle")):
        if key in summary["ratios"]:
            lines.append(f"- force error {label}: {summary['ratios'][key]:.2f}× (paper {summary['paper_ratios'][key]:.2f}×)")
    seeds = sorted({s for row in rows.values() for s in row["seeds"]})
    lines += ["", f"Seeds: {seeds}; test textiles per run: see metrics/train_sim/<variant>/<seed>.json.", ""]
    return "\n".join(lines)


def write_report(metrics_dir: str | Path, out_dir: str | Path) -> dict:
    summary = summarize(collect(metrics_dir))
    write_text_atomic(Path(out_dir) / "table1.md", markdown(summary))
    write_text_atomic(Path(out_dir) / "table1.json", json.dumps(summary, indent=2) + "\n")
    return summary
