"""Table I: rollout force and graph errors of the simulated-textile GNNs beside the paper's numbers,
paired comparisons across seeds and (seed, test textile) pairs, the ratios baseline/ec1 and
ec1/oracle with bootstrap intervals, the forecasts of baseline vs ec1 (paper Fig. 5), and the
rollout force error against k (where the baseline fails)."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from elastic_context.errors import DataError
from elastic_context.io import write_text_atomic
from elastic_context.plots.table1 import plot_error_by_k, plot_forecasts, plot_ratios
from elastic_context.stats.describe import sample_std
from elastic_context.stats.comparisons import ratio_of_means
from elastic_context.reports import words
from elastic_context.training.records import MM2_PER_M2, read_run_detail
from elastic_context.stats.verdicts import (BETTER, EQUIVALENT, UNDECIDED, WORSE, as_json, format_p, per_textile,
                                      unpaired)
from elastic_context.stats.verdicts import compare as compare_textiles

PAPER_TABLE_1 = {  # force error [N], graph error [m], mean ± std over 20 test textiles (paper Table I)
    "oracle": ((0.207, 0.239), (0.885, 0.301)),
    "baseline": ((3.169, 2.434), (0.921, 0.292)),
    "ec1": ((0.269, 0.301), (0.896, 0.234)),
    "ec2": ((0.235, 0.108), (1.108, 0.411)),
    "ec5": ((0.246, 0.247), (1.206, 0.409)),
}
ORDER = ["oracle", "baseline", "ec1", "ec2", "ec5"]


COMPARISONS = (("ec1", "baseline"), ("ec1", "oracle"), ("ec2", "ec1"), ("ec5", "ec1"))
RATIOS = (("baseline", "ec1"), ("ec1", "oracle"))  # (numerator, denominator) of the headline ratios
GRAPH_RATIOS = (("ec1", "baseline"),)  # the graph error the paper calls comparable across variants


def collect(results_dir: str | Path, variants, seeds) -> dict[str, dict[int, dict]]:
    """{variant: {seed: metrics}} for exactly the runs of the params."""
    return {variant: {seed: read_run_detail(Path(results_dir) / variant / f"{seed}.json") for seed in seeds}
            for variant in variants}


def textile_pairs(runs: dict[str, dict[int, dict]], a: str, b: str,
                  key: str = "force_mse") -> list[tuple[int, str, float, float]]:
    """(seed, k, `key` of a, `key` of b) for every (seed, test textile) both runs share."""
    return [(s, k, runs[a][s]["per_textile"][k][key], runs[b][s]["per_textile"][k][key])
            for s in sorted(set(runs[a]) & set(runs[b])) for k in runs[a][s]["per_textile"]]


def textile_errors(runs: dict[str, dict[int, dict]], variant: str, key: str = "force_mse") -> dict[str, float]:
    """{k: `key` averaged over the runs that tested that textile}: the independent unit."""
    return per_textile((k, value[key]) for run in runs[variant].values() for k, value in run["per_textile"].items())


def compare(runs: dict[str, dict[int, dict]], a: str, b: str, alpha: float = 0.05, margin: float = 1.25,
            key: str = "force_mse"):
    """a vs b on the textiles both tested (their `key` averaged over runs): one Verdict."""
    return compare_textiles(textile_errors(runs, a, key), textile_errors(runs, b, key), alpha, margin)


def ratio_interval(runs: dict[str, dict[int, dict]], numerator: str, denominator: str, reading: str = "mse",
                   key: str = "force_mse") -> dict:
    """Ratio of mean errors (`key`: force or graph MSE) over the (seed, test textile) pairs with its
    bootstrap interval, and the same ratio within each seed. `reading`: "mse" compares mean MSEs;
    "rms" compares mean root-MSEs (each pair's rollout RMS error), the paper's [N] read literally."""
    transform = {"mse": np.asarray, "rms": np.sqrt}[reading]
    pairs = [(s, k, float(transform(x)), float(transform(y)))
             for s, k, x, y in textile_pairs(runs, numerator, denominator, key)]
    result = ratio_of_means([x for _, _, x, _ in pairs], [y for _, _, _, y in pairs])
    result["per_seed"] = {str(seed): float(np.mean([x for s, _, x, _ in pairs if s == seed])
                                           / np.mean([y for s, _, _, y in pairs if s == seed]))
                          for seed in sorted({s for s, _, _, _ in pairs})}
    result["min_per_seed"] = min(result["per_seed"].values())
    return result


def spread(values) -> float:
    """std (ddof = 1) / mean: how skewed a column of errors is across test textiles."""
    return sample_std(values) / float(np.mean(values))


def units_reading(runs: dict[str, dict[int, dict]]) -> dict | None:
    """Which reading of the paper's units its own numbers support: the spread (std/mean) of each of
    its Table I force rows against ours as MSEs and as RMS errors (√MSE per test textile); the
    reading whose spreads lie closer (mean |log| of the paper's over ours) is the supported one. A
    squared error is skewed across textiles, its root much less, so the spread tells them apart."""
    force = {v: np.array([e["force_mse"] for run in runs[v].values() for e in run["per_textile"].values()])
             for v in ORDER if v in runs and v in PAPER_TABLE_1}
    shown = [v for v, errors in force.items() if errors.size > 1 and np.ptp(errors) > 0]  # a spread needs two distinct errors
    if not shown:
        return None
    paper = {v: PAPER_TABLE_1[v][0][1] / PAPER_TABLE_1[v][0][0] for v in shown}
    ours = {"mse": {v: spread(force[v]) for v in shown}, "rms": {v: spread(np.sqrt(force[v])) for v in shown}}
    distance = {reading: float(np.mean([abs(np.log(paper[v] / spreads[v])) for v in shown])) for reading, spreads in ours.items()}
    supported = min(distance, key=distance.get)
    # how often the same reading is the closer one when our textiles are resampled (a bootstrap test)
    rng = np.random.default_rng(0)
    agree = 0
    for _ in range(UNITS_RESAMPLES):
        drawn = {v: force[v][rng.integers(0, force[v].size, force[v].size)] for v in shown}
        near = {reading: np.mean([abs(np.log(paper[v] / max(spread(transform(drawn[v])), 1e-12))) for v in shown])
                for reading, transform in (("mse", np.asarray), ("rms", np.sqrt))}
        agree += min(near, key=near.get) == supported
    return {"paper_spread": paper, "mse_spread": ours["mse"], "rms_spread": ours["rms"], "distance": distance,
            "supported": supported, "bootstrap_agreement": agree / UNITS_RESAMPLES}


UNITS_RESAMPLES = 2000


def error_by_k_extremes(runs: dict[str, dict[int, dict]], alpha: float = 0.05) -> dict | None:
    """The baseline's force MSE on the test textiles in the lowest and highest fifth of the tested k
    against the rest, per textile, and the Mann–Whitney verdict of outer against inner."""
    errors = textile_errors(runs, "baseline")
    ks = np.array([float(k) for k in errors])
    low, high = np.quantile(ks, [0.2, 0.8])
    outer = [e for k, e in errors.items() if float(k) <= low or float(k) >= high]
    inner = [e for k, e in errors.items() if low < float(k) < high]
    if not outer or not inner:
        return None
    return {"outer_mean": float(np.mean(outer)), "inner_mean": float(np.mean(inner)),
            "outer_over_inner": float(np.mean(outer) / np.mean(inner)), "verdict": unpaired(outer, inner, alpha)}


def summarize(runs: dict[str, dict[int, dict]], alpha: float = 0.05, margin: float = 1.25) -> dict:
    rows = {}
    for variant, seeds in runs.items():
        force = [v["force_mse"] for run in seeds.values() for v in run["per_textile"].values()]
        graph = [v["graph_mse"] for run in seeds.values() for v in run["per_textile"].values()]
        rows[variant] = {"seeds": sorted(seeds), "n": len(force),
                         "force_mse_mean": float(np.mean(force)), "force_mse_std": sample_std(force),
                         "graph_mse_mean": float(np.mean(graph)), "graph_mse_std": sample_std(graph)}
    present = [(a, b) for a, b in COMPARISONS if a in runs and b in runs]
    comparisons = {f"{a}_vs_{b}": compare(runs, a, b, alpha, margin) for a, b in present}
    graph_comparisons = {f"{a}_vs_{b}": compare(runs, a, b, alpha, margin, "graph_mse") for a, b in present}
    intervals = {f"{a}_over_{b}": ratio_interval(runs, a, b) for a, b in RATIOS if a in runs and b in runs}
    rms_intervals = {f"{a}_over_{b}": ratio_interval(runs, a, b, "rms") for a, b in RATIOS if a in runs and b in runs}
    graph_intervals = {f"{a}_over_{b}": ratio_interval(runs, a, b, key="graph_mse")
                       for a, b in GRAPH_RATIOS if a in runs and b in runs}
    ratios = {key: interval["ratio"] for key, interval in intervals.items()}
    extra = {"baseline_error_by_k": error_by_k_extremes(runs, alpha)} if "baseline" in runs else {}
    return {"rows": rows, "ratios": ratios, "ratio_intervals": intervals, "rms_ratio_intervals": rms_intervals,
            "graph_ratio_intervals": graph_intervals,
            "units_reading": units_reading(runs), "comparisons": comparisons, "graph_comparisons": graph_comparisons,
            "alpha": alpha, "margin": margin, **extra,
            "paper_ratios": {f"{a}_over_{b}": PAPER_TABLE_1[a][0][0] / PAPER_TABLE_1[b][0][0] for a, b in RATIOS},
            "paper_graph_ratios": {f"{a}_over_{b}": PAPER_TABLE_1[a][1][0] / PAPER_TABLE_1[b][1][0]
                                   for a, b in GRAPH_RATIOS}}


def declared_metrics(summary: dict) -> dict:
    """What `dvc exp show` compares (reports/table1.json): Table I's rows, graph errors in mm², and
    the two ratios with their 95 % interval, and the two-sided signed-rank p of their comparison over
    the test textiles. The rest is in table1_detail.json."""
    rows = summary["rows"]
    declared = {"force_mse": {v: row["force_mse_mean"] for v, row in rows.items()},
                "force_std": {v: row["force_mse_std"] for v, row in rows.items()},
                "graph_mse": {v: row["graph_mse_mean"] * MM2_PER_M2 for v, row in rows.items()},
                "graph_std": {v: row["graph_mse_std"] * MM2_PER_M2 for v, row in rows.items()}}
    tests = {"baseline_over_ec1": "ec1_vs_baseline", "ec1_over_oracle": "ec1_vs_oracle"}
    for key, interval in summary["ratio_intervals"].items():
        verdict = summary["comparisons"][tests[key]]
        declared[key] = {"ratio": interval["ratio"], "ci_low": interval["ci95_low"], "ci_high": interval["ci95_high"],
                         "p_signed_rank": verdict.p, "textiles": verdict.n}
    for key, interval in summary.get("rms_ratio_intervals", {}).items():
        declared[f"{key}_rms"] = {"ratio": interval["ratio"], "ci_low": interval["ci95_low"], "ci_high": interval["ci95_high"]}
    for key, interval in summary.get("graph_ratio_intervals", {}).items():
        verdict = summary["graph_comparisons"][key.replace("_over_", "_vs_")]
        declared[f"{key}_graph"] = {"ratio": interval["ratio"], "ci_low": interval["ci95_low"],
                                    "ci_high": interval["ci95_high"], "p_signed_rank": verdict.p, "textiles": verdict.n}
    return declared


def markdown(summary: dict) -> str:
    lines = ["# Table I: force-forecasting rollout on unseen simulated textiles", "",
             f"Rollout from the first graph of each test textile over the {summary['n_actions']} actions, predictions "
             "fed back.",
             "Ours: mean ± std (ddof = 1) over test textiles and seeds; force MSE [N²], graph MSE [m²] (mean squared",
             "node-position error). The paper's Table I as printed: its text calls both columns MSEs, its header gives",
             "them the units [N] and [m], so its values and ours are not in one unit; compare the ratios between",
             "variants (next section), which carry no unit.", "",
             "| model | ours: force MSE [N²] | ours: graph MSE [m²] | paper, as printed: force error [N] | "
             "paper, as printed: graph error [m] |",
             "|---|---:|---:|---:|---:|"]
    rows = summary["rows"]
    for variant in [v for v in ORDER if v in rows] + sorted(set(rows) - set(ORDER)):
        row = rows[variant]
        paper = PAPER_TABLE_1.get(variant)
        paper_cells = (f"{paper[0][0]:.3f} ± {paper[0][1]:.3f} | {paper[1][0]:.3f} ± {paper[1][1]:.3f}"
                       if paper else "— | —")
        lines.append(f"| {variant} | {row['force_mse_mean']:.3f} ± {row['force_mse_std']:.3f} | "
                     f"{row['graph_mse_mean']:.2e} ± {row['graph_mse_std']:.1e} | {paper_cells} |")
    lines += ["", "## The ratios the paper reports", "",
              "Ratio of mean rollout force MSEs over every (seed, test textile) pair, with a 95 % bootstrap",
              "interval (10 000 resamples of the pairs), and the same ratio within each seed.", "",
              "| ratio | ours | 95 % interval | per seed | paper |", "|---|---:|---:|---|---:|"]
    for key, interval in summary.get("ratio_intervals", {}).items():
        per_seed = ", ".join(f"{value:.2f}" for value in interval["per_seed"].values())
        lines.append(f"| {key.replace('_over_', ' / ')} | {interval['ratio']:.2f}× | "
                     f"{interval['ci95_low']:.2f}–{interval['ci95_high']:.2f} | {per_seed} | "
                     f"{summary['paper_ratios'][key]:.2f}× |")
    lines += units_section(summary)
    lines += reading(summary)
    if summary["comparisons"]:
        lines += ["", "## Paired comparisons on the test textiles", "",
                  "Each test textile's error, averaged over the runs that tested it, paired across the two variants:",
                  "the textiles, the wins of the first, the geometric-mean ratio (first/second), the exact signed-rank",
                  f"test's two-sided p (α = {summary['alpha']:g}) and the verdict; *equivalent*: no difference found, and",
                  f"a TOST puts the ratio within {summary['margin']:g}× (params.yaml `verdicts.margin_ratio`; its p shown).",
                  "", "| comparison | error | textiles | wins | ratio (geo. mean) | p | verdict |",
                  "|---|---|---:|---:|---:|---:|---|"]
        for name, table in (("force MSE", summary["comparisons"]), ("graph MSE", summary["graph_comparisons"])):
            for key, verdict in table.items():
                lines.append(f"| {key.replace('_vs_', ' vs ')} | {name} | {verdict.n} | {verdict.detail['wins']} | "
                             f"{verdict.effect:.3f} | {format_p(verdict.p, 3)} | {words.test_word(verdict)} |")
    seeds = sorted({s for row in rows.values() for s in row["seeds"]})
    lines += ["", f"Seeds: {seeds}; test textiles per run: see results/train_sim/<variant>/<seed>.json.", ""]
    if summary.get("ratios_figure"):
        lines += [f"![Table I's ratios beside the paper's]({summary['ratios_figure']})", ""]
    if summary.get("error_by_k_figure"):
        lines += [f"![Rollout force MSE against k]({summary['error_by_k_figure']})", ""]
    if summary.get("forecast_figure"):
        lines += [f"![Force forecasts (paper Fig. 5)]({summary['forecast_figure']})", ""]
    return "\n".join(lines)


def _verdict_clause(verdict, a: str, b: str, noun: str = "error") -> str:
    """`a`'s `noun` against `b`'s in the words its test chose, with its p (the test is named once, above)."""
    words = {BETTER: f"{a}'s {noun} is lower than {b}'s", WORSE: f"{a}'s {noun} is higher than {b}'s",
             EQUIVALENT: f"{a}'s and {b}'s {noun}s are equivalent within {verdict.detail.get('margin'):g}×",
             UNDECIDED: f"whether {a}'s {noun} differs from {b}'s is undecided"}
    if verdict.too_few:
        return f"{words[UNDECIDED]} ({verdict.why_undecided()})"
    return f"{words[verdict.kind]} (p = {format_p(verdict.p)})"


def reading(summary: dict) -> list[str]:
    """What the headline numbers say, in words, with the numbers they rest on; each conclusion is
    chosen by the test it states (elastic_context/stats/verdicts.py)."""
    intervals, comparisons = summary.get("ratio_intervals", {}), summary["comparisons"]
    if "baseline_over_ec1" not in intervals or "ec1_vs_baseline" not in comparisons:
        return []
    ratio, test = intervals["baseline_over_ec1"], comparisons["ec1_vs_baseline"]
    lines = ["", "## What the numbers say", "",
             f"Each comparison: the exact two-sided signed-rank test on the {test.n} test textiles, and TOST within "
             f"{summary['margin']:g}× for *equivalent* (docs/statistics.md).", "",
             f"- Without elastic information the rollout force error is {ratio['ratio']:.1f}× that of ec1 "
             f"(95 % interval {ratio['ci95_low']:.1f}–{ratio['ci95_high']:.1f}×; the paper: "
             f"{summary['paper_ratios']['baseline_over_ec1']:.2f}×).",
             f"- {_verdict_clause(test, 'ec1', 'baseline')}; ec1 wins on {test.detail['wins']} of {test.n} textiles."]
    if "ec1_over_oracle" in intervals and "ec1_vs_oracle" in comparisons:
        oracle, verdict = intervals["ec1_over_oracle"], comparisons["ec1_vs_oracle"]
        lines.append(f"- ec1's error is {oracle['ratio']:.2f}× that of the oracle, which is given the simulator's true k "
                     f"(interval {oracle['ci95_low']:.2f}–{oracle['ci95_high']:.2f}×; the paper: "
                     f"{summary['paper_ratios']['ec1_over_oracle']:.2f}×).")
        clause = "- " + _verdict_clause(verdict, "ec1", "the oracle")
        if verdict.kind == EQUIVALENT:
            clause += ": one EC value, measured by stretching the textile, tells the model as much as the true stiffness does."
        elif verdict.kind == UNDECIDED and not verdict.too_few:
            clause += ": " + verdict.why_undecided() + "."
        else:
            clause += "."
        lines.append(clause)
    graphs = summary.get("graph_comparisons", {})
    if graphs:
        lines += [f"- Node positions: {_verdict_clause(v, *key.split('_vs_'), noun='graph error')}."
                  for key, v in graphs.items()]
        alike = all(v.kind == EQUIVALENT for v in graphs.values())
        lines.append("- So the variants move the cloth alike; what EC changes is the force." if alike
                     else "- So no claim that the variants move the cloth alike.")
    extremes = summary.get("baseline_error_by_k")
    if extremes:
        verdict = extremes["verdict"]
        numbers = (f"- Where the baseline fails (figure of error against k): its error on the softest and stiffest "
                   f"fifths of the tested k is {extremes['outer_over_inner']:.1f}× its error on the middle three "
                   f"fifths ({verdict.test}, p = {format_p(verdict.p)})")
        if verdict.kind == WORSE:
            lines.append(numbers + ": it forecasts one average textile.")
        elif verdict.kind == BETTER:
            lines.append(numbers + ": its error is lower at the extremes of k.")
        else:
            lines.append(numbers + f": undecided on {verdict.n} textiles whether its error concentrates at the "
                                   "extremes of k.")
    return lines


def units_section(summary: dict) -> list[str]:
    """Both readings of the paper's units side by side, and the one sentence its numbers choose."""
    intervals, rms = summary.get("ratio_intervals", {}), summary.get("rms_ratio_intervals", {})
    units = summary.get("units_reading")
    if not intervals or not units:
        return []
    lines = ["", "## Both readings of the paper's units", "",
             "The paper's text calls its errors MSEs; its table prints them in [N] and [m]. As MSEs, its ratio compares",
             "with our ratio of mean force MSEs [N²]; as root-mean-square errors, with our ratio of mean RMS force",
             "errors [N] (√MSE of each (seed, test textile) rollout, then the mean). Both over the same pairs, 95 %",
             "bootstrap intervals as above.", "",
             "| ratio | MSE reading [N²] (95 % interval) | RMS reading [N] (95 % interval) | paper |", "|---|---:|---:|---:|"]
    for key, interval in intervals.items():
        root = rms[key]
        lines.append(f"| {key.replace('_over_', ' / ')} | {interval['ratio']:.2f}× ({interval['ci95_low']:.2f}–"
                     f"{interval['ci95_high']:.2f}) | {root['ratio']:.2f}× ({root['ci95_low']:.2f}–{root['ci95_high']:.2f}) | "
                     f"{summary['paper_ratios'][key]:.2f}× |")
    paper = list(units["paper_spread"].values())
    supported = units["supported"]
    other = "rms" if supported == "mse" else "mse"
    name = {"mse": "MSEs", "rms": "RMS errors"}
    compared = {"mse": "our MSE ratio", "rms": "our RMS ratio"}
    key = "baseline_over_ec1" if "baseline_over_ec1" in intervals else next(iter(intervals))
    ours = {"mse": intervals[key]["ratio"], "rms": rms[key]["ratio"]}
    lines += ["", f"- The spread of the paper's force rows across test textiles (std/mean {min(paper):.2f}–{max(paper):.2f}) "
                  f"is closer to that of our {name[supported]} ({min(units[supported + '_spread'].values()):.2f}–"
                  f"{max(units[supported + '_spread'].values()):.2f}; mean |log ratio| {units['distance'][supported]:.2f}) "
                  f"than to that of our {name[other]} ({min(units[other + '_spread'].values()):.2f}–"
                  f"{max(units[other + '_spread'].values()):.2f}; {units['distance'][other]:.2f}); resampling our test "
                  f"textiles {UNITS_RESAMPLES} times, the {name[supported]} stay closer in "
                  f"{100 * units['bootstrap_agreement']:.1f} %"
              + (f": the paper's numbers read as {name[supported]}"
                 + (", as its text says" if supported == "mse" else ", as its column units say")
                 + f", so its {summary['paper_ratios'][key]:.2f}× {key.replace('_over_', '/')} compares with "
                   f"{compared[supported]}, {ours[supported]:.2f}×."
                 if units["bootstrap_agreement"] >= 0.95 else
                 ": fewer than 95 %, so which reading the paper's numbers follow is undecided; both ratios are shown.")]
    return lines


def read_forecast(path: Path) -> dict[float, np.ndarray]:
    """{k: (steps, 3) array of displacement [m], true force [N], predicted force [N]}."""
    if not path.is_file():
        raise DataError(f"{path}: missing (run the train_sim stage: dvc repro)")
    rows: dict[float, list] = {}
    with open(path, newline="", encoding="utf-8") as handle:
        for row in csv.DictReader(handle):
            rows.setdefault(float(row["k"]), []).append(
                [float(row["displacement_m"]), float(row["true_force_n"]), float(row["predicted_force_n"])])
    return {k: np.asarray(values) for k, values in rows.items()}


def ratio_figure_rows(summary: dict) -> list[tuple[str, dict, float]]:
    """(label, our interval, the paper's ratio) for each of Table I's ratios, force first."""
    rows = [(f"force {key.replace('_over_', ' / ')}", interval, summary["paper_ratios"][key])
            for key, interval in summary["ratio_intervals"].items()]
    rows += [(f"graph {key.replace('_over_', ' / ')}", interval, summary["paper_graph_ratios"][key])
             for key, interval in summary.get("graph_ratio_intervals", {}).items()]
    return rows


def write_report(results_dir: str | Path, forecasts_dir: str | Path, out_dir: str | Path, variants, seeds,
                 n_actions: int, alpha: float = 0.05, margin: float = 1.25) -> dict:
    runs = collect(results_dir, variants, seeds)
    summary = summarize(runs, alpha, margin)
    summary["n_actions"] = n_actions
    shown = [v for v in ("baseline", "ec1") if v in runs] or list(variants)[:2]
    figure = Path(out_dir) / "figures" / "sim_forecasts.png"
    plot_forecasts(figure, {v: read_forecast(Path(forecasts_dir) / v / f"{min(seeds)}.csv") for v in shown},
                   min(seeds))
    summary["forecast_figure"] = str(figure.relative_to(out_dir))
    by_k = Path(out_dir) / "figures" / "sim_error_by_k.png"
    plot_error_by_k(by_k, runs)
    summary["error_by_k_figure"] = str(by_k.relative_to(out_dir))
    ratios = Path(out_dir) / "figures" / "table1_ratios.png"
    plot_ratios(ratios, ratio_figure_rows(summary))
    summary["ratios_figure"] = str(ratios.relative_to(out_dir))
    write_text_atomic(Path(out_dir) / "table1.md", markdown(summary))
    write_text_atomic(Path(out_dir) / "table1_detail.json", json.dumps(as_json(summary), indent=2) + "\n")
    write_text_atomic(Path(out_dir) / "table1.json", json.dumps(declared_metrics(summary), indent=2) + "\n")
    return summary
