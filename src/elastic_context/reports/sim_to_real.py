"""Sim-to-real (beyond the paper; its draft planned it): do the real-world force models trained on the
simulated stretches forecast unseen real textiles as those trained on real textiles do, and the
reverse? Every comparison is a test on the distinct test textiles (elastic_context/stats/verdicts.py).

The comparisons, fixed before their numbers were read (2026-12-22):
- on the real textiles, per model, at every n_EC of train_real: the sim-trained runs' MSE against the
  real-trained (stitch K-fold) runs'. The claim is the paper draft's expectation, that "the elastic
  range in real world is more complex than what is currently possible to generate in simulation": a
  sim-trained model's error is HIGHER. One family a model, Holm over its n_EC values;
- on the real textiles, at every n_EC ≥ 1: the sim-trained runs against the no-learning monotone
  cubic through the EC points (does simulation teach anything the EC points do not say?);
- the reverse, on the simulated textiles: the real-trained runs against the sim-trained runs that
  held each one out (claim: HIGHER, the same expectation seen from the other side).

Added on 2026-12-24, after the MSE table above had been read (the glance asks which model transfers
best): on the real textiles, at every n_EC, the sim-trained EC-curve model against the sim-trained
paper MLP (`sim_trained/ec_curve_vs_mlp`).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from elastic_context.io import write_text_atomic
from elastic_context.plots.real_nec import MODEL_LABELS
from elastic_context.plots.sim_to_real import plot_mse_vs_nec
from elastic_context.reports import real as real_report
from elastic_context.reports import words
from elastic_context.stats.verdicts import as_json, compare_family, format_p, geometric_ratio_interval, per_textile

FAMILIES = {  # key suffix → (label, side tested on, first, second, claim or None, the first and second in words)
    "sim_vs_real_trained": ("trained on simulated vs on real textiles, tested on real ones", "real", "sim_trained",
                            "real_trained", words.HIGHER, "trained on simulated textiles", "trained on real ones"),
    "sim_trained_vs_cubic": ("trained on simulated textiles vs the monotone cubic, tested on real ones", "real",
                             "sim_trained", "cubic", None, "trained on simulated textiles", "the no-learning monotone cubic"),
    "real_vs_sim_trained_on_sim": ("trained on real vs on simulated textiles, tested on simulated ones", "sim",
                                   "real_trained", "sim_trained", words.HIGHER, "trained on real textiles",
                                   "trained on simulated ones"),
}
SIDES = {"real": "On the real textiles", "sim": "On the simulated textiles"}
BEST = ("sim_trained/ec_curve_vs_mlp", "ec_curve", "mlp")  # which model, trained on simulated textiles, forecasts real ones best


def scores(runs: dict, real_runs: dict[str, dict[int, dict[int, dict]]]) -> dict:
    """{"real" | "sim": {"sim_trained" | "real_trained": {model: {n_ec: {textile: MSE}}}, "cubic": {n_ec: …}}}:
    each textile's MSE averaged over the runs that tested it. `runs`: the stage's record
    (results/sim_to_real.json); `real_runs`: the stitch split's runs ({model: {n_ec: {seed: detail}}})."""
    models = list(real_runs)
    out = {"real": {"sim_trained": {}, "real_trained": {}}, "sim": {"sim_trained": {}, "real_trained": {}}}
    for model in models:
        n_ecs = sorted(real_runs[model])
        of = [r for r in runs["sim_trained"] if r["model"] == model]
        out["real"]["sim_trained"][model] = {n: per_textile(item for r in of if r["n_ec"] == n
                                                            for item in r["real_per_textile"].items()) for n in n_ecs}
        out["sim"]["sim_trained"][model] = {n: per_textile(item for r in of if r["n_ec"] == n
                                                           for item in r["sim_per_textile"].items()) for n in n_ecs}
        out["real"]["real_trained"][model] = {n: real_report.textile_scores(real_runs[model][n]) for n in n_ecs}
        on_sim = runs["real_trained_on_sim"][model]
        out["sim"]["real_trained"][model] = {n: per_textile(item for seed in sorted(on_sim[str(n)])
                                                            for item in on_sim[str(n)][seed].items()) for n in n_ecs}
    first = real_runs[models[0]]
    out["real"]["cubic"] = {n: real_report.textile_scores(first[n], key="pchip_reference_per_textile")
                            for n in sorted(first) if n >= 1}
    out["sim"]["cubic"] = {int(n): dict(mse) for n, mse in sorted(runs["cubic_on_sim"].items(), key=lambda i: int(i[0]))}
    return out


