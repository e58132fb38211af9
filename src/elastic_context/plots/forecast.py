"""Force-forecast figures: predicted vs measured force over the test textiles' displacement."""

from __future__ import annotations

from pathlib import Path

from elastic_context.plots.figure import plt, save_figure


def plot_real_forecasts(path: str | Path, result) -> None:
    """One panel per unseen real textile: measured target trials (dots) vs the MLP (lines)."""
    textiles = sorted(result.predictions)
    fig, axes = plt.subplots(1, max(len(textiles), 1), figsize=(3.6 * max(len(textiles), 1), 3.4), squeeze=False)
    for axis, textile in zip(axes[0], textiles):
        for index, (strain, measured, predicted) in enumerate(result.predictions[textile]):
            axis.plot(strain, measured, "o", ms=2.5, color="black", label="measured" if index == 0 else None)
            axis.plot(strain, predicted, "-", color="tab:red", label="MLP" if index == 0 else None)
        axis.set_title(f"{textile}\nMSE {result.per_textile[textile]:.2f} N²", fontsize=9)
        axis.set_xlabel("strain [-]")
    axes[0][0].set_ylabel("force [N]")
    axes[0][0].legend(fontsize=8)
    fig.suptitle(f"Real textiles, {result.model}, n_EC = {result.n_ec}, seed {result.seed}", fontsize=10)
    save_figure(fig, path, dpi=100)


def plot_sim_forecasts(path: str | Path, result, a_max_m: float) -> None:
    """Predicted (lines) vs simulated (dots) force over the gripper displacement, every test textile
    in one panel (paper Fig. 5 style)."""
    import numpy as np

    fig, axis = plt.subplots(figsize=(6, 4))
    colors = plt.cm.viridis(np.linspace(0, 0.9, max(len(result.forecasts), 1)))
    for (k, (true, predicted)), color in zip(sorted(result.forecasts.items()), colors):
        displacement = np.linspace(a_max_m / true.size, a_max_m, true.size) * 100
        axis.plot(displacement, true, "o", ms=2.5, color=color)
        axis.plot(displacement, predicted, "-", color=color, label=f"k = {k:g}")
    axis.set(xlabel="gripper displacement since contact [cm]", ylabel="force [N]",
             title=f"{result.variant}, seed {result.seed}: rollout (lines) vs simulation (dots)")
    axis.legend(fontsize=8)
    save_figure(fig, path, dpi=100)
