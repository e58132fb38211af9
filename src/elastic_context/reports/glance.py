"""The results at a glance (reports/glance.md, the top of README.md and of reports/index.html).

Two tables, in the order a reader asks:
- *The paper's claims*: Table I and Fig. 6b, the paper's number beside ours, each with one of the
  paper vocabulary's words (reports/words.py: reproduced, partly, not reproduced, contradicted,
  undecided);
- *Beyond the paper*: what this project found (the EC-curve model, force-limited pulling,
  sim-to-real, and the studies that params.yaml's report.findings names, each with its runs'
  provenance), in the tests' own words (better, worse, equivalent, no difference shown, too few
  textiles; below, consistent with, exceeds; reaches, straddles, falls short of), never "reproduced".

A row over several n_EC shows a cell per n_EC (its ratio and its test's word) in the n_EC table
beneath, and the models' force MSE at n_EC 1 and 5 beside it. Then the rule, the caveats with their
numbers, a glossary, and the answers in words. Every number comes from a report JSON named in the
row's `sources` (reports/glance.json); every word from reports/words.py.
"""

from __future__ import annotations

import json
import re
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from elastic_context.io import write_text_atomic
from elastic_context.reports import real as real_report
from elastic_context.reports import words
from elastic_context.reports.sim import PAPER_TABLE_1
from elastic_context.stats.verdicts import EfficiencyVerdict, RateVerdict, Verdict, as_json, smallest_p

PAPER, BEYOND = "paper", "beyond"
BEGIN, END = "<!-- results at a glance: written by the report stage (reports/glance.md) -->", "<!-- end of the results at a glance -->"


@dataclass(frozen=True)
class Row:
    """One claim or finding: what it says, the paper's number, ours with its interval and textiles, its word."""

    key: str
    table: str  # PAPER or BEYOND
    claim: str
    paper: str
    ours: str
    interval: str
    textiles: int
    word: str  # the summary word: a paper word, or the tests' words
    link: str  # the report that holds the details, relative to reports/
    sources: list[dict] = field(default_factory=list)  # {"file", "path", "format"}: where each number comes from
    bar: str = ""  # the target a rate or an efficiency is held to, where the row has one
    because: str = ""  # what the word rests on: the per-n_EC clauses, or a rate's reason
    claim_direction: str = ""  # words.LOWER, HIGHER or ALIKE: what the row's comparisons are read against
    cells: dict = field(default_factory=dict)  # {n_ec: {"ratio", "word"}} for a row over several n_EC
    comparison: str = ""  # the label of its comparisons in the linked report's table
    phrases: list[str] = field(default_factory=list)  # what the linked report says of the same result, word for word

    def verdict(self) -> str:
        return f"**{self.word}**" + (f": {self.because}" if self.because else "")


def _source(file: str, path: list, spec: str) -> dict:
    return {"file": file, "path": [str(step) for step in path], "format": spec}


def number(spec: str, value: float) -> str:
    """A number as the glance shows it: `spec` is a format spec, `%` a share shown in percent."""
    return f"{100 * value:.0f} %" if spec == "%" else format(value, spec)


def _cells(verdicts: dict, intervals: dict) -> dict:
    return {int(n): {"ratio": float(intervals[n][0]), "word": words.test_word(v)} for n, v in sorted(verdicts.items())}


def _ratio_row(key: str, claim: str, paper: tuple[float, float], unit: str, ratio: dict, verdict: Verdict,
               direction: str, detail_key: str, comparison: str) -> Row:
    """A Table I row: our ratio of means with its interval against the paper's ratio of the two printed
    numbers (`paper`, in `unit`), its paper word and its sources in table1.json."""
    detail = "reports/table1.json"
    test_word = words.test_word(verdict)
    return Row(key, PAPER, claim, f"{paper[0] / paper[1]:.2f}× (as printed: {paper[0]:g} / {paper[1]:g} {unit})",
               f"{ratio['ratio']:.2f}×", f"{ratio['ci95_low']:.2f}–{ratio['ci95_high']:.2f} (95 %)", verdict.n,
               words.single_claim_word(test_word, direction), "table1.md",
               [*(_source(detail, [detail_key, part], ".2f") for part in ("ratio", "ci_low", "ci_high")),
                _source(detail, [detail_key, "textiles"], "d")], because=f"{comparison.split(' | ')[0]}: {test_word}",
               claim_direction=direction,
               comparison=comparison, phrases=[f"| {comparison} |"])