def summarize(runs: dict, real_runs: dict[str, dict[int, dict[int, dict]]], alpha: float, margin: float) -> dict:
    table = scores(runs, real_runs)
    models = list(real_runs)
    families = {}
    for model in models:
        for suffix, (label, side, first, second, claim, _a, _b) in FAMILIES.items():
            a = table[side][first][model]
            b = table[side][second] if second == "cubic" else table[side][second][model]
            pairs = {n: (a[n], b[n]) for n in sorted(a) if n in b and set(a[n]) & set(b[n])}
            if not pairs:
                continue
            families[f"{model}/{suffix}"] = {
                "label": f"{MODEL_LABELS.get(model, model).split(' (')[0]}: {label}", "model": model, "side": side,
                "suffix": suffix, "first": first, "second": second, "claim": claim, "verdicts": compare_family(pairs, alpha, margin),
                "intervals": {n: geometric_ratio_interval(*pair) for n, pair in pairs.items()}}
    key, first, second = BEST
    if first in models and second in models:
        a, b = table["real"]["sim_trained"][first], table["real"]["sim_trained"][second]
        pairs = {n: (a[n], b[n]) for n in sorted(a) if n in b and set(a[n]) & set(b[n])}
        families[key] = {
            "label": f"trained on simulated textiles: {_name(first)} vs {_name(second)}, tested on real ones",
            "model": first, "side": "real", "suffix": key, "first": first, "second": second, "claim": None,
            "verdicts": compare_family(pairs, alpha, margin),
            "intervals": {n: geometric_ratio_interval(*pair) for n, pair in pairs.items()}}
    return {"models": models, "scores": table, "families": families, "alpha": alpha, "margin": margin,
            "mapping": runs["mapping"], "sim_textiles": sorted(runs["sim_folds"]),
            "real_textiles": sorted({t for by_n in table["real"]["real_trained"].values() for s in by_n.values()
                                     for t in s}),
            "beyond_fraction": beyond_fraction(runs)}


def beyond_fraction(runs: dict) -> dict[str, dict[int, float]]:
    """{model: {n_ec: the share of real test frames past the sim-trained runs' training range}}, mean over runs."""
    shares: dict[str, dict[int, list[float]]] = {}
    for run in runs["sim_trained"]:
        share = float(np.mean(list(run["real_beyond_fraction"].values())))
        shares.setdefault(run["model"], {}).setdefault(int(run["n_ec"]), []).append(share)
    return {model: {n: float(np.mean(values)) for n, values in by_n.items()} for model, by_n in shares.items()}


def _name(model: str) -> str:
    return MODEL_LABELS.get(model, model).split(" (")[0]


def family_in_words(family: dict) -> str:
    """One family's verdicts as a sentence: where it was tested, the model, and what against what, each
    n_EC under its test's word."""
    verdicts = family["verdicts"]
    if family["suffix"] in FAMILIES:
        *_, first, second = FAMILIES[family["suffix"]]
        name = _name(family["model"])
        subject = f"{SIDES[family['side']]}, the {name} {first}"
        against = f"the {name} {second}" if family["second"] != "cubic" else second
    else:
        subject = f"{SIDES[family['side']]}, trained on simulated textiles, the {_name(family['first'])}"
        against = f"the {_name(family['second'])}"
    any_verdict = next(iter(verdicts.values()))
    return (f"{subject} against {against}, on {any_verdict.n} textiles: "
            f"{words.clauses({n: words.test_word(v) for n, v in verdicts.items()})}.")


