"""Figures of the real-textile data: stress–strain curves with EC points (paper Fig. 3 / 6a)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from elastic_context import ec
from elastic_context.data.real_records import Textile
from elastic_context.plots.figure import plt, save_figure


def nonlinearity(textile: Textile) -> float:
    """e_n / e_1 of the highest stored EC, averaged over trials: 1 for a linear material."""
    n = max(textile.trials[0].ec)
    return float(np.mean([t.ec[n][-1] / t.ec[n][0] for t in textile.trials]))


def most_and_least_linear(textiles: list[Textile]) -> tuple[Textile, Textile]:
    ranked = sorted(textiles, key=nonlinearity)
    return ranked[0], ranked[-1]


def plot_curves(path: str | Path, textiles: list[Textile], sigma_max: float, n_ec: int = 5) -> None:
    """Stress–strain of the most and least linear samples, with EC points and the n_ec = 1 secant."""
    linear, nonlinear = most_and_least_linear(textiles)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    for textile, color in ((linear, "tab:blue"), (nonlinear, "tab:red")):
        trial = textile.trials[0]
        label = f"{textile.sample_id} ({trial.name})"
        axes[0].plot(trial.curve_strain, trial.curve_stress, color=color, label=label)
        stresses = ec.ec_stresses(n_ec, sigma_max)
        strains = stresses / trial.ec[n_ec]
        axes[0].plot(strains, stresses, "o", color=color, ms=5)
        secant = np.array([0.0, sigma_max / trial.ec[1][0]])
        axes[0].plot(secant, secant * trial.ec[1][0], "--", color=color, lw=1)
        axes[1].plot(trial.step_strain, trial.step_force, "o-", color=color, ms=3, label=label)
    axes[0].axhline(sigma_max, color="grey", lw=0.8, ls=":")
    axes[0].set(xlabel="strain [-]", ylabel="line stress [N/m]",
                title=f"Loading curves, EC points (n_EC = {n_ec}) and n_EC = 1 secant")
    axes[0].set_ylim(0, 2.5 * sigma_max)
    axes[0].legend(fontsize=8)
    axes[1].set(xlabel="strain [-]", ylabel="force [N]", title="Forecasting steps (force profile)")
    axes[1].legend(fontsize=8)
    save_figure(fig, path, dpi=110)
