"""Force-limited pulling's figure: violation rate against median efficiency per model, one point per
plan (uncalibrated, then each calibrated rate), from reports/pulling.declared."""

from __future__ import annotations

import math
from pathlib import Path

from elastic_context.plots.figure import plt, save_figure


def plot_violation_efficiency(path: str | Path, panels: dict[str, dict[str, dict]], margins: dict[str, dict[str, list]]) -> None:
    """`panels`: {title: {model: {plan: {violation_rate, efficiency}}}}; `margins`: {title: {model:
    [plans whose margin is infinite]}}, drawn as open markers (the plan never pulls)."""
    fig, axes = plt.subplots(1, len(panels), figsize=(5.4 * len(panels), 4.0), squeeze=False)
    for axis, (title, models) in zip(axes[0], panels.items()):
        for (model, plans), marker in zip(models.items(), "os^Dv<>"):
            names = list(plans)
            xs = [100 * plans[name]["violation_rate"] for name in names]
            ys = [100 * plans[name]["efficiency"] for name in names]
            line, = axis.plot(xs, ys, "-", alpha=0.5, label=model)
            for name, x, y in zip(names, xs, ys):
                never = name in margins.get(title, {}).get(model, [])
                axis.plot(x, y, marker, color=line.get_color(), markerfacecolor="none" if never else line.get_color())
                axis.annotate(name.replace("alpha", "α=").replace("uncalibrated", "δ=0"), (x, y), fontsize=6,
                              xytext=(3, 3), textcoords="offset points")
        axis.axvline(5, color="grey", linestyle=":", linewidth=1)
        axis.set(xlabel="violation rate [% of plans]", ylabel="median efficiency a*/a_opt [%]", title=title,
                 xlim=(-2, max(5, math.ceil(max(axis.get_xlim()[1], 10)))), ylim=(-5, 105))
        axis.legend(fontsize=7)
    save_figure(fig, path, dpi=110)