def sim_rows(table: dict) -> list[Row]:
    """Table I's rows from the report's summary (reports/sim.summarize)."""
    rows = []
    comparisons, intervals = table["comparisons"], table["ratio_intervals"]
    if "ec1_vs_baseline" in comparisons and "baseline_over_ec1" in intervals:
        rows.append(_ratio_row("table1_force", "Table I: force error without the EC (baseline) over GNN + EC (ec1)",
                               (PAPER_TABLE_1["baseline"][0][0], PAPER_TABLE_1["ec1"][0][0]), "N",
                               intervals["baseline_over_ec1"], comparisons["ec1_vs_baseline"], words.LOWER,
                               "baseline_over_ec1", "ec1 vs baseline | force MSE"))
    if "ec1_vs_oracle" in comparisons and "ec1_over_oracle" in intervals:
        rows.append(_ratio_row("table1_oracle", "Table I: ec1's force error comparable to the oracle's (given the true k)",
                               (PAPER_TABLE_1["ec1"][0][0], PAPER_TABLE_1["oracle"][0][0]), "N",
                               intervals["ec1_over_oracle"], comparisons["ec1_vs_oracle"], words.ALIKE,
                               "ec1_over_oracle", "ec1 vs oracle | force MSE"))
    graphs, graph_intervals = table.get("graph_comparisons", {}), table.get("graph_ratio_intervals", {})
    if "ec1_vs_baseline" in graphs and "ec1_over_baseline" in graph_intervals:
        rows.append(_ratio_row("table1_graph", "Table I: ec1's graph error comparable to the baseline's",
                               (PAPER_TABLE_1["ec1"][1][0], PAPER_TABLE_1["baseline"][1][0]), "m",
                               graph_intervals["ec1_over_baseline"], graphs["ec1_vs_baseline"], words.ALIKE,
                               "ec1_over_baseline_graph", "ec1 vs baseline | graph MSE"))
    return rows


def _family_row(key: str, table: str, claim: str, paper: str, link: str, file: str, path: list, verdicts: dict,
                intervals: dict, direction: str, comparison: str) -> Row:
    """A row over several n_EC: its ratios' span, a cell per n_EC, and its word by words.RULE (the paper's
    table) or the tests' words grouped (beyond the paper)."""
    cells = _cells(verdicts, intervals)
    cell_words = {n: c["word"] for n, c in cells.items()}
    if table == PAPER:
        word, because = words.claim_summary(cell_words, direction)
    else:
        word, because = words.clauses(cell_words), ""
    ratios = [c["ratio"] for c in cells.values()]
    shown = min(verdicts)
    ours = (f"{min(ratios):.2f}–{max(ratios):.2f}× over n_EC {words.span(cells)}" if len(cells) > 1
            else f"{ratios[0]:.2f}× at n_EC = {shown}")
    interval = "per n_EC below" if len(cells) > 1 else "{:.2f}–{:.2f} (95 %)".format(*intervals[shown][1:])
    n = next(iter(verdicts.values())).n
    extremes = (min(cells, key=lambda k: cells[k]["ratio"]), max(cells, key=lambda k: cells[k]["ratio"]))
    sources = [_source(file, [*path, "intervals", n_ec, i], ".2f")
               for n_ec, i in ([(shown, 0), (shown, 1), (shown, 2)] if len(cells) == 1 else zip(extremes, (0, 0)))]
    return Row(key, table, claim, paper, ours, interval, n, word, link,
               [*sources, _source(file, [*path, "verdicts", shown, "n"], "d")], because=because,
               claim_direction=direction, cells=cells, comparison=comparison,
               phrases=[f"| {comparison} | {n_ec} |" for n_ec in cells])


