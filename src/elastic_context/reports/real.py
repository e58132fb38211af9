"""The real-textile comparison (paper Fig. 6b): force MSE vs n_EC for every model family, beside the
no-learning references, with paired tests per seed and per (seed, test textile); per split family
(`train_real.splits`), and within and beyond each run's training range.

Conventions: means ± standard deviations over seeds use ddof = 1. Paired tests are those of
reports/stats.py (t-test on log MSE, two-sided p). The references and the floor do not depend on the
model, so they are read from the first model's runs. Within/beyond MSEs are pooled over a run's test
frames on either side of its training range (data/real_samples.py), then averaged over the seeds
that have such frames; the beyond ratio of a model to the monotone cubic is the ratio of those means.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from elastic_context.io import write_text_atomic
from elastic_context.plots.real_nec import MODEL_LABELS, REFERENCES, plot_beyond, plot_mse_vs_nec
from elastic_context.reports.runs import read_run_detail
from elastic_context.reports.stats import format_p, paired, sample_std



SPLIT_TITLES = {"stitch": "Stitch-stratified splits ({n} unseen textiles per seed, stratified by stitch pattern)",
                "stretch": "The stretch split (the {n} stretchiest textiles unseen)"}
# the tolerance of "no worse than the no-learning curve it corrects" beyond the training range
BEYOND_TOLERANCE = 1.05


def collect(results_dir: str | Path, split: str, models, n_ecs, seeds) -> dict[str, dict[int, dict[int, dict]]]:
    """{model: {n_ec: {seed: detail}}} from results/train_real/<split>/<model>/<n_ec>/<seed>.json for
    exactly the runs of the params (a file left from an earlier params set is not read)."""
    return {model: {n_ec: {seed: read_run_detail(Path(results_dir) / split / model / str(n_ec) / f"{seed}.json")
                           for seed in seeds} for n_ec in n_ecs} for model in models}


def _mean_std(values) -> tuple[float | None, float | None]:
    values = np.asarray([v for v in values if v is not None], dtype=float)
    if values.size == 0:
        return None, None
    return float(values.mean()), sample_std(values)


def _per_seed(runs: dict[int, dict], key: str = "force_mse") -> list[float]:
    return [runs[seed][key] for seed in sorted(runs)]


def _per_textile(runs: dict[int, dict], key: str = "per_textile") -> list[float]:
    return [runs[seed][key][textile] for seed in sorted(runs) for textile in sorted(runs[seed][key])]


MODEL_SCORES = ("force_mse", "per_textile")  # a run's (mean, per-test-textile) keys for the model itself
PCHIP_SCORES = ("pchip_reference_mse", "pchip_reference_per_textile")


def _compare(a_runs, b_runs, b_scores: tuple[str, str] = MODEL_SCORES) -> dict:
    """Paired over seeds and over (seed, test textile): a's model MSE against b's `b_scores` on the same splits."""
    mean_key, textile_key = b_scores
    return {"per_seed": paired(_per_seed(a_runs), _per_seed(b_runs, mean_key)),
            "per_textile": paired(_per_textile(a_runs), _per_textile(b_runs, textile_key))}


def summarize(runs: dict[str, dict[int, dict[int, dict]]]) -> dict:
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
    comparisons: dict[str, dict] = {}
    for model in models:
        by_n = runs[model]
        if 1 in by_n:
            for n_ec in sorted(by_n):
                if n_ec != 1:
                    comparisons[f"{model}/nec{n_ec}_vs_nec1"] = _compare(by_n[n_ec], by_n[1])
            if 0 in by_n:
                ratios = {str(s): by_n[0][s]["force_mse"] / by_n[1][s]["force_mse"] for s in sorted(by_n[0])}
                comparisons[f"{model}/nec0_over_nec1_ratio_per_seed"] = ratios
                comparisons[f"{model}/nec0_over_nec1_min_ratio"] = float(min(ratios.values()))
        if model != "mlp":
            for n_ec in sorted(n for n in by_n if n >= 1):
                comparisons[f"{model}/nec{n_ec}_vs_pchip_reference"] = _compare(by_n[n_ec], first[n_ec], PCHIP_SCORES)
            if "mlp" in runs:
                for n_ec in sorted(by_n):
                    comparisons[f"{model}/nec{n_ec}_vs_mlp"] = _compare(by_n[n_ec], runs["mlp"][n_ec])
    lowest = min(first)
    splits = {str(s): first[lowest][s]["test_textiles"] for s in sorted(first[lowest])}
    return {"models": models, "rows": rows, "comparisons": comparisons, "splits": splits,
            "range_rows": range_rows(runs)}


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
    return "—" if mean is None else f"{mean:.{digits}f} ± {std:.{digits}f}"


def _comparison_row(label: str, value: dict) -> str:
    seed, textile = value["per_seed"], value["per_textile"]
    return (f"| {label} | {seed['wins']} / {seed['pairs']} | {seed['geo_mean_ratio']:.3f} | "
            f"{format_p(seed['p_value_log_paired_t'])} | {textile['wins']} / {textile['pairs']} | "
            f"{textile['geo_mean_ratio']:.3f} | {format_p(textile['p_value_log_paired_t'])} |")


def markdown(summaries: dict[str, dict]) -> str:
    lines = [
        "# Real textiles: force MSE vs EC dimension (paper Fig. 6b)",
        "",
        "In a paragraph (the README's):",
        "",
        readme_paragraph(summaries),
        "",
        "Force-forecasting MSE [N²] on unseen stitch-by-stitch textiles, mean ± std over seeds (ddof = 1).",
        "Learned: *paper MLP*, the paper's 2×8 MLP on [strain, log EC]; *EC curve*, the monotone cubic",
        "through (0, 0) and the EC points plus a learned correction in the strain relative to the last EC",
        "point (docs/data.md). No learning: the *linear* and the *monotone-cubic* curve through (0, 0) and",
        "the EC points, continued linearly past the last point; the *floor*, the context trial's own full",
        "loading curve.",
    ]
    for split, summary in summaries.items():
        unseen = len(next(iter(summary["splits"].values())))
        lines += ["", f"## {SPLIT_TITLES.get(split, split).format(n=unseen)}", "", *_split_markdown(summary)]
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
    comparisons = summary["comparisons"]
    lines += ["", "### Paired comparisons (same split per seed)", "",
              "Wins of the first against the second, geometric-mean MSE ratio (first/second) and the paired",
              "t-test on log MSE (two-sided p), over seeds and over (seed, test textile) pairs.", "",
              "| comparison | wins / seeds | ratio | p | wins / (seed, textile) | ratio | p |",
              "|---|---:|---:|---:|---:|---:|---:|"]
    for key, value in comparisons.items():
        model, name = key.split("/", 1)
        label = MODEL_LABELS.get(model, model).split(" (")[0]
        n_ec = name[3:name.index("_")] if name.startswith("nec") else ""
        if name.endswith("_vs_nec1"):
            lines.append(_comparison_row(f"{label}: n_EC = {n_ec} vs n_EC = 1", value))
        elif name.endswith("_vs_pchip_reference"):
            lines.append(_comparison_row(f"{label} vs monotone-cubic reference, n_EC = {n_ec}", value))
        elif name.endswith("_vs_mlp"):
            lines.append(_comparison_row(f"{label} vs paper MLP, n_EC = {n_ec}", value))
    for model in models:
        per_seed = comparisons.get(f"{model}/nec0_over_nec1_ratio_per_seed")
        if per_seed:
            text = ", ".join(f"seed {s}: {r:.1f}×" for s, r in per_seed.items())
            lines += ["", f"{MODEL_LABELS.get(model, model)}, n_EC = 0 over n_EC = 1 MSE ratio per seed: {text} "
                          f"(minimum {comparisons[f'{model}/nec0_over_nec1_min_ratio']:.1f}×)."]
    lines += ["", "### Within and beyond the training range", "", *range_markdown(summary)]
    lines += ["", "### Test textiles per seed", ""]
    lines += [f"- seed {seed}: {', '.join(ids)}" for seed, ids in summary["splits"].items()]
    return lines


def range_markdown(summary: dict) -> list[str]:
    """The within/beyond table and the sentence its numbers choose."""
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
    lines += ["", *[f"{within_sentence(model, rows)} {beyond_sentence(model, rows)}" for model in models]]
    return lines


def n_ec_list(values: list[int]) -> str:
    return "n_EC = " + (", ".join(map(str, values[:-1])) + " and " if len(values) > 1 else "") + str(values[-1])


def within_split(model: str, rows: list[dict]) -> tuple[list[int], list[int]]:
    """(n_EC ≥ 1 values at which `model`'s MSE within its training range, mean over seeds, is below
    the monotone cubic's on the same frames, those at which it is not)."""
    scored = [(row["n_ec"], row[f"{model}_within_mse"], row["pchip_reference_within_mse"]) for row in rows
              if row["n_ec"] >= 1 and row[f"{model}_within_mse"] is not None]
    return [n for n, m, c in scored if m < c], [n for n, m, c in scored if m >= c]


def within_sentence(model: str, rows: list[dict]) -> str:
    """Where, n_EC by n_EC, `model` beats the monotone cubic within its training range, and where not."""
    label = MODEL_LABELS.get(model, model).split(" (")[0]
    better, worse = within_split(model, rows)
    if not better and not worse:
        return f"{label}: no run with an EC."
    if not worse:
        return f"{label} within its training range beats the monotone cubic at every n_EC ≥ 1 ({n_ec_list(better)})."
    if not better:
        return f"{label} within its training range beats the monotone cubic at no n_EC (not at {n_ec_list(worse)})."
    return f"{label} within its training range beats the monotone cubic at {n_ec_list(better)}, not at {n_ec_list(worse)}."


README_LEAD = "**Real textiles**"


def readme_paragraph(summaries: dict[str, dict], model: str = "ec_curve") -> str:
    """The README's words on the real textiles, each clause chosen by the report's numbers (the
    report stage writes it into reports/real_nec.md): per split, where `model` beats the monotone
    cubic within its training range, n_EC by n_EC, and whether it stays near the cubic past it."""
    clauses = []
    for split, summary in summaries.items():
        if model not in summary["models"]:
            continue
        rows = summary["range_rows"]
        better, worse = within_split(model, rows)
        within = ("at every n_EC" if not worse else "at no n_EC" if not better
                  else f"at {n_ec_list(better)} but not at {n_ec_list(worse)}")
        beyond = [(row["n_ec"], row[f"{model}_beyond_ratio"]) for row in rows
                  if row["n_ec"] >= 1 and row[f"{model}_beyond_ratio"] is not None]
        far = [n for n, r in beyond if r > BEYOND_TOLERANCE]
        past = ("" if not beyond else "; past its training range it is no worse than the cubic"
                if not far else f"; past its training range it is worse than the cubic at {n_ec_list(far)}")
        clauses.append(f"on the {split} split {within}{past}")
    if not clauses:
        return f"{README_LEAD}: no {model} run."
    return (f"{README_LEAD} (paper Fig. 6b, `reports/real_nec.md`): against the monotone cubic through the same EC "
            f"points, `{model}` forecasts the force of unseen textiles better within its training range "
            + "; ".join(clauses) + ".")


def beyond_sentence(model: str, rows: list[dict]) -> str:
    """Whether `model` beyond its training range stays within BEYOND_TOLERANCE of the monotone cubic
    at every n_EC ≥ 1 that has beyond frames, said as the numbers say it."""
    label = MODEL_LABELS.get(model, model).split(" (")[0]
    scored = [(row["n_ec"], row[f"{model}_beyond_ratio"]) for row in rows
              if row["n_ec"] >= 1 and row[f"{model}_beyond_ratio"] is not None]
    if not scored:
        return f"{label}: no test frame lies beyond the training range of these runs, so nothing is said about it there."
    worse = [(n, r) for n, r in scored if r > BEYOND_TOLERANCE]
    span = f"{min(r for _, r in scored):.2f}–{max(r for _, r in scored):.2f}×"
    if not worse:
        return (f"{label} beyond its training range stays within {BEYOND_TOLERANCE:g}× of the monotone cubic at "
                f"every n_EC ≥ 1 with such frames ({span}).")
    listed = ", ".join(f"n_EC = {n}: {r:.2f}×" for n, r in worse)
    return f"{label} beyond its training range is worse than the monotone cubic by more than {BEYOND_TOLERANCE:g}× at {listed}."


def plot_csv(summary: dict) -> str:
    columns = [f"{m}_mse_mean" for m in summary["models"]] + [f"{k}_mse_mean" for k, _l in REFERENCES] + ["floor_mse_mean"]
    lines = [",".join(["n_ec", *columns])]
    lines += [",".join([str(r["n_ec"]), *("" if r[c] is None else repr(r[c]) for c in columns)]) for r in summary["rows"]]
    return "\n".join(lines) + "\n"


def write_report(results_dir: str | Path, out_dir: str | Path, splits, models, n_ecs, seeds) -> dict[str, dict]:
    """Every split family's summary; the n_EC figure and plot data are the first split's."""
    out_dir = Path(out_dir)
    summaries = {split: summarize(collect(results_dir, split, models, n_ecs, seeds)) for split in splits}
    first = summaries[splits[0]]
    plot_mse_vs_nec(out_dir / "figures" / "real_mse_vs_nec.png", first)
    plot_beyond(out_dir / "figures" / "real_beyond_range.png", summaries)
    write_text_atomic(out_dir / "real_nec.md", markdown(summaries))
    write_text_atomic(out_dir / "real_nec_plot.csv", plot_csv(first))
    write_text_atomic(out_dir / "real_nec_detail.json", json.dumps(summaries, indent=2) + "\n")
    # the first split family's table at the top (stable `dvc exp show` columns), every other one under its name
    declared = {**declared_metrics(first), **{split: declared_metrics(summaries[split]) for split in splits[1:]}}
    write_text_atomic(out_dir / "real_nec.json", json.dumps(declared, indent=2) + "\n")
    return summaries
