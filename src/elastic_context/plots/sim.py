"""Simulated-textile figures: stress–strain with EC points (paper Fig. 3) and the task force."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from elastic_context import ec
from elastic_context.plots.figure import plt, save_figure


def plot_stress_strain(path: str | Path, episodes: dict, sigma_max_pa: float, a_max_m: float, count: int = 5) -> None:
    ks = sorted(episodes)
    chosen = [ks[i] for i in np.unique(np.linspace(0, len(ks) - 1, min(count, len(ks))).round().astype(int))]
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    colors = plt.cm.viridis(np.linspace(0, 0.9, len(chosen)))
    for k, color in zip(chosen, colors):
        episode = episodes[k]
        axes[0].plot(episode.stretch_strain, episode.stretch_stress / 1e3, color=color, label=f"k = {k:g}")
        n = max(episode.ec)
        stresses = ec.ec_stresses(n, sigma_max_pa)
        axes[0].plot(stresses / episode.ec[n], stresses / 1e3, "o", color=color, ms=4)
        displacement = np.linspace(0, a_max_m, episode.force.size) * 100
        axes[1].plot(displacement, episode.force, color=color, label=f"k = {k:g}")
    axes[0].axhline(sigma_max_pa / 1e3, color="grey", ls=":", lw=0.8)
    axes[0].set(xlabel="strain [-]", ylabel="stress [kPa]", title=f"Context stretch, EC points (n_EC = {n})")
    axes[1].set(xlabel="gripper displacement since contact [cm]", ylabel="force [N]", title="Dressing task force")
    axes[0].legend(fontsize=8)
    axes[1].legend(fontsize=8)
    save_figure(fig, path, dpi=110)