def real_rows(summaries: dict[str, dict]) -> list[Row]:
    """Fig. 6b's rows (the paper's MLP; the EC-curve model beyond the paper) and the EC-curve model
    against no learning, on the first split family."""
    split, summary = next(iter(summaries.items()))
    families, rows, file = summary["families"], [], "reports/real_nec_detail.json"
    paper_figure = "lower MSE at every n_EC > 1 (a figure: no numbers printed)"

    def family(model: str, name: str, keep=lambda n: True) -> tuple[dict, dict, list, str]:
        record = families[f"{model}/{name}"]
        verdicts = {n: v for n, v in record["verdicts"].items() if keep(n)}
        return verdicts, record["intervals"], [split, "families", f"{model}/{name}"], record["label"]

    if 0 in families.get("mlp/vs_nec1", {}).get("verdicts", {}):
        verdicts, intervals, path, label = family("mlp", "vs_nec1", lambda n: n == 0)
        rows.append(_family_row("fig6b_no_ec", PAPER, "Fig. 6b: the paper's MLP has a higher MSE without an EC "
                                "(n_EC = 0) than at n_EC = 1", "higher MSE without the EC (a figure)", "real_nec.md",
                                file, path, verdicts, intervals, words.HIGHER, label))
    if real_report.larger_ec_family(summary, "mlp"):
        verdicts, intervals, path, label = family("mlp", "vs_nec1", lambda n: n >= 2)
        rows.append(_family_row("fig6b_mlp", PAPER, "Fig. 6b: the paper's MLP has a lower MSE at every n_EC 2–5 than "
                                "at n_EC = 1", paper_figure, "real_nec.md", file, path, verdicts, intervals, words.LOWER,
                                label))
    if real_report.larger_ec_family(summary, "ec_curve"):
        verdicts, intervals, path, label = family("ec_curve", "vs_nec1", lambda n: n >= 2)
        rows.append(_family_row("fig6b_ec_curve", BEYOND, "The EC-curve model (ours): its MSE at n_EC 2–5 against "
                                "n_EC = 1 (Fig. 6b's question)", paper_figure, "real_nec.md", file, path, verdicts,
                                intervals, words.LOWER, label))
    if "ec_curve/within_vs_pchip_reference" in families:
        verdicts, intervals, path, label = family("ec_curve", "within_vs_pchip_reference")
        rows.append(_family_row("ec_curve_vs_cubic", BEYOND, "The EC-curve model against the no-learning monotone cubic "
                                "through the EC points, within its training range", "—", "real_nec.md", file, path,
                                verdicts, intervals, words.LOWER, label))
    return rows


def rate_from_json(record: dict) -> RateVerdict:
    fields = {k: v for k, v in record.items()}
    fields["clopper_pearson"] = tuple(fields["clopper_pearson"])
    fields["worst_textile"] = tuple(fields["worst_textile"]) if fields["worst_textile"] else None
    return RateVerdict(**fields)


def efficiency_from_json(record: dict) -> EfficiencyVerdict:
    return EfficiencyVerdict(**{**record, "interval": tuple(record["interval"])})


def textile_interval(rate: RateVerdict) -> tuple[float, float]:
    """The rate's two one-sided 95 % bounds from resampling textiles (together a 90 % interval); where
    every plan or none violates, every resample gives the rate itself."""
    share = rate.violations / rate.plans
    return (share if rate.cluster_low is None else rate.cluster_low,
            share if rate.cluster_high is None else rate.cluster_high)


def _pull_rows(key: str, where: str, record: dict, path: list) -> list[Row]:
    rate, efficiency = rate_from_json(record["rate"]), efficiency_from_json(record["efficiency"])
    file = "reports/pull_headline.json"
    low, high = textile_interval(rate)
    target, bar = f"{100 * rate.target:g} %", f"{100 * efficiency.bar:g} %"
    worst = rate.worst_textile[1] if rate.worst_textile else 0
    return [
        Row(f"{key}_rate", BEYOND, f"{where}, margin calibrated by pull (today's): the share of plans whose force "
            f"exceeds its limit (a guarantee of plans), against at most {target}", "—",
            f"{rate.violations} of {rate.plans} plans ({number('%', rate.violations / rate.plans)}) on {rate.textiles} "
            f"textiles; the worst textile holds {worst}",
            f"{number('%', low)}–{number('%', high)} (90 %)", rate.textiles, words.rate_phrase(rate), "pull.md",
            [_source(file, [*path, "rate", "violations"], "d"), _source(file, [*path, "rate", "plans"], "d"),
             _source(file, [*path, "violation_rate"], "%"), _source(file, [*path, "rate", "textiles"], "d"),
             *([_source(file, [*path, "rate", "worst_textile", 1], "d")] if rate.worst_textile else []),
             *([_source(file, [*path, "rate", bound], "%") for bound in ("cluster_low", "cluster_high")]
               if rate.cluster_low is not None else [])],
            target, because=words.rate_reason(rate), phrases=[f"that rate {words.rate_clause(rate)}"]),
        Row(f"{key}_efficiency", BEYOND, f"{where}: the median efficiency (how far a plan pulls, of the furthest safe "
            f"stop) against its {bar} bar", "—", number("%", efficiency.median),
            f"{number('%', efficiency.interval[0])}–{number('%', efficiency.interval[1])} (95 %)", efficiency.textiles,
            f"{words.efficiency_word(efficiency)} {bar}", "pull.md",
            [_source(file, [*path, "efficiency", "median"], "%"),
             *(_source(file, [*path, "efficiency", "interval", i], "%") for i in range(2)),
             _source(file, [*path, "efficiency", "textiles"], "d")], bar,
            phrases=[f"it {words.efficiency_phrase(efficiency)}"]),
    ]


