"""The results at a glance (reports/glance.md, the top of README.md and of reports/index.html): one
row per claim, the paper's number beside ours, and one word per claim that its test chose.

The rows are fixed here, in the order a reader asks: Table I (does the EC help a GNN forecast the
force on unseen simulated textiles?), Fig. 6b (does a larger EC help on real textiles?), and beyond
the paper (does the EC-curve model beat no learning; can a robot pull safely on the forecasts; do models
trained on simulated textiles forecast real ones?).
Every number comes from a report JSON, named in the row's `sources` (reports/glance.json), and every
word from verdicts.py (`claim_word`, `family_word`, `rate_word`, `efficiency_word`); the vocabulary is
defined once, in docs/statistics.md.
"""

from __future__ import annotations

import json
import re
from dataclasses import asdict, dataclass, field
from pathlib import Path

from elastic_context.io import write_text_atomic
from elastic_context.reports import real as real_report
from elastic_context.reports.sim import PAPER_TABLE_1
from elastic_context.verdicts import (ALIKE, BETTER, WORSE, EfficiencyVerdict, HIGHER, LOWER, RateVerdict, Verdict,
                                      as_json, claim_word, efficiency_word, family_word, n_ec_list, rate_word)

VOCABULARY = ("*reproduced*: the claim's direction, confirmed by its test; *not reproduced*: no difference found, "
              "or equivalence; *contradicted*: a decided difference the other way; *undecided*: too few textiles to "
              "decide, or neither side shown")
BEGIN, END = "<!-- results at a glance: written by the report stage (reports/glance.md) -->", "<!-- end of the results at a glance -->"


@dataclass(frozen=True)
class Row:
    """One claim: what is claimed, the paper's number, ours with its interval and textiles, the word."""

    key: str
    claim: str
    paper: str
    ours: str
    interval: str
    textiles: int
    word: str
    link: str  # the report that holds the details, relative to reports/
    sources: list[dict] = field(default_factory=list)  # {"file", "path", "format"}: where each number comes from
    bar: str = ""  # the target a rate or an efficiency is held to, where the claim has one


def _source(file: str, path: list, spec: str) -> dict:
    return {"file": file, "path": [str(step) for step in path], "format": spec}


def number(spec: str, value: float) -> str:
    """A number as the glance shows it: `spec` is a format spec, `%` a share shown in percent."""
    return f"{100 * value:.0f} %" if spec == "%" else format(value, spec)


def _ratio_row(key: str, claim: str, paper: tuple[float, float], unit: str, ratio: dict, verdict, word: str,
               detail_key: str) -> Row:
    """A Table I row: our ratio of means with its interval against the paper's ratio of the two printed
    numbers (`paper`, in `unit`), its verdict in the claim's words and its sources in table1.json."""
    detail = "reports/table1.json"
    return Row(key, claim, f"{paper[0] / paper[1]:.2f}× (as printed: {paper[0]:g} / {paper[1]:g} {unit})",
               f"{ratio['ratio']:.2f}×", f"{ratio['ci95_low']:.2f}–{ratio['ci95_high']:.2f}", verdict.n,
               claim_word(verdict, word), "table1.md",
               [*(_source(detail, [detail_key, part], ".2f") for part in ("ratio", "ci_low", "ci_high")),
                _source(detail, [detail_key, "textiles"], "d")])


def sim_rows(table: dict) -> list[Row]:
    """Table I's rows from the report's summary (reports/sim.summarize)."""
    rows = []
    comparisons, intervals = table["comparisons"], table["ratio_intervals"]
    if "ec1_vs_baseline" in comparisons and "baseline_over_ec1" in intervals:
        rows.append(_ratio_row("table1_force", "Table I: force error without the EC (baseline) over GNN + EC (ec1)",
                               (PAPER_TABLE_1["baseline"][0][0], PAPER_TABLE_1["ec1"][0][0]), "N",
                               intervals["baseline_over_ec1"], comparisons["ec1_vs_baseline"], LOWER, "baseline_over_ec1"))
    if "ec1_vs_oracle" in comparisons and "ec1_over_oracle" in intervals:
        rows.append(_ratio_row("table1_oracle", "Table I: ec1's force error comparable to the oracle's (given the true k)",
                               (PAPER_TABLE_1["ec1"][0][0], PAPER_TABLE_1["oracle"][0][0]), "N",
                               intervals["ec1_over_oracle"], comparisons["ec1_vs_oracle"], ALIKE, "ec1_over_oracle"))
    graphs, graph_intervals = table.get("graph_comparisons", {}), table.get("graph_ratio_intervals", {})
    if "ec1_vs_baseline" in graphs and "ec1_over_baseline" in graph_intervals:
        rows.append(_ratio_row("table1_graph", "Table I: ec1's graph error comparable to the baseline's",
                               (PAPER_TABLE_1["ec1"][1][0], PAPER_TABLE_1["baseline"][1][0]), "m",
                               graph_intervals["ec1_over_baseline"], graphs["ec1_vs_baseline"], ALIKE,
                               "ec1_over_baseline_graph"))
    return rows


