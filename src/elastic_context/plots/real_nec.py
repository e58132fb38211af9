"""The real-textile comparison's figures: force MSE against n_EC (paper Fig. 6b) and the force MSE
beyond the training range, from the report's summaries (reports/real.py)."""

from __future__ import annotations

from pathlib import Path

from elastic_context.plots.figure import plt, save_figure

MODEL_LABELS = {"mlp": "paper MLP (2×8)", "ec_curve": "EC curve (learned correction)"}
REFERENCES = (  # (key in a run's detail, label): no learning, from the EC points
    ("reference", "linear EC reference"),
    ("pchip_reference", "monotone-cubic EC reference"),
)


def plot_mse_vs_nec(path: str | Path, summary: dict) -> None:
    """Paper Fig. 6b: force MSE against n_EC for every model (mean ± std over seeds), the no-learning
    references and the floor, from a split family's summary (reports/real.summarize)."""
    rows = summary["rows"]
    fig, axis = plt.subplots(figsize=(6.5, 4.2))
    for model, style in zip(summary["models"], ("o-", "D-", "^-")):
        n = [r["n_ec"] for r in rows]
        axis.errorbar(n, [r[f"{model}_mse_mean"] for r in rows], yerr=[r[f"{model}_mse_std"] for r in rows],
                      fmt=style, capsize=3, label=f"{MODEL_LABELS.get(model, model)}, mean ± std over seeds")
    for (key, label), style in zip(REFERENCES, ("s:", "v:")):
        with_ref = [r for r in rows if r[f"{key}_mse_mean"] is not None]
        axis.plot([r["n_ec"] for r in with_ref], [r[f"{key}_mse_mean"] for r in with_ref], style, label=f"{label} (no learning)")
    axis.plot([r["n_ec"] for r in rows], [r["floor_mse_mean"] for r in rows], "-", color="grey", label="floor (own curve)")
    axis.set(yscale="log", xlabel="n_EC", ylabel="force MSE [N²]", title="Unseen real textiles")
    axis.legend(fontsize=7)
    save_figure(fig, path, dpi=110)


def plot_beyond(path: str | Path, summaries: dict[str, dict]) -> None:
    """Force MSE beyond the training range against n_EC, one panel per split family."""
    fig, axes = plt.subplots(1, len(summaries), figsize=(5.2 * len(summaries), 3.8), squeeze=False)
    for axis, (split, summary) in zip(axes[0], summaries.items()):
        rows = [r for r in summary["range_rows"] if r["n_ec"] >= 1]
        for name, style in [*zip(summary["models"], ("o-", "D-")), ("pchip_reference", "v:")]:
            with_values = [r for r in rows if r[f"{name}_beyond_mse"] is not None]
            label = MODEL_LABELS.get(name, "monotone-cubic EC reference (no learning)")
            axis.plot([r["n_ec"] for r in with_values], [r[f"{name}_beyond_mse"] for r in with_values], style, label=label)
        frames = sum(r["beyond_frames"] for r in rows)
        axis.set(xlabel="n_EC", ylabel="force MSE beyond the training range [N²]", xticks=[r["n_ec"] for r in rows],
                 title=f"{split} split ({frames} frames beyond, all n_EC ≥ 1)")
        if frames:
            axis.set_yscale("log")
            axis.legend(fontsize=7)
        else:
            axis.set_yticks([])
            axis.text(0.5, 0.5, "no test frame lies beyond\nthe training range", transform=axis.transAxes,
                      ha="center", va="center", color="grey")
    save_figure(fig, path, dpi=110)
