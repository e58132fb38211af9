"""The real-textile comparison (paper Fig. 6b): force MSE vs n_EC for every model family, beside the
no-learning references, per split family (`train_real.splits`), within and beyond each run's
training range; every comparison a test on the distinct test textiles (elastic_context/stats/verdicts.py).

Conventions: means ± standard deviations over seeds use ddof = 1 (a description, not a test). A
comparison pairs each test textile's MSE, averaged over the runs that tested it, across two models;
one comparison at every n_EC is one family, Holm-corrected. The references and the floor do not
depend on the model, so they are read from the first model's runs. Within/beyond MSEs are pooled
over a run's (or a textile's) test frames on either side of its training range (data/real_samples.py).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from elastic_context.io import write_text_atomic
from elastic_context.plots.real_nec import MODEL_LABELS, REFERENCES, plot_beyond, plot_mse_vs_nec
from elastic_context.stats.describe import sample_std
from elastic_context.training.records import read_run_detail
from elastic_context.reports import words
from elastic_context.stats.verdicts import (as_json, compare_family, format_p, geometric_ratio_interval, n_ec_list, no_worse,
                                      per_textile)

SPLIT_TITLES = {"stitch": "Stitch-stratified cross-validation ({n} unseen textiles per seed, stratified by stitch pattern; "
                          "{tested} distinct textiles tested)",
                "stretch": "The stretch split (the {n} stretchiest textiles unseen; its seeds change only the initial "
                           "weights, so its {tested} textiles are the independent units)"}


def collect(results_dir: str | Path, split: str, models, n_ecs, seeds) -> dict[str, dict[int, dict[int, dict]]]:
    """{model: {n_ec: {seed: detail}}} from results/train_real/<split>/<model>/<n_ec>/<seed>.json for
    exactly the runs of the params (a file left from an earlier params set is not read)."""
    return {model: {n_ec: {seed: read_run_detail(Path(results_dir) / split / model / str(n_ec) / f"{seed}.json")
                           for seed in seeds} for n_ec in n_ecs} for model in models}


def _mean_std(values) -> tuple[float | None, float | None]:
    """(mean, std over the values); the std is None for a single value: one seed has no spread to show."""
    values = np.asarray([v for v in values if v is not None], dtype=float)
    if values.size == 0:
        return None, None
    return float(values.mean()), (sample_std(values) if values.size > 1 else None)


def _per_seed(runs: dict[int, dict], key: str = "force_mse") -> list[float]:
    return [runs[seed][key] for seed in sorted(runs)]


def textile_scores(runs: dict[int, dict], key: str = "per_textile", side: str | None = None,
                   name: str = "model") -> dict[str, float]:
    """{test textile: MSE averaged over the runs (seeds) that tested it}: the independent unit. With
    `side` ("within" or "beyond"), the MSE of `name` (model or a reference) on that side of the
    training range, over the textiles that have such frames."""
    records = []
    for seed in sorted(runs):
        if side is None:
            records += list(runs[seed][key].items())
        else:
            for textile, scores in runs[seed]["range_per_textile"].get(name, {}).items():
                if scores[f"{side}_mse"] is not None:
                    records.append((textile, scores[f"{side}_mse"]))
    return per_textile(records)


CUBIC_WITHIN = {"side": "within", "name": "pchip_reference"}


def families(runs: dict[str, dict[int, dict[int, dict]]], alpha: float, margin: float) -> dict[str, dict]:
    """Every comparison the report states, as {family: {"label", "verdicts": {n_ec: Verdict}}}: each
    model at n_EC against n_EC = 1, each model against the monotone cubic within its training range,
    ec_curve against the paper MLP; better/worse/equivalent/undecided per n_EC, Holm over the family."""
    models = list(runs)
    first = runs[models[0]]
    out = {}
    for model in models:
        by_n = runs[model]
        label = MODEL_LABELS.get(model, model).split(" (")[0]
        if 1 in by_n:
            pairs = {n: (textile_scores(by_n[n]), textile_scores(by_n[1])) for n in sorted(by_n) if n != 1}
            if pairs:
                out[f"{model}/vs_nec1"] = {"label": f"{label}: n_EC = n vs n_EC = 1",
                                           "verdicts": compare_family(pairs, alpha, margin),
                                           "intervals": {n: geometric_ratio_interval(*pair) for n, pair in pairs.items()}}
        pairs = {n: (textile_scores(by_n[n], side="within"), textile_scores(first[n], **CUBIC_WITHIN))
                 for n in sorted(by_n) if n >= 1}
        pairs = {n: pair for n, pair in pairs.items() if pair[0] and pair[1]}
        if pairs:
            out[f"{model}/within_vs_pchip_reference"] = {"label": f"{label} vs monotone cubic, within the training range",
                                                         "verdicts": compare_family(pairs, alpha, margin),
                                                         "intervals": {n: geometric_ratio_interval(*pair)
                                                                       for n, pair in pairs.items()}}
        if model != "mlp" and "mlp" in runs:
            pairs = {n: (textile_scores(by_n[n]), textile_scores(runs["mlp"][n])) for n in sorted(by_n)}
            out[f"{model}/vs_mlp"] = {"label": f"{label} vs paper MLP", "verdicts": compare_family(pairs, alpha, margin)}
    return out


def beyond_verdicts(runs: dict[str, dict[int, dict[int, dict]]], model: str, alpha: float, margin: float) -> dict:
    """{n_ec: Verdict} of non-inferiority of `model` to the monotone cubic beyond the training range,
    on the textiles with beyond frames (Holm over the n_EC values that have such textiles)."""
    first = runs[next(iter(runs))]
    pairs = {n: (textile_scores(runs[model][n], side="beyond"),
                 textile_scores(first[n], side="beyond", name="pchip_reference"))
             for n in sorted(runs[model]) if n >= 1}
    pairs = {n: pair for n, pair in pairs.items() if set(pair[0]) & set(pair[1])}
    level = alpha / len(pairs) if pairs else alpha  # Bonferroni: each n_EC's non-inferiority at α/m
    return {n: no_worse(a, b, level, margin) for n, (a, b) in pairs.items()}


def summarize(runs: dict[str, dict[int, dict[int, dict]]], alpha: float = 0.05, margin: float = 1.25) -> dict:
    models = list(runs)
    first = runs[models[0]]
    rows = []
    for n_ec in sorted(first):
        row = {"n_ec": n_ec, "seeds": sorted(first[n_ec])}
        for model in models:
            row[f"{model}_mse_mean"], row[f"{model}_mse_std"] = _mean_std(_per_seed(runs[model][n_ec]))
        for key, _label in (*REFERENCES, ("floor", "floor")):
            row[f"{key}_mse_mean"], row[f"{key}_mse_std"] = _mean_std(_per_seed(first[n_ec], f"{key}_mse"))
        rows.append(row)
    ratios = {}
    for model in models:
        by_n = runs[model]
        if 0 in by_n and 1 in by_n:
            per_seed = {str(s): by_n[0][s]["force_mse"] / by_n[1][s]["force_mse"] for s in sorted(by_n[0])}
            ratios[model] = {"per_seed": per_seed, "min": float(min(per_seed.values()))}
    lowest = min(first)
    splits = {str(s): first[lowest][s]["test_textiles"] for s in sorted(first[lowest])}
    found = families(runs, alpha, margin)
    beyond = {model: beyond_verdicts(runs, model, alpha, margin) for model in models}
    textile_mse = {model: {n: textile_scores(runs[model][n]) for n in sorted(runs[model])} for model in models}
    cubic_mse = {n: textile_scores(first[n], key="pchip_reference_per_textile") for n in sorted(first) if n >= 1}
    return {"models": models, "rows": rows, "nec0_over_nec1": ratios, "splits": splits,
            "textile_mse": textile_mse, "cubic_textile_mse": cubic_mse,
            "tested_textiles": sorted({t for ids in splits.values() for t in ids}),
            "alpha": alpha, "margin": margin, "families": found, "beyond": beyond, "range_rows": range_rows(runs)}


RANGE_SCORED = ("pchip_reference", "reference", "floor")  # the references, read from the first model's runs


def range_rows(runs: dict[str, dict[int, dict[int, dict]]]) -> list[dict]:
    """Per n_EC: within/beyond MSE (mean over seeds with such frames) of every model and reference,
    the frames on each side, each model's beyond ratio to the monotone cubic and its wins per seed."""
    models = list(runs)
    first = runs[models[0]]
    rows = []
    for n_ec in sorted(first):
        seeds = sorted(first[n_ec])
        row = {"n_ec": n_ec, "u_max_per_seed": {str(s): first[n_ec][s]["train_range_u"][1] for s in seeds}}
        for side in ("within", "beyond"):
            row[f"{side}_frames"] = sum(first[n_ec][s]["range_scores"]["model"][f"{side}_frames"] for s in seeds)
        scored = [(m, runs[m][n_ec], "model") for m in models] + [(r, first[n_ec], r) for r in RANGE_SCORED]
        for name, by_seed, key in scored:
            for side in ("within", "beyond"):
                values = [by_seed[s]["range_scores"].get(key, {}).get(f"{side}_mse") for s in seeds]
                row[f"{name}_{side}_mse"], row[f"{name}_{side}_std"] = _mean_std(values)
        cubic = [first[n_ec][s]["range_scores"].get("pchip_reference", {}).get("beyond_mse") for s in seeds]
        for model in models:
            mine = [runs[model][n_ec][s]["range_scores"]["model"]["beyond_mse"] for s in seeds]
            pairs = [(a, b) for a, b in zip(mine, cubic) if a is not None and b is not None]
            row[f"{model}_beyond_ratio"] = (float(np.mean([a for a, _ in pairs]) / np.mean([b for _, b in pairs]))
                                            if pairs else None)
            row[f"{model}_beyond_wins"] = [sum(a < b for a, b in pairs), len(pairs)]
        rows.append(row)
    return rows


