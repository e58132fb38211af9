"""The sim-to-real figure: force MSE against n_EC of the sim-trained, the real-trained and the
no-learning models, on the real textiles and on the simulated ones (reports/sim_to_real.py)."""

from __future__ import annotations

from pathlib import Path

from elastic_context.plots.figure import plt, save_figure
from elastic_context.plots.real_nec import MODEL_LABELS


def _mean(scores: dict[str, float]) -> float:
    return sum(scores.values()) / len(scores)


def plot_mse_vs_nec(path: str | Path, summary: dict) -> None:
    """Two panels, tested on real and on simulated textiles: per model, the mean over textiles of
    the sim-trained (solid) and the real-trained (dashed) runs, and the monotone cubic (dotted)."""
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    for axis, (side, title) in zip(axes, (("real", "tested on unseen real textiles"),
                                           ("sim", "tested on unseen simulated textiles"))):
        scores = summary["scores"][side]
        for model, colour, marker in zip(summary["models"], colours, "oD"):
            for trained, style in (("sim_trained", "-"), ("real_trained", "--")):
                by_n = scores[trained][model]
                n_ecs = sorted(int(n) for n in by_n if by_n[n])
                axis.plot(n_ecs, [_mean(by_n[n]) for n in n_ecs], style + marker, color=colour,
                          label=f"{MODEL_LABELS.get(model, model)}, trained on {trained.split('_')[0]}")
        cubic = scores["cubic"]
        n_ecs = sorted(int(n) for n in cubic if cubic[n])
        axis.plot(n_ecs, [_mean(cubic[n]) for n in n_ecs], ":v", color="grey", label="monotone cubic (no learning)")
        textiles = len({t for by_n in scores["real_trained"].values() for s in by_n.values() for t in s})
        axis.set(yscale="log", xlabel="n_EC", ylabel="force MSE [N²], mean over textiles",
                 xticks=sorted({int(n) for n in scores["cubic"]} | {0}), title=f"{title} ({textiles})")
        axis.legend(fontsize=7)
    save_figure(fig, path, dpi=110)