def _textile_pull_rows(key: str, where: str, record: dict, path: list) -> list[Row]:
    """The textile-level plan: the share of violated test textiles against the level its calibration
    textiles promise (a guarantee of textiles), and its median efficiency beside the pull-level plan's."""
    textile = record["textile"]
    rate, efficiency = rate_from_json(textile["rate"]), efficiency_from_json(textile["efficiency"])
    today = efficiency_from_json(record["efficiency"])
    file, here = "reports/pull_headline.json", [*path, "textile"]
    low, high = textile_interval(rate)
    level = f"{100 * rate.target:.3g} %"
    worst = rate.worst_textile[1] if rate.worst_textile else 0
    bar = f"{100 * efficiency.bar:g} %"
    return [
        Row(f"{key}_textile_rate", BEYOND, f"{where}, margin calibrated by textile: the share of test textiles (seed × "
            f"limit) with a plan over the limit (a guarantee of textiles), against at most {level}, the smallest level "
            f"{textile['calibration_textiles']} calibration textiles promise" if textile["plan"].startswith("textile_min")
            else f"{where}, margin calibrated by textile: the share of test textiles with a plan over the limit (a "
            f"guarantee of textiles), against at most {level}", "—",
            f"{rate.violations} of {rate.plans} test textiles ({number('%', rate.violations / rate.plans)}), "
            f"{rate.textiles} distinct; the worst textile holds {worst}", f"{number('%', low)}–{number('%', high)} (90 %)", rate.textiles,
            words.rate_phrase(rate), "pull.md",
            [_source(file, [*here, "rate", "violations"], "d"), _source(file, [*here, "rate", "plans"], "d"),
             _source(file, [*here, "rate", "textiles"], "d"),
             *([_source(file, [*here, "rate", "worst_textile", 1], "d")] if rate.worst_textile else []),
             *([_source(file, [*here, "rate", bound], "%") for bound in ("cluster_low", "cluster_high")]
               if rate.cluster_low is not None else [])],
            level, because=words.rate_reason(rate), phrases=[f"that share {words.rate_clause(rate)}"]),
        Row(f"{key}_textile_efficiency", BEYOND, f"{where}, margin calibrated by textile: the median efficiency against "
            f"its {bar} bar (beside the pull-level margin's)", "—",
            f"{number('%', efficiency.median)} (pull-level: {number('%', today.median)})",
            f"{number('%', efficiency.interval[0])}–{number('%', efficiency.interval[1])} (95 %)", efficiency.textiles,
            f"{words.efficiency_word(efficiency)} {bar}", "pull.md",
            [_source(file, [*here, "efficiency", "median"], "%"), _source(file, [*path, "efficiency", "median"], "%"),
             *(_source(file, [*here, "efficiency", "interval", i], "%") for i in range(2)),
             _source(file, [*here, "efficiency", "textiles"], "d")], bar,
            phrases=[f"it {words.efficiency_phrase(efficiency)}"]),
    ]