def declared_metrics(summary: dict) -> dict:
    """What `dvc exp show` compares (reports/real_nec.json, one of these per split family): the n_EC
    table, keyed `nec<n>`, and every model's and the monotone cubic's MSE beyond the training range;
    the paired comparisons and splits are in real_nec_detail.json."""
    rows = {f"nec{row['n_ec']}": row for row in summary["rows"]}
    names = [name for model in summary["models"] for name in (f"{model}_mse", f"{model}_std")]
    names += [f"{key}_mse" for key, _label in REFERENCES] + ["floor_mse"]
    declared = {}
    for name in names:
        column = f"{name.removesuffix('_std')}_mse_std" if name.endswith("_std") else f"{name}_mean"
        values = {key: row[column] for key, row in rows.items() if row[column] is not None}
        if values:
            declared[name] = values
    for name in [*summary["models"], "pchip_reference"]:
        values = {f"nec{row['n_ec']}": row[f"{name}_beyond_mse"] for row in summary["range_rows"]
                  if row[f"{name}_beyond_mse"] is not None}
        if values:
            declared[f"{name}_beyond_mse"] = values
    return declared


def _fmt(mean, std, digits=2) -> str:
    """mean ± std; the mean alone where there is no spread to show (one seed), or none (the same each seed)."""
    if mean is None:
        return "—"
    if std == 0.0:  # seeds that only change a learned model's weights leave a reference as it was
        return f"{mean:.{digits}f} (each seed)"
    return f"{mean:.{digits}f}" + ("" if std is None else f" ± {std:.{digits}f}")