def _family_row(key: str, claim: str, paper: str, summary: dict, split: str, family: str, n_ecs, shown_n: int,
                word: str) -> Row:
    """A row on one real comparison family: the geometric-mean MSE ratio at `shown_n` with its
    interval, over the textiles its test used."""
    effect, low, high = summary["families"][family]["intervals"][shown_n]
    verdicts = summary["families"][family]["verdicts"]
    verdict = verdicts[shown_n]
    path = [split, "families", family, "intervals", shown_n]
    file = "reports/real_nec_detail.json"
    ours = f"{effect:.2f}× at n_EC = {shown_n}"
    if len(n_ecs) > 1:
        better = [n for n in n_ecs if verdicts[n].kind == BETTER]
        ours += f" (better at {n_ec_list(better).removeprefix('n_EC = ')})" if better else " (better at none)"
    return Row(key, claim, paper, ours, f"{low:.2f}–{high:.2f}", verdict.n, word,
               "real_nec.md", [*(_source(file, [*path, i], ".2f") for i in range(3)),
                               _source(file, [split, "families", family, "verdicts", shown_n, "n"], "d")])


def real_rows(summaries: dict[str, dict]) -> list[Row]:
    """Fig. 6b's rows and the EC-curve model against no learning, on the first split family."""
    split, summary = next(iter(summaries.items()))
    families, rows = summary["families"], []
    for model, claim in (("mlp", "Fig. 6b: the paper's MLP, n_EC = 2–5 beat n_EC = 1"),
                         ("ec_curve", "Fig. 6b's claim with the EC-curve model (ours): n_EC = 2–5 beat n_EC = 1")):
        larger = real_report.larger_ec_family(summary, model)
        if larger:
            rows.append(_family_row(f"fig6b_{model}", claim, "lower MSE at every n_EC > 1 (a figure: no numbers printed)",
                                    summary, split, f"{model}/vs_nec1", larger, max(larger),
                                    family_word(larger, LOWER)))
    if 0 in families.get("mlp/vs_nec1", {}).get("verdicts", {}):
        verdict = families["mlp/vs_nec1"]["verdicts"][0]
        rows.append(_family_row("fig6b_no_ec", "Fig. 6b: the paper's MLP without an EC (n_EC = 0) against n_EC = 1",
                                "higher MSE without the EC (a figure)", summary, split, "mlp/vs_nec1", [0], 0,
                                claim_word(verdict, HIGHER)))
    within = families.get("ec_curve/within_vs_pchip_reference")
    if within:
        verdicts = within["verdicts"]
        rows.append(_family_row("ec_curve_vs_cubic", "Beyond the paper: the EC-curve model beats the no-learning "
                                f"monotone cubic at every n_EC {min(verdicts)}–{max(verdicts)}, within its training range",
                                "—", summary, split, "ec_curve/within_vs_pchip_reference", list(verdicts), max(verdicts),
                                family_word(verdicts, LOWER)))
    return rows


def rate_from_json(record: dict) -> RateVerdict:
    fields = {k: v for k, v in record.items()}
    fields["clopper_pearson"] = tuple(fields["clopper_pearson"])
    fields["worst_textile"] = tuple(fields["worst_textile"]) if fields["worst_textile"] else None
    return RateVerdict(**fields)


def efficiency_from_json(record: dict) -> EfficiencyVerdict:
    return EfficiencyVerdict(**{**record, "interval": tuple(record["interval"])})