def _label(model: str) -> str:
    return "the paper's MLP" if model == "mlp" else f"`{model}`"


def transfer_sentence(summary: dict, model: str) -> str:
    """`model`'s error on unseen real textiles, trained on simulated textiles against trained on real
    ones, in one sentence its family's verdicts choose (each n_EC under its test's word)."""
    family = summary["families"].get(f"{model}/sim_vs_real_trained")
    name = _label(model)
    if family is None:
        return f"{name[0].upper()}{name[1:]}: no sim-trained and real-trained runs on the same real textiles."
    verdicts = family["verdicts"]
    any_verdict = next(iter(verdicts.values()))
    lead = f"Trained on simulated textiles, {name} against itself trained on real ones, on {any_verdict.n} unseen real textiles"
    if all(v.too_few for v in verdicts.values()):
        return f"{lead}: {any_verdict.why_undecided()}."
    return f"{lead}: {words.clauses({n: words.test_word(v) for n, v in verdicts.items()})}."


def best_sentence(summary: dict) -> str | None:
    """Which model, trained on simulated textiles, forecasts the real ones best, as its family's tests say."""
    family = summary["families"].get(BEST[0])
    if family is None:
        return None
    verdicts = family["verdicts"]
    test_words = {n: words.test_word(v) for n, v in verdicts.items()}
    first, second = _label(BEST[1]), _label(BEST[2])
    lead = f"Both trained on simulated textiles, {first} against {second} on {next(iter(verdicts.values())).n} unseen real textiles"
    confirmed = [n for n, w in test_words.items() if w == words.BETTER]
    opposed = [n for n, w in test_words.items() if w == words.WORSE]
    verdict = (f": {first} transfers best at n_EC = {words.span(confirmed)}" if confirmed and not opposed
               else f": {second} transfers best at n_EC = {words.span(opposed)}" if opposed and not confirmed else "")
    return f"{lead}: {words.clauses(test_words)}{verdict}."