def _verdict_row(label: str, n_ec: int, verdict) -> str:
    effect = "—" if verdict.effect is None else f"{verdict.effect:.3f}"
    level = format_p(verdict.threshold or None, 3)  # 0: Holm stopped before it; None: not tested
    return (f"| {label} | {n_ec} | {verdict.n} | {verdict.detail.get('wins', '—')} | {effect} | {format_p(verdict.p, 3)} | "
            f"{level} | {words.test_word(verdict)} |")


LEVEL_LEGEND = ("*level* —: not tested, because Holm's step-down stopped at a smaller p of its family, or because "
                "the comparison has too few textiles to decide (then its p is — too).")


def markdown(summaries: dict[str, dict]) -> str:
    lines = [
        "# Real textiles: force MSE vs EC dimension (paper Fig. 6b)",
        "",
        "In brief (the first split family):",
        "",
        *brief(summaries),
        "",
        "Force-forecasting MSE [N²] on unseen stitch-by-stitch textiles, mean ± std over seeds (ddof = 1).",
        "Learned: *paper MLP*, the paper's 2×8 MLP on [strain, log EC]; *EC curve*, the monotone cubic",
        "through (0, 0) and the EC points plus a learned correction in the strain relative to the last EC",
        "point (docs/data.md). No learning: the *linear* and the *monotone-cubic* curve through (0, 0) and",
        "the EC points, continued linearly past the last point; the *floor*, the context trial's own full",
        "loading curve. Every verdict is a test on the distinct test textiles (docs/statistics.md).",
    ]
    for split, summary in summaries.items():
        unseen = len(next(iter(summary["splits"].values())))
        title = SPLIT_TITLES.get(split, split).format(n=unseen, tested=len(summary["tested_textiles"]))
        lines += ["", f"## {title}", "", *_split_markdown(summary)]
    lines += ["", "![MSE vs n_EC](figures/real_mse_vs_nec.png)", "",
              "![MSE beyond the training range](figures/real_beyond_range.png)", ""]
    return "\n".join(lines)


