"""The real-textile comparison (paper Fig. 6b): force MSE vs n_EC with references and paired tests."""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from elastic_context.io import atomic_path, write_text_atomic  # noqa: E402
from elastic_context.reports.runs import read_run_detail  # noqa: E402
from elastic_context.reports.stats import paired  # noqa: E402


def collect(results_dir: str | Path, n_ecs, seeds) -> dict[int, dict[int, dict]]:
    """{n_ec: {seed: metrics}} from results/train_real/<n_ec>/<seed>.json for exactly the runs of the
    params (a file left from an earlier params set is not read)."""
    return {n_ec: {seed: read_run_detail(Path(results_dir) / str(n_ec) / f"{seed}.json") for seed in seeds}
            for n_ec in n_ecs}


def _mean_std(values) -> tuple[float, float]:
    values = np.asarray(values, dtype=float)
    return float(values.mean()), float(values.std(ddof=1)) if values.size > 1 else 0.0


def summarize(runs: dict[int, dict[int, dict]]) -> dict:
    rows = []
    for n_ec in sorted(runs):
        seeds = sorted(runs[n_ec])
        mlp = [runs[n_ec][s]["force_mse"] for s in seeds]
        reference = [runs[n_ec][s]["reference_mse"] for s in seeds if runs[n_ec][s]["reference_mse"] is not None]
        floor = [runs[n_ec][s]["floor_mse"] for s in seeds]
        row = {"n_ec": n_ec, "seeds": seeds}
        row["mlp_mse_mean"], row["mlp_mse_std"] = _mean_std(mlp)
        row["reference_mse_mean"], row["reference_mse_std"] = _mean_std(reference) if reference else (None, None)
        row["floor_mse_mean"], row["floor_mse_std"] = _mean_std(floor)
        rows.append(row)
    comparisons = {}
    if 1 in runs:
        for n_ec in sorted(runs):
            if n_ec == 1:
                continue
            common = sorted(set(runs[n_ec]) & set(runs[1]))
            a = np.array([runs[n_ec][s]["force_mse"] for s in common])
            b = np.array([runs[1][s]["force_mse"] for s in common])
            comparisons[f"nec{n_ec}_vs_nec1"] = paired(a, b) if common else None
        if 0 in runs:
            common = sorted(set(runs[0]) & set(runs[1]))
            ratios = [runs[0][s]["force_mse"] / runs[1][s]["force_mse"] for s in common]
            comparisons["nec0_over_nec1_ratio_per_seed"] = dict(zip(map(str, common), ratios))
            comparisons["nec0_over_nec1_min_ratio"] = float(min(ratios)) if ratios else None
    splits = {str(s): runs[min(runs)][s]["test_textiles"] for s in sorted(runs[min(runs)])} if runs else {}
    return {"rows": rows, "comparisons": comparisons, "splits": splits}


def declared_metrics(summary: dict) -> dict:
    """What `dvc exp show` compares (reports/real_nec.json): the n_EC table, keyed `nec<n>`; the paired
    comparisons and splits are in real_nec_detail.json."""
    rows = {f"nec{row['n_ec']}": row for row in summary["rows"]}
    declared = {"mlp_mse": {key: row["mlp_mse_mean"] for key, row in rows.items()},
                "mlp_std": {key: row["mlp_mse_std"] for key, row in rows.items()},
                "reference_mse": {key: row["reference_mse_mean"] for key, row in rows.items()
                                  if row["reference_mse_mean"] is not None},
                "floor_mse": {key: row["floor_mse_mean"] for key, row in rows.items()}}
    return {name: values for name, values in declared.items() if values}


def _fmt(mean, std, digits=2) -> str:
    return "—" if mean is None else f"{mean:.{digits}f} ± {std:.{digits}f}"


