"""Table I's figures: the forecasts of two variants on unseen textiles (paper Fig. 5) and the
rollout force error against the stiffness k of every (seed, unseen textile)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from elastic_context.plots.figure import plt, save_figure


def plot_forecasts(path: str | Path, forecasts_by_variant: dict[str, dict[float, np.ndarray]], seed: int) -> None:
    """Paper Fig. 5: per variant, the rollout (lines) vs the simulation (dots) on the test textiles;
    forecasts: {k: (steps, 3) displacement [m], true force [N], predicted force [N]}."""
    fig, axes = plt.subplots(1, len(forecasts_by_variant), figsize=(5 * len(forecasts_by_variant), 3.8), squeeze=False,
                             sharey=True)
    for axis, (variant, forecasts) in zip(axes[0], forecasts_by_variant.items()):
        colors = plt.cm.viridis(np.linspace(0, 0.9, max(len(forecasts), 1)))
        for (k, values), color in zip(sorted(forecasts.items()), colors):
            axis.plot(values[:, 0] * 100, values[:, 1], "o", ms=2.5, color=color)
            axis.plot(values[:, 0] * 100, values[:, 2], "-", color=color, label=f"k = {k:g}")
        axis.set(title=f"{variant} (seed {seed})", xlabel="gripper displacement since contact [cm]")
        axis.legend(fontsize=8)
    axes[0][0].set_ylabel("force [N]")
    fig.suptitle("Unseen simulated textiles: rollout (lines) vs simulation (dots)", fontsize=10)
    save_figure(fig, path, dpi=100)


def plot_error_by_k(path: str | Path, runs: dict[str, dict[int, dict]]) -> None:
    """Rollout force MSE of every (seed, test textile) against k, per variant (log scale)."""
    fig, axis = plt.subplots(figsize=(6.5, 4))
    markers = {"baseline": "s", "oracle": "^", "ec1": "o"}
    for variant in [v for v in ("baseline", "oracle", "ec1") if v in runs] or list(runs):
        points = sorted((float(k), value["force_mse"]) for run in runs[variant].values()
                        for k, value in run["per_textile"].items())
        ks, errors = np.array(points).T
        axis.plot(ks, errors, markers.get(variant, "."), ms=4, alpha=0.6, label=variant)
        unique = np.unique(ks)
        axis.plot(unique, [np.exp(np.mean(np.log(errors[ks == k]))) for k in unique], "-", lw=1,
                  color=axis.lines[-1].get_color())
    axis.set(yscale="log", xlabel="spring stiffness k of the unseen textile", ylabel="rollout force MSE [N²]",
             title="Unseen textiles: every (seed, textile); line: geometric mean per k")
    axis.legend(fontsize=8)
    save_figure(fig, path, dpi=100)


def plot_ratios(path: str | Path, ratios: list[tuple[str, dict, float]]) -> None:
    """Table I's ratios: ours with its 95 % interval (a dot and a bar) beside the paper's (a cross),
    on a log axis with 1 (no difference) marked. `ratios`: (label, interval record, paper's ratio)."""
    fig, axis = plt.subplots(figsize=(6.5, 0.8 + 0.7 * len(ratios)))
    for row, (label, interval, paper) in enumerate(reversed(ratios)):
        axis.errorbar([interval["ratio"]], [row], xerr=[[interval["ratio"] - interval["ci95_low"]],
                                                        [interval["ci95_high"] - interval["ratio"]]],
                      fmt="o", color="C0", capsize=4, label="ours, 95 % interval" if row == 0 else None)
        axis.plot([paper], [row], "x", color="C3", markersize=9, mew=2, label="paper" if row == 0 else None)
    axis.axvline(1, color="grey", linestyle=":", linewidth=1)
    axis.set(xscale="log", yticks=range(len(ratios)), yticklabels=[label for label, _, _ in reversed(ratios)],
             xlabel="ratio of mean rollout errors (log scale)", ylim=(-0.6, len(ratios) - 0.4),
             title="Table I: ratios on unseen simulated textiles")
    axis.legend(fontsize=8, loc="lower right")
    save_figure(fig, path, dpi=110)