def _split_markdown(summary: dict) -> list[str]:
    models = summary["models"]
    columns = [MODEL_LABELS.get(m, m) for m in models] + [label for _key, label in REFERENCES] + ["floor"]
    lines = [
        "| n_EC | " + " | ".join(columns) + " |",
        "|---:|" + "---:|" * len(columns),
    ]
    for row in summary["rows"]:
        cells = [_fmt(row[f"{m}_mse_mean"], row[f"{m}_mse_std"]) for m in models]
        cells += [_fmt(row[f"{key}_mse_mean"], row[f"{key}_mse_std"]) for key, _label in (*REFERENCES, ("floor", ""))]
        lines.append(f"| {row['n_ec']} | " + " | ".join(cells) + " |")
    lines += ["", "### Paired comparisons on the test textiles", "",
              "Each test textile's MSE, averaged over the runs that tested it, paired across the two models: the",
              "textiles, the wins of the first, the geometric-mean MSE ratio (first/second), the exact signed-rank",
              f"test's two-sided p and the level it is held to (Holm over the n_EC values of one comparison, α = "
              f"{summary['alpha']:g}). *equivalent*: no difference found, and a TOST puts the ratio within "
              f"{summary['margin']:g}× (params.yaml `verdicts.margin_ratio`; its p then shown).", "",
              "| comparison | n_EC | textiles | wins | ratio | p | level | verdict |",
              "|---|---:|---:|---:|---:|---:|---:|---|"]
    for family in summary["families"].values():
        for n_ec, verdict in family["verdicts"].items():
            lines.append(_verdict_row(family["label"], n_ec, verdict))
    lines += ["", LEVEL_LEGEND]
    for model, ratio in summary["nec0_over_nec1"].items():
        text = ", ".join(f"seed {s}: {r:.1f}×" for s, r in ratio["per_seed"].items())
        lines += ["", f"{MODEL_LABELS.get(model, model)}, n_EC = 0 over n_EC = 1 MSE ratio per seed: {text} "
                      f"(minimum {ratio['min']:.1f}×)."]
    lines += ["", "### Within and beyond the training range", "", *range_markdown(summary)]
    lines += ["", "### Test textiles per seed", ""]
    lines += [f"- seed {seed}: {', '.join(ids)}" for seed, ids in summary["splits"].items()]
    return lines