def _pull_rows(key: str, where: str, record: dict, path: list) -> list[Row]:
    rate, efficiency = rate_from_json(record["rate"]), efficiency_from_json(record["efficiency"])
    file = "reports/pull_headline.json"
    low, high = rate.clopper_pearson
    target, bar = f"{100 * rate.target:g} %", f"{100 * efficiency.bar:g} %"
    return [
        Row(f"{key}_rate", f"Beyond the paper: {where}, the force exceeds its limit in at most {target} of plans", "—",
            number("%", rate.violations / rate.plans),
            f"{number('%', low)}–{number('%', high)}", rate.textiles, rate_word(rate), "pull.md",
            [_source(file, [*path, "violation_rate"], "%"),
             *(_source(file, [*path, "rate", "clopper_pearson", i], "%") for i in range(2)),
             _source(file, [*path, "rate", "textiles"], "d")], target),
        Row(f"{key}_efficiency", f"Beyond the paper: {where}, median efficiency at least {bar}",
            "—", number("%", efficiency.median), f"{number('%', efficiency.interval[0])}–{number('%', efficiency.interval[1])}",
            efficiency.textiles, efficiency_word(efficiency), "pull.md",
            [_source(file, [*path, "efficiency", "median"], "%"),
             *(_source(file, [*path, "efficiency", "interval", i], "%") for i in range(2)),
             _source(file, [*path, "efficiency", "textiles"], "d")], bar),
    ]


def pull_rows(headline: dict) -> list[Row]:
    """Force-limited pulling: ec1's calibrated plans on simulated textiles, and ec_curve's at the
    largest n_EC the pull stage shows on real ones (its range guard on), from reports/pull_headline.json."""
    rows = []
    if "sim" in headline:
        rows += _pull_rows("pull_sim", "simulated pulling with ec1's calibrated plans", headline["sim"], ["sim"])
    if headline.get("real"):
        key = max(headline["real"], key=lambda name: headline["real"][name]["n_ec"])
        record = headline["real"][key]
        rows += _pull_rows("pull_real", f"real pulling with the EC-curve model's calibrated plans (n_EC = "
                           f"{record['n_ec']}, range guard)", record, ["real", key])
    return rows


def verdict_from_json(record: dict) -> Verdict:
    return Verdict(**record)


SIM_TO_REAL_PAPER = ("— (its draft planned it: \"the elastic range in real world is more complex than what is currently "
                     "possible to generate in simulation\")")


def sim_to_real_rows(record: dict) -> list[Row]:
    """Per real-world model: trained on the simulated textiles, is its error on unseen real textiles
    higher than trained on real ones, at every n_EC (reports/sim_to_real.json, its family
    `<model>/sim_vs_real_trained`)? The ratio shown is at the largest n_EC."""
    rows, file = [], "reports/sim_to_real.json"
    for model in record.get("models", []):
        family = record["families"].get(f"{model}/sim_vs_real_trained")
        if family is None:
            continue
        verdicts = {int(n): verdict_from_json(v) for n, v in family["verdicts"].items()}
        shown = max(verdicts)
        effect, low, high = family["intervals"][str(shown)]
        worse = [n for n, v in verdicts.items() if v.kind == WORSE]
        name = "the paper's MLP" if model == "mlp" else "the EC-curve model"
        path = ["families", f"{model}/sim_vs_real_trained"]
        rows.append(Row(f"sim_to_real_{model}", f"Beyond the paper: {name} trained on simulated textiles forecasts unseen "
                        f"real ones worse than trained on real ones, at every n_EC {min(verdicts)}–{shown}",
                        SIM_TO_REAL_PAPER,
                        f"{effect:.2f}× at n_EC = {shown} (worse at "
                        f"{n_ec_list(worse).removeprefix('n_EC = ') if worse else 'none'})",
                        f"{low:.2f}–{high:.2f}", verdicts[shown].n, family_word(verdicts, HIGHER), "sim_to_real.md",
                        [*(_source(file, [*path, "intervals", shown, i], ".2f") for i in range(3)),
                         _source(file, [*path, "verdicts", shown, "n"], "d")]))
    return rows


def _span(values) -> str:
    values = sorted(values)
    if not values:
        return "none"
    consecutive = values == list(range(values[0], values[-1] + 1))
    return f"{values[0]}–{values[-1]}" if consecutive and len(values) > 2 else ", ".join(map(str, values))


def provenance(profile: str, commit: str, date: str, cpu: str, table: dict, real_summaries: dict[str, dict],
               variants, sim_seeds) -> dict:
    """Which run the glance describes: the profile, the commit the report ran at and its date, the CPU,
    and the textiles and seeds behind the simulated and the real rows."""
    sim_textiles = max((v.n for v in table["comparisons"].values()), default=0)
    real = {split: {"textiles": len(summary["tested_textiles"]),
                    "seeds": sorted({int(s) for s in summary["splits"]})} for split, summary in real_summaries.items()}
    return {"profile": profile, "commit": commit, "date": date, "cpu": cpu,
            "sim": {"textiles": sim_textiles, "variants": list(variants), "seeds": list(sim_seeds)}, "real": real}