def pull_rows(headline: dict) -> list[Row]:
    """Force-limited pulling: ec1's calibrated plans on simulated textiles, and ec_curve's at the
    largest n_EC the pull stage shows on real ones (its range guard on), from reports/pull_headline.json."""
    rows = []
    if "sim" in headline:
        where = "Simulated pulling, ec1's calibrated plans"
        if "textile" in headline["sim"]:
            rows += _textile_pull_rows("pull_sim", where, headline["sim"], ["sim"])
        rows += _pull_rows("pull_sim", where, headline["sim"], ["sim"])[:1 if "textile" in headline["sim"] else 2]
    if headline.get("real"):
        key = max(headline["real"], key=lambda name: headline["real"][name]["n_ec"])
        record = headline["real"][key]
        where = f"Real pulling, the EC-curve model's calibrated plans (n_EC = {record['n_ec']}, range guard)"
        if "textile" in record:
            rows += _textile_pull_rows("pull_real", where, record, ["real", key])
        rows += _pull_rows("pull_real", where, record, ["real", key])[:1 if "textile" in record else 2]
    return rows


def verdict_from_json(record: dict) -> Verdict:
    return Verdict(**record)


def _json_family(record: dict, name: str) -> tuple[dict, dict] | None:
    family = record["families"].get(name)
    if family is None:
        return None
    verdicts = {int(n): verdict_from_json(v) for n, v in family["verdicts"].items()}
    return verdicts, {int(n): tuple(i) for n, i in family["intervals"].items()}


def sim_to_real_rows(record: dict) -> list[Row]:
    """Per real-world model: its error on unseen real textiles, trained on the simulated textiles over
    trained on real ones, at every n_EC (reports/sim_to_real.json, family `<model>/sim_vs_real_trained`);
    then which model, trained on simulated textiles, forecasts real ones best (`sim_trained/ec_curve_vs_mlp`)."""
    rows, file = [], "reports/sim_to_real.json"
    for model in record.get("models", []):
        family = _json_family(record, f"{model}/sim_vs_real_trained")
        if family is None:
            continue
        name = "the paper's MLP" if model == "mlp" else "the EC-curve model"
        rows.append(_family_row(f"sim_to_real_{model}", BEYOND, f"Sim-to-real, {name}: its MSE on unseen real textiles, "
                                "trained on simulated textiles over trained on real ones", "—", "sim_to_real.md", file,
                                ["families", f"{model}/sim_vs_real_trained"], *family, words.HIGHER,
                                record["families"][f"{model}/sim_vs_real_trained"]["label"]))
    best = _json_family(record, "sim_trained/ec_curve_vs_mlp")
    if best is not None:
        rows.append(_family_row("sim_to_real_best", BEYOND, "Sim-to-real, which model transfers best: trained on "
                                "simulated textiles, the EC-curve model's MSE on unseen real textiles over the paper "
                                "MLP's", "—", "sim_to_real.md", file, ["families", "sim_trained/ec_curve_vs_mlp"], *best,
                                words.LOWER, record["families"]["sim_trained/ec_curve_vs_mlp"]["label"]))
    return rows


def findings_rows(record: dict, file: str) -> list[Row]:
    """A study's shown families (its findings.json at `file`, studies/findings.py) as rows beyond the
    paper: a cell per n_EC, the tests' words grouped, the runs' provenance in the finding, and the
    study's write-up as its details."""
    rows = []
    for name in record["shown"]:
        family = record["families"][name]
        verdicts, intervals = _json_family(record, name)
        rows.append(_family_row(f"{Path(file).parent.name}:{name}", BEYOND, f"{family['finding']} ({record['runs']})",
                                "—", f"../{record['write_up']}", file, ["families", name], verdicts, intervals,
                                family["direction"], family["label"]))
    return rows