def range_markdown(summary: dict) -> list[str]:
    """The within/beyond table and the sentences its tests choose."""
    models, rows = summary["models"], summary["range_rows"]
    names = [(m, MODEL_LABELS.get(m, m).split(" (")[0]) for m in models] + [
        ("pchip_reference", "monotone cubic"), ("reference", "linear"), ("floor", "floor")]
    u_max = sorted({round(u, 3) for row in rows if row["n_ec"] >= 1 for u in row["u_max_per_seed"].values()})
    lines = [f"A test frame is *beyond* when its u = ε/ε(σ_max) exceeds the largest u of the run's training "
             f"samples (here {', '.join(f'{u:g}' for u in u_max) or '—'} over the runs with an EC; with n_EC = 0, "
             "u is the strain itself); MSE [N²] pooled over a run's "
             "frames on each side, mean ± std over the seeds that have such frames (ddof = 1). *ratio*: a model's "
             "beyond MSE over the monotone cubic's on the same frames (ratio of the means over seeds).", "",
             "| n_EC | frames within / beyond | " + " | ".join(f"{label}, within" for _, label in names) + " | "
             + " | ".join(f"{label}, beyond" for _, label in names) + " | "
             + " | ".join(f"{MODEL_LABELS.get(m, m).split(' (')[0]}/cubic beyond (wins)" for m in models) + " |",
             "|---:|---:|" + "---:|" * (2 * len(names) + len(models))]
    for row in rows:
        cells = [f"{row['within_frames']} / {row['beyond_frames']}"]
        cells += [_fmt(row[f"{n}_within_mse"], row[f"{n}_within_std"]) for n, _ in names]
        cells += [_fmt(row[f"{n}_beyond_mse"], row[f"{n}_beyond_std"]) for n, _ in names]
        for model in models:
            ratio, (wins, pairs) = row[f"{model}_beyond_ratio"], row[f"{model}_beyond_wins"]
            cells.append("—" if ratio is None else f"{ratio:.2f} ({wins}/{pairs})")
        lines.append(f"| {row['n_ec']} | " + " | ".join(cells) + " |")
    lines += ["", *[f"- {within_sentence(model, summary)}\n- {beyond_sentence(model, summary)}" for model in models]]
    return lines


def _label(model: str) -> str:
    return MODEL_LABELS.get(model, model).split(" (")[0]


def within_sentence(model: str, summary: dict) -> str:
    """Where, n_EC by n_EC, `model` beats the monotone cubic within its training range, as its tests say."""
    family = summary["families"].get(f"{model}/within_vs_pchip_reference")
    if family is None:
        return f"{_label(model)}: no run with an EC."
    verdicts = family["verdicts"]
    return (f"{_label(model)} within its training range against the monotone cubic, on "
            f"{next(iter(verdicts.values())).n} textiles: "
            f"{words.clauses({n: words.test_word(v) for n, v in verdicts.items()})} (p-values in the table).")


def beyond_sentence(model: str, summary: dict) -> str:
    """Whether `model` beyond its training range is no worse than the monotone cubic (non-inferiority
    within the margin, per n_EC with beyond frames), said as the tests say it."""
    verdicts = summary["beyond"].get(model, {})
    if not verdicts:
        return f"{_label(model)}: no test frame lies beyond the training range of these runs, so nothing is said about it there."
    held = [n for n, v in verdicts.items() if v.decided]
    open_ = [n for n, v in verdicts.items() if not v.decided]
    any_verdict = next(iter(verdicts.values()))
    text = f"{_label(model)} beyond its training range"
    if all(v.too_few for v in verdicts.values()):
        return f"{text}, against the monotone cubic: {any_verdict.why_undecided()}."
    if held:
        text += f" is no worse than the monotone cubic within {summary['margin']:g}× at {n_ec_list(held)}"
    if open_:
        text += (" and" if held else "") + f" is undecided against it at {n_ec_list(open_)}"
    text += f" ({any_verdict.test} on {any_verdict.n} textiles, each n_EC at α/{len(verdicts)})"
    if open_:
        text += ": " + verdicts[open_[0]].why_undecided()
    return text + "."


