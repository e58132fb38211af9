"""Force-limited pulling's figure: violation rate against median efficiency, one point per model and
plan, from evaluation/pulling.declared (colour: the model; marker: the plan)."""

from __future__ import annotations

from pathlib import Path

from elastic_context.plots.figure import plt, save_figure

MARKERS = "osD^vP*X"


def plot_violation_efficiency(path: str | Path, panels: dict[str, dict[str, dict]], labels: dict[str, str],
                              targets: dict[str, tuple[float, float]]) -> None:
    """`panels`: {title: {model: {plan: {violation_rate, efficiency}}}}; `labels`: plan → legend text;
    `targets`: {title: (target violation rate, efficiency bar)}, drawn as dotted lines: a plan that
    holds both lies left of the vertical one and above the horizontal one."""
    fig, axes = plt.subplots(1, len(panels), figsize=(5.6 * len(panels), 4.2), squeeze=False)
    for axis, (title, models) in zip(axes[0], panels.items()):
        plans = list(dict.fromkeys(plan for by_plan in models.values() for plan in by_plan))
        colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
        for colour, (model, by_plan) in zip(colours, models.items()):
            for plan, values in by_plan.items():
                axis.plot(100 * values["violation_rate"], 100 * values["efficiency"], MARKERS[plans.index(plan) % len(MARKERS)],
                          color=colour, markerfacecolor="none", markersize=9, markeredgewidth=1.6)
        handles = [plt.Line2D([], [], color=c, marker="o", linestyle="", markerfacecolor="none", label=m)
                   for c, m in zip(colours, models)]
        handles += [plt.Line2D([], [], color="black", marker=MARKERS[i % len(MARKERS)], linestyle="", markerfacecolor="none",
                               label=labels.get(plan, plan)) for i, plan in enumerate(plans)]
        rate, efficiency = targets[title]
        axis.axvline(100 * rate, color="grey", linestyle=":", linewidth=1)
        axis.axhline(100 * efficiency, color="grey", linestyle=":", linewidth=1)
        handles.append(plt.Line2D([], [], color="grey", linestyle=":",
                                  label=f"targets: ≤ {100 * rate:g} % violated, ≥ {100 * efficiency:g} % efficiency"))
        axis.set(xlabel="violation rate [% of plans]", ylabel="median efficiency a*/a_opt [%]", title=title, ylim=(-5, 105))
        axis.legend(handles=handles, fontsize=7, loc="lower right")
    save_figure(fig, path, dpi=110)