def markdown(summary: dict) -> str:
    lines = [
        "# Real textiles: force MSE vs EC dimension (paper Fig. 6b)",
        "",
        "Force-forecasting MSE [N²] on unseen stitch-by-stitch textiles (one per stitch pattern per seed),",
        "mean ± std over seeds. *EC reference*: no learning, piecewise-linear stress through the EC points",
        "(extrapolated past σ_max). *Floor*: the context trial's own full loading curve.",
        "",
        "| n_EC | MLP | EC reference | floor |",
        "|---:|---:|---:|---:|",
    ]
    for row in summary["rows"]:
        lines.append(f"| {row['n_ec']} | {_fmt(row['mlp_mse_mean'], row['mlp_mse_std'])} | "
                     f"{_fmt(row['reference_mse_mean'], row['reference_mse_std'])} | "
                     f"{_fmt(row['floor_mse_mean'], row['floor_mse_std'])} |")
    comparisons = summary["comparisons"]
    lines += ["", "## Paired comparisons across seeds (same split per seed)", "",
              "| comparison | wins / seeds | geometric-mean MSE ratio | paired t-test on log MSE, p |", "|---|---:|---:|---:|"]
    for key, value in comparisons.items():
        if key.endswith("_vs_nec1") and value:
            lines.append(f"| n_EC = {key[3:key.index('_')]} vs n_EC = 1 | {value['wins']} / {value['pairs']} | "
                         f"{value['geo_mean_ratio']:.3f} | {value['p_value_log_paired_t']:.3g} |")
    if comparisons.get("nec0_over_nec1_min_ratio") is not None:
        per_seed = ", ".join(f"seed {s}: {r:.1f}×" for s, r in comparisons["nec0_over_nec1_ratio_per_seed"].items())
        lines += ["", f"n_EC = 0 over n_EC = 1 MSE ratio per seed: {per_seed} "
                      f"(minimum {comparisons['nec0_over_nec1_min_ratio']:.1f}×)."]
    lines += ["", "## Test textiles per seed", ""]
    lines += [f"- seed {seed}: {', '.join(ids)}" for seed, ids in summary["splits"].items()]
    lines += ["", "![MSE vs n_EC](figures/real_mse_vs_nec.png)", ""]
    return "\n".join(lines)


def plot(path: str | Path, summary: dict) -> None:
    rows = summary["rows"]
    n = np.array([r["n_ec"] for r in rows])
    fig, axis = plt.subplots(figsize=(6, 4))
    axis.errorbar(n, [r["mlp_mse_mean"] for r in rows], yerr=[r["mlp_mse_std"] for r in rows],
                  fmt="o-", capsize=3, label="MLP (mean ± std over seeds)")
    with_ref = [r for r in rows if r["reference_mse_mean"] is not None]
    axis.plot([r["n_ec"] for r in with_ref], [r["reference_mse_mean"] for r in with_ref], "s:", color="tab:green",
              label="EC reference (no learning)")
    axis.plot(n, [r["floor_mse_mean"] for r in rows], "-", color="grey", label="floor (own curve)")
    level = [r["mlp_mse_mean"] for r in rows if r["n_ec"] == 1]
    if level:
        axis.axhline(level[0], ls="--", color="tab:blue", lw=1, label="MLP n_EC = 1")
    axis.set(yscale="log", xlabel="n_EC", ylabel="force MSE [N²]", title="Unseen real textiles")
    axis.legend(fontsize=8)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)


def plot_csv(summary: dict) -> str:
    header = "n_ec,mlp_mse_mean,reference_mse_mean,floor_mse_mean"
    lines = [f"{r['n_ec']},{r['mlp_mse_mean']},{'' if r['reference_mse_mean'] is None else r['reference_mse_mean']},"
             f"{r['floor_mse_mean']}" for r in summary["rows"]]
    return "\n".join([header, *lines]) + "\n"


def write_report(results_dir: str | Path, out_dir: str | Path, n_ecs, seeds) -> dict:
    out_dir = Path(out_dir)
    summary = summarize(collect(results_dir, n_ecs, seeds))
    plot(out_dir / "figures" / "real_mse_vs_nec.png", summary)
    write_text_atomic(out_dir / "real_nec.md", markdown(summary))
    write_text_atomic(out_dir / "real_nec_plot.csv", plot_csv(summary))
    write_text_atomic(out_dir / "real_nec_detail.json", json.dumps(summary, indent=2) + "\n")
    write_text_atomic(out_dir / "real_nec.json", json.dumps(declared_metrics(summary), indent=2) + "\n")
    return summary