def mse_columns(real_summaries: dict[str, dict], transfer: dict) -> list[tuple[str, dict, dict]]:
    """(model, {n_ec: force MSE [N²] on the unseen real textiles}, its source) at n_EC 1 and 5 where run:
    the real-trained models and the cubic (mean over seeds, reports/real_nec_detail.json), and the
    sim-trained ones (mean over textiles, reports/sim_to_real.json)."""
    split, summary = next(iter(real_summaries.items()))
    rows = {row["n_ec"]: (i, row) for i, row in enumerate(summary["rows"])}
    shown = [n for n in (1, 5) if n in rows]
    out = []
    for column, label in ((f"{m}_mse_mean", f"{real_report.MODEL_LABELS.get(m, m).split(' (')[0]}")
                          for m in summary["models"]):
        out.append((label, {n: rows[n][1][column] for n in shown},
                    {n: _source("reports/real_nec_detail.json", [split, "rows", rows[n][0], column], ".2f") for n in shown}))
    out.append(("monotone cubic", {n: rows[n][1]["pchip_reference_mse_mean"] for n in shown},
                {n: _source("reports/real_nec_detail.json", [split, "rows", rows[n][0], "pchip_reference_mse_mean"],
                            ".2f") for n in shown}))
    for model in transfer.get("models", []):
        scores = transfer["scores"]["real"]["sim_trained"][model]
        label = f"{real_report.MODEL_LABELS.get(model, model).split(' (')[0]}, trained on simulated"
        out.append((label, {n: float(np.mean(list(scores[str(n)].values()))) for n in shown if str(n) in scores}, {}))
    return out


def _span(values) -> str:
    values = sorted(values)
    if not values:
        return "none"
    consecutive = values == list(range(values[0], values[-1] + 1))
    return f"{values[0]}–{values[-1]}" if consecutive and len(values) > 2 else ", ".join(map(str, values))


def provenance(profile: str, commit: str, date: str, cpu: str, table: dict, real_summaries: dict[str, dict],
               variants, sim_seeds, folds: int | None = None) -> dict:
    """Which run the glance describes: the profile, the commit the report ran at and its date, the CPU,
    and the textiles and seeds behind the simulated and the real rows (`folds`: the stitch split's
    folds, so that its seeds read as fold repetitions)."""
    sim_textiles = max((v.n for v in table["comparisons"].values()), default=0)
    real = {split: {"textiles": len(summary["tested_textiles"]),
                    "seeds": sorted({int(s) for s in summary["splits"]})} for split, summary in real_summaries.items()}
    if folds and "stitch" in real:
        real["stitch"]["folds"] = folds
    return {"profile": profile, "commit": commit, "date": date, "cpu": cpu,
            "sim": {"textiles": sim_textiles, "variants": list(variants), "seeds": list(sim_seeds)}, "real": real}


def provenance_line(record: dict) -> str:
    sim, real = record["sim"], record["real"]
    splits = "; ".join(f"{split} split: {r['textiles']} textiles, seeds {_span(r['seeds'])}" for split, r in real.items())
    return (f"**Run:** profile `{record['profile']}` · commit `{record['commit']}` · {record['date']} · {record['cpu']} · "
            f"simulated: {sim['textiles']} unseen test textiles, variants {', '.join(sim['variants'])}, seeds "
            f"{_span(sim['seeds'])} · real (unseen, each tested once per fold repetition): {splits}")