def markdown(summary: dict, figure: str = "figures/sim_to_real_mse_vs_nec.png") -> str:
    mapping = summary["mapping"]
    lines = [
        "# Sim-to-real: the real-world force models trained on simulated textiles",
        "",
        "Beyond the paper: its draft planned \"a sim-to-real force-prediction task\", to show that \"the elastic range",
        "in real world is more complex than what is currently possible to generate in simulation\".",
        "",
        "In brief:",
        "",
        *[f"- {sentence}" for sentence in summary["brief"]],
        "",
        "## The rule, fixed before the numbers were read",
        "",
        f"- The simulated textiles ({len(summary['sim_textiles'])}, PyBullet mass–spring cloths) enter as their context",
        "  stretch (the simulate stage's stage 1). Strain is kept; stress is mapped by the ratio of the two sides' EC",
        f"  stresses, σ_line = σ_sim × {mapping['real_sigma_max']:g} N/m / {mapping['sim_sigma_max_pa']:g} Pa "
        f"(= {mapping['scale']:.4g} N/m per Pa), so the simulated σ_max lands on the",
        "  real one and both sides' EC points sit at the same fractions of it. The cloth's physical line stress",
        f"  (force over its {mapping['side_m']:g} m width) would reach {mapping['physical_line_stress_at_sigma_max']:.3g} "
        "N/m at σ_max, where no real EC exists.",
        "- Sim-trained runs: for each model and n_EC, one per fold of a cross-validation over the simulated",
        "  textiles stratified over k (train_sim.folds), with train_real's recipe (epochs, lr, hidden, batch,",
        "  ec_curve's tail and range rule). Each forecasts every real textile, first trial the context and the others",
        "  the targets, exactly as a real-trained run forecasts its test textiles; a real textile's sim-trained MSE is",
        "  the mean over the folds' runs. Each also forecasts its held-out simulated textiles.",
        "- Real-trained runs: the stitch split's K-fold runs of train_real, every real textile tested once; on the",
        "  simulated textiles, every one of those runs forecasts every simulated textile (mean over the runs).",
        "- Tests: the exact signed-rank test on the distinct test textiles' log MSE ratios, two-sided, Holm over a",
        f"  family's n_EC values (α = {summary['alpha']:g}; equivalence by TOST within {summary['margin']:g}×: "
        "params.yaml `verdicts`).",
        "",
        "## Force MSE [N²], mean over the test textiles",
        "",
    ]
    table = summary["scores"]
    for side, title in (("real", f"Tested on the {len(summary['real_textiles'])} real textiles"),
                        ("sim", f"Tested on the {len(summary['sim_textiles'])} simulated textiles")):
        models = summary["models"]
        columns = [f"{MODEL_LABELS.get(m, m).split(' (')[0]}, trained on {w}" for m in models for w in ("sim", "real")]
        lines += [f"### {title}", "", "| n_EC | " + " | ".join(columns) + " | monotone cubic |",
                  "|---:|" + "---:|" * (len(columns) + 1)]
        for n in sorted(table[side]["sim_trained"][models[0]]):
            cells = [_mean_cell(table[side][w][m].get(n)) for m in models for w in ("sim_trained", "real_trained")]
            lines.append(f"| {n} | " + " | ".join(cells) + f" | {_mean_cell(table[side]['cubic'].get(n))} |")
        lines.append("")
    lines += ["## Paired comparisons", "",
              "The textiles, the first's wins, the geometric-mean MSE ratio (first/second) with its 95 % interval",
              "(resampling textiles), the test's p and the level it is held to.", "",
              "| comparison | n_EC | textiles | wins | ratio | 95 % interval | p | level | verdict |",
              "|---|---:|---:|---:|---:|---:|---:|---:|---|"]
    for family in summary["families"].values():
        for n, verdict in family["verdicts"].items():
            _effect, low, high = family["intervals"][n]
            level = format_p(verdict.threshold or None, 3)
            lines.append(f"| {family['label']} | {n} | {verdict.n} | {verdict.detail.get('wins', '—')} | "
                         f"{verdict.effect:.2f}× | {low:.2f}–{high:.2f} | {format_p(verdict.p, 3)} | {level} | "
                         f"{words.test_word(verdict)} |")
    lines += ["", real_report.LEVEL_LEGEND, "", "In words:", ""]
    lines += [f"- {family_in_words(family)}" for family in summary["families"].values()]
    shares = summary["beyond_fraction"].get(summary["models"][0], {})
    if shares:
        lines += ["", "A simulated stretch stops near σ_max, so the sim-trained runs' training range ends there, while a "
                      "real trial runs on past it: the share of real test frames beyond that range, mean over the runs, "
                      "is " + ", ".join(f"{100 * value:.0f} % at n_EC = {n}" for n, value in sorted(shares.items())) + "."]
    lines += ["", f"![MSE vs n_EC, sim-trained and real-trained]({figure})", ""]
    return "\n".join(lines)


def _mean_cell(scores: dict[str, float] | None) -> str:
    return "—" if not scores else f"{np.mean(list(scores.values())):.2f}"


def write_report(runs: dict, real_runs: dict[str, dict[int, dict[int, dict]]], out_dir: str | Path, alpha: float,
                 margin: float, stem: str = "sim_to_real", figure: str = "figures/sim_to_real_mse_vs_nec.png") -> dict:
    """<out_dir>/<stem>.md, its figure (at `figure`, relative to out_dir) and <stem>.json (the summary,
    every verdict): reports/sim_to_real.* for the stage."""
    out_dir = Path(out_dir)
    summary = summarize(runs, real_runs, alpha, margin)
    summary["brief"] = [transfer_sentence(summary, model) for model in summary["models"]]
    best = best_sentence(summary)
    if best:
        summary["brief"].append(best)
    plot_mse_vs_nec(out_dir / figure, summary)
    write_text_atomic(out_dir / f"{stem}.md", markdown(summary, figure))
    write_text_atomic(out_dir / f"{stem}.json", json.dumps(as_json(summary), indent=2) + "\n")
    return summary