def provenance_line(record: dict) -> str:
    sim, real = record["sim"], record["real"]
    splits = "; ".join(f"{split} split: {r['textiles']} textiles, seeds {_span(r['seeds'])}" for split, r in real.items())
    return (f"**Run:** profile `{record['profile']}` · commit `{record['commit']}` · {record['date']} · {record['cpu']} · "
            f"simulated: {sim['textiles']} unseen test textiles, variants {', '.join(sim['variants'])}, seeds "
            f"{_span(sim['seeds'])} · real (unseen, each tested once per fold repetition): {splits}")


def markdown(rows: list[Row], record: dict, answers: list[str]) -> str:
    """The glance: the provenance line, the table, the vocabulary, and the answers in words; links
    relative to reports/."""
    lines = [provenance_line(record), "",
             "| claim | paper | ours | 95 % interval | test textiles | verdict | details |",
             "|---|---|---:|---:|---:|---|---|"]
    lines += [f"| {r.claim} | {r.paper} | {r.ours} | {r.interval} | {r.textiles} | **{r.word}** | [{r.link}]({r.link}) |"
              for r in rows]
    lines += ["", f"{VOCABULARY} ([docs/statistics.md](../docs/statistics.md)). A ratio is the claim's first error over "
                  "its second (Fig. 6b: the MSE at the n_EC shown over the MSE at n_EC = 1, a geometric mean over "
                  "textiles); an interval resamples the test textiles.", "", *answers]
    return "\n".join(lines) + "\n"


def answers(rows: list[Row], real_summaries: dict[str, dict], transfer: list[str] = ()) -> list[str]:
    """The questions a reader comes with, answered in a sentence each from the rows' words; `transfer`:
    the sim-to-real sentences (reports/sim_to_real.json's `brief`)."""
    by_key = {r.key: r for r in rows}
    out = []
    if "table1_force" in by_key:
        row = by_key["table1_force"]
        verdict = {"reproduced": "yes", "contradicted": "no, the baseline does better",
                   "not reproduced": "no difference found", "undecided": "undecided"}[row.word]
        out.append(f"- **Does the EC help a GNN forecast forces on unseen simulated textiles (Table I)?** {verdict.capitalize()}: "
                   f"without it the force error is {row.ours} that of ec1 (the paper: {row.paper.split(' (')[0]}).")
    summary = next(iter(real_summaries.values()), None)
    if summary is not None:
        sentences = [real_report.fig6b_sentence(summary, model) for model in summary["models"]]
        out.append("- **Does a larger EC help on real textiles (Fig. 6b)?** " + " ".join(sentences))
    sentences = []
    for setting, label in (("pull_sim", "On simulated textiles"), ("pull_real", "On real textiles")):
        if f"{setting}_rate" in by_key:
            rate, efficiency = by_key[f"{setting}_rate"], by_key[f"{setting}_efficiency"]
            sentences += [f"{label} the force exceeds its limit in {rate.ours} of the calibrated plans, against a target "
                          f"of at most {rate.bar}: {rate.word}.",
                          f"Their median efficiency is {efficiency.ours}, against a bar of {efficiency.bar}: "
                          f"{efficiency.word}."]
    if sentences:
        out.append("- **Can a robot pull safely on those forecasts?** " + " ".join(sentences))
    if transfer:
        out.append("- **Do models trained on simulated textiles forecast real ones?** " + " ".join(transfer))
    return out


def readme_block(text: str) -> str:
    """The glance as README.md carries it: between its markers, links made relative to the repository root."""
    moved = re.sub(r"\]\((?!https?:|#|\.\./)([^)]+)\)", r"](reports/\1)", text)
    return f"{BEGIN}\n{moved.replace('](../', '](')}{END}"


def write(out_dir: Path, rows: list[Row], record: dict, answer_lines: list[str]) -> str:
    """reports/glance.md and reports/glance.json (every row, its words and its sources); the Markdown."""
    text = markdown(rows, record, answer_lines)
    write_text_atomic(out_dir / "glance.md", text)
    payload = {"provenance": record, "rows": [as_json(asdict(r)) for r in rows]}
    write_text_atomic(out_dir / "glance.json", json.dumps(payload, indent=2, ensure_ascii=False) + "\n")
    return text
