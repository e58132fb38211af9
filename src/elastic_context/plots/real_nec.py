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
    """Paper Fig. 6b's form: force MSE against n_EC on the unseen test textiles, one dot per textile
    and a line through their means, for both models and the no-learning monotone cubic; each model's
    n_EC = 1 mean as a dashed line, the level a larger EC has to beat (reports/real.summarize)."""
    series = [(MODEL_LABELS.get(m, m), summary["textile_mse"][m], marker) for m, marker in zip(summary["models"], "oD")]
    series.append(("monotone cubic through the EC points (no learning)", summary["cubic_textile_mse"], "v"))
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    fig, axis = plt.subplots(figsize=(7, 4.4))
    offsets = [(i - (len(series) - 1) / 2) * 0.18 for i in range(len(series))]
    for (label, by_n, marker), colour, offset in zip(series, colours, offsets):
        n_ecs = sorted(int(n) for n in by_n)
        for n in n_ecs:
            values = list(by_n[n].values())
            axis.plot([n + offset] * len(values), values, marker, color=colour, alpha=0.35, markersize=4)
        means = [sum(by_n[n].values()) / len(by_n[n]) for n in n_ecs]
        axis.plot([n + offset for n in n_ecs], means, "-" + marker, color=colour, label=f"{label}: mean over textiles")
        if 1 in by_n and label != series[-1][0]:
            axis.axhline(means[n_ecs.index(1)], color=colour, linestyle="--", linewidth=1)
    textiles = len({t for by_n in summary["textile_mse"].values() for scores in by_n.values() for t in scores})
    axis.set(yscale="log", xlabel="n_EC", ylabel="force MSE [N²]", xticks=sorted({int(n) for _, by_n, _ in series for n in by_n}),
             title=f"Unseen real textiles ({textiles}; one dot each); dashed: each model at n_EC = 1")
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