def larger_ec_family(summary: dict, model: str) -> dict[int, object]:
    """`model`'s verdicts at n_EC ≥ 2 against n_EC = 1 (paper Fig. 6b's claim), from its family."""
    family = summary["families"].get(f"{model}/vs_nec1", {"verdicts": {}})
    return {n: verdict for n, verdict in family["verdicts"].items() if n >= 2}


def fig6b_sentence(summary: dict, model: str) -> str:
    """Fig. 6b's question (does n_EC > 1 beat n_EC = 1?) for `model`, in the words its tests choose: the
    paper's word for the paper's MLP (the claim is the paper's), the tests' own for the EC-curve model (ours)."""
    verdicts = larger_ec_family(summary, model)
    lead = "The paper's MLP" if model == "mlp" else f"`{model}` (ours)"
    if not verdicts:
        return f"{lead}: no run at n_EC > 1 and n_EC = 1 to compare."
    any_verdict = next(iter(verdicts.values()))
    test_words = {n: words.test_word(v) for n, v in verdicts.items()}
    why = f" ({any_verdict.why_undecided()})" if all(v.too_few for v in verdicts.values()) else ""
    if model != "mlp":
        return f"{lead} against n_EC = 1, on {any_verdict.n} unseen textiles: {words.clauses(test_words)}{why}."
    word, because = words.claim_summary(test_words, words.LOWER)
    return (f"{lead}, Fig. 6b's claim that n_EC = {words.span(verdicts)} beat n_EC = 1: {word} on {any_verdict.n} unseen "
            f"textiles ({because}){why}.")


def brief(summaries: dict[str, dict]) -> list[str]:
    """The section's answer in a few sentences, on the first split family (its tests named once)."""
    summary = next(iter(summaries.values()))
    lines = [f"- {fig6b_sentence(summary, model)}" for model in summary["models"]]
    if "ec_curve" in summary["models"]:
        lines.append(f"- {within_sentence('ec_curve', summary)}")
    return lines + ["", "Each verdict: the exact signed-rank test on the distinct test textiles, Holm over n_EC "
                        "(docs/statistics.md); the p-values are in the tables below."]


def plot_csv(summary: dict) -> str:
    columns = [f"{m}_mse_mean" for m in summary["models"]] + [f"{k}_mse_mean" for k, _l in REFERENCES] + ["floor_mse_mean"]
    lines = [",".join(["n_ec", *columns])]
    lines += [",".join([str(r["n_ec"]), *("" if r[c] is None else repr(r[c]) for c in columns)]) for r in summary["rows"]]
    return "\n".join(lines) + "\n"


def write_report(results_dir: str | Path, out_dir: str | Path, splits, models, n_ecs, seeds, alpha: float = 0.05,
                 margin: float = 1.25) -> dict[str, dict]:
    """Every split family's summary; the n_EC figure and plot data are the first split's. `seeds`: a
    list, or a function of the split giving its seeds (`TrainRealConfig.seeds_of`)."""
    out_dir = Path(out_dir)
    seeds_of = seeds if callable(seeds) else lambda _split: seeds
    summaries = {split: summarize(collect(results_dir, split, models, n_ecs, seeds_of(split)), alpha, margin)
                 for split in splits}
    first = summaries[splits[0]]
    plot_mse_vs_nec(out_dir / "figures" / "real_mse_vs_nec.png", first)
    plot_beyond(out_dir / "figures" / "real_beyond_range.png", summaries)
    write_text_atomic(out_dir / "real_nec.md", markdown(summaries))
    write_text_atomic(out_dir / "real_nec_plot.csv", plot_csv(first))
    write_text_atomic(out_dir / "real_nec_detail.json", json.dumps(as_json(summaries), indent=2) + "\n")
    # the first split family's table at the top (stable `dvc exp show` columns), every other one under its name
    declared = {**declared_metrics(first), **{split: declared_metrics(summaries[split]) for split in splits[1:]}}
    write_text_atomic(out_dir / "real_nec.json", json.dumps(declared, indent=2) + "\n")
    return summaries
