"""Force-forecast figures: predicted vs measured force over the test textiles' displacement."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from elastic_context.io import atomic_path  # noqa: E402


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
    fig.suptitle(f"Real textiles, n_EC = {result.n_ec}, seed {result.seed}", fontsize=10)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=100, format="png")
    plt.close(fig)