def caveats(table: dict, record: dict, headline: dict) -> list[str]:
    """At most five lines under the tables, each with its numbers."""
    lines = []
    rms = table.get("rms_ratio_intervals", {}).get("baseline_over_ec1")
    if rms:
        lines.append(f"Table I's ratios are of mean MSEs [N²]; read as RMS errors [N], baseline over ec1 is "
                     f"{rms['ratio']:.2f}× ([table1.md](table1.md)).")
    stretch = record["real"].get("stretch")
    if stretch:
        lines.append(f"The stretch split's {stretch['textiles']} test textiles cannot decide: a signed-rank test on "
                     f"{stretch['textiles']} cannot go below p = {smallest_p(stretch['textiles']):.3g}.")
    if "sim" in headline and headline.get("real"):
        sim_eff = headline["sim"]["efficiency"]["bar"]
        real_record = headline["real"][max(headline["real"], key=lambda k: headline["real"][k]["n_ec"])]
        lines.append(f"The bars are the project's own, fixed before their numbers were read: at most "
                     f"{100 * headline['sim']['rate']['target']:g} % of plans; a median efficiency of "
                     f"{100 * sim_eff:g} % simulated, {100 * real_record['efficiency']['bar']:g} % real, lower because a "
                     "real margin is calibrated on inner-fold models trained on two thirds of a run's textiles.")
    stitch = record["real"].get("stitch")
    if stitch and stitch.get("folds"):
        folds, seeds = stitch["folds"], stitch["seeds"]
        repetitions = -(-len(seeds) // folds)
        lines.append(f"A real-textile seed is one fold: seeds {_span(seeds[:folds])} are the {folds} folds of one "
                     f"cross-validation over the {stitch['textiles']} textiles"
                     + (f", and {repetitions - 1} more repetition{'s' * (repetitions > 2)} of it test the same textiles "
                        "again." if repetitions > 1 else f"; seeds {folds}–{2 * folds - 1} would repeat it on the "
                        "same textiles."))
    return lines[:5]


GLOSSARY = ("*baseline*: the GNN without an EC; *oracle*: given the simulator's true k; *ec1*: the GNN given an EC of "
            "n_EC = 1; *ec_curve*: the EC-curve model (ours), the monotone cubic through the EC points plus a learned "
            "correction; *monotone cubic*: that curve alone, no learning; *calibrated plan*: pull until the forecast "
            "reaches the limit less a conformal margin; *range guard*: stop at the largest strain the model trained "
            "on; *efficiency*: how far a plan pulls, of the furthest safe stop.")


def _table(rows: list[Row], paper: bool) -> list[str]:
    head = ("| claim | paper | ours | interval (level) | test textiles | verdict | details |" if paper
            else "| finding | ours | interval (level) | test textiles | verdict | details |")
    lines = [head, "|---|---|---:|---:|---:|---|---|" if paper else "|---|---:|---:|---:|---|---|"]
    for r in rows:
        cells = [r.claim, *([r.paper] if paper else []), r.ours, r.interval, str(r.textiles), r.verdict(),
                 f"[{Path(r.link).name}]({r.link})"]
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def n_ec_table(rows: list[Row], mse: list[tuple[str, dict, dict]]) -> list[str]:
    """A cell per n_EC for every row over several n_EC: its ratio (first over second) and its test's word."""
    by_comparison: dict[str, dict] = {}  # rows on one comparison (Fig. 6b's n_EC = 0 and 2–5) share a line
    for r in rows:
        if r.cells:
            by_comparison.setdefault(r.comparison, {}).update(r.cells)
    if not any(len(cells) > 1 for cells in by_comparison.values()):
        return []
    n_ecs = sorted({n for cells in by_comparison.values() for n in cells})
    lines = ["| per n_EC: ratio (first over second), the test's word | " + " | ".join(f"n_EC {n}" for n in n_ecs) + " |",
             "|---|" + "---|" * len(n_ecs)]
    for comparison, cells in by_comparison.items():
        shown = [f"{cells[n]['ratio']:.2f}× {cells[n]['word']}" if n in cells else "" for n in n_ecs]
        lines.append(f"| {comparison} | " + " | ".join(shown) + " |")
    shown = sorted({n for _label, values, _sources in mse for n in values})
    if shown:
        lines += ["", "| force MSE [N²] on the unseen real textiles | " + " | ".join(label for label, *_ in mse) + " |",
                  "|---|" + "---:|" * len(mse)]
        for n in shown:
            lines.append(f"| n_EC = {n} | " + " | ".join(f"{values[n]:.2f}" if n in values else "—"
                                                         for _label, values, _sources in mse) + " |")
    return lines


def markdown(rows: list[Row], record: dict, answers: list[str], mse: list[tuple[str, dict, dict]] = (),
             notes: list[str] = ()) -> str:
    """The glance: the provenance line, the two tables, the n_EC table, the rule, the caveats, the
    glossary and the answers; links relative to reports/."""
    lines = [provenance_line(record), "", "**The paper's claims**", "", *_table([r for r in rows if r.table == PAPER], True),
             "", "**Beyond the paper: what this project found**", "",
             *_table([r for r in rows if r.table == BEYOND], False), ""]
    lines += n_ec_table(rows, list(mse))
    lines += ["", f"*How to read it.* {words.RULE} Beyond the paper, a row gives its tests' own words: per n_EC "
                  "*better* / *worse* (a signed-rank test decided a lower / higher first error), *equivalent* (TOST "
                  "within the margin), *no difference shown*, *too few textiles*; a rate is *below*, *consistent with* "
                  "or *exceeds* its target; an efficiency's interval *reaches*, *straddles* or *falls short of* its bar "
                  "([docs/statistics.md](../docs/statistics.md)). A ratio is the first error over the second; a ratio's "
                  "interval (95 %) resamples the test textiles, and so does a rate's (90 %: two one-sided 95 % bounds).",
              ""]
    if notes:
        lines += ["> **Caveats.**", *[f"> - {note}" for note in notes], ""]
    lines += [f"*Glossary.* {GLOSSARY}", "", *answers]
    return "\n".join(lines) + "\n"


def answers(rows: list[Row], real_summaries: dict[str, dict], transfer: list[str] = ()) -> list[str]:
    """The questions a reader comes with, answered in a sentence each from the rows' words; `transfer`:
    the sim-to-real sentences (reports/sim_to_real.json's `brief`)."""
    by_key = {r.key: r for r in rows}
    out = []
    if "table1_force" in by_key:
        row = by_key["table1_force"]
        out.append(f"- **Does the EC help a GNN forecast forces on unseen simulated textiles (Table I)?** Without it the "
                   f"force error is {row.ours} ec1's (the paper: {row.paper.split(' (')[0]}): {row.word}.")
    summary = next(iter(real_summaries.values()), None)
    if summary is not None:
        sentences = [real_report.fig6b_sentence(summary, model) for model in summary["models"]]
        out.append("- **Does a larger EC help on real textiles (Fig. 6b)?** " + " ".join(sentences))
    sentences = []
    for setting, label in (("pull_sim", "On simulated textiles"), ("pull_real", "On real textiles")):
        if f"{setting}_textile_rate" in by_key:
            textile, efficiency = by_key[f"{setting}_textile_rate"], by_key[f"{setting}_textile_efficiency"]
            sentences.append(f"{label}, with the margin calibrated by textile, {textile.ours.split(' (')[0]} (seed × "
                             f"limit) have a plan over the limit: {textile.word} of textiles "
                             f"({textile.because}); their median efficiency, {efficiency.ours}, {efficiency.word}.")
        if f"{setting}_rate" in by_key:
            rate = by_key[f"{setting}_rate"]
            sentences.append(f"{'Calibrated by pull' if f'{setting}_textile_rate' in by_key else label}, the force "
                             f"exceeds its limit in {rate.ours.split(' on ')[0]}: {rate.word} of plans ({rate.because}).")
        if f"{setting}_efficiency" in by_key:
            efficiency = by_key[f"{setting}_efficiency"]
            sentences.append(f"Their median efficiency, {efficiency.ours}, {efficiency.word}.")
    if sentences:
        out.append("- **Can a robot pull safely on those forecasts?** " + " ".join(sentences))
    if transfer:
        out.append("- **Do models trained on simulated textiles forecast real ones?** " + " ".join(transfer))
    return out


def terminal(record: dict) -> str:
    """The glance of reports/glance.json as a terminal shows it after `make repro`: its run, and each
    claim's word, a line each (the numbers: reports/glance.md)."""
    lines = [re.sub(r"[*`]", "", provenance_line(record["provenance"])), ""]
    for table, title in ((PAPER, "The paper's claims"), (BEYOND, "Beyond the paper: what this project found")):
        lines.append(title + ":")
        for row in record["rows"]:
            if row["table"] == table:
                lines.append(f"  {re.sub(r'[*`]', '', row['claim'])}: {row['word']}"
                             + (f" ({row['because']})" if row["because"] else ""))
    lines += ["", "Numbers and intervals: reports/glance.md (README.md's first screen shows the committed run's)."]
    return "\n".join(lines) + "\n"


def readme_block(text: str) -> str:
    """The glance as README.md carries it: between its markers, links made relative to the repository root."""
    moved = re.sub(r"\]\((?!https?:|#|\.\./)([^)]+)\)", r"](reports/\1)", text)
    return f"{BEGIN}\n{moved.replace('](../', '](')}{END}"


def write(out_dir: Path, rows: list[Row], record: dict, answer_lines: list[str], mse=(), notes=()) -> str:
    """reports/glance.md and reports/glance.json (every row, its words and its sources); the Markdown."""
    text = markdown(rows, record, answer_lines, mse, notes)
    write_text_atomic(out_dir / "glance.md", text)
    payload = {"provenance": record, "rows": [as_json(asdict(r)) for r in rows],
               "mse": [{"model": label, "values": as_json(values), "sources": as_json(sources)}
                       for label, values, sources in mse]}
    write_text_atomic(out_dir / "glance.json", json.dumps(payload, indent=2, ensure_ascii=False) + "\n")
    return text
