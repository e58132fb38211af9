"""Report stage pieces: Table I with paired comparisons, Fig. 5 from the forecast CSVs, index.html."""

import json
import math

import numpy as np
import pytest

from elastic_context.errors import DataError
from elastic_context.reports import html, sim
from elastic_context.stats.comparisons import paired, ratio_of_means
from elastic_context.stats.verdicts import Verdict

# per (variant, seed): force MSE of the two test textiles k = 30 and k = 90
FORCE_MSE = {("baseline", 0): (4.0, 1.0), ("baseline", 1): (9.0, 4.0),
             ("ec1", 0): (1.0, 0.25), ("ec1", 1): (1.0, 1.0)}


def write_run(metrics, variant, seed, per_textile):
    directory = metrics / variant
    directory.mkdir(parents=True, exist_ok=True)
    payload = {"variant": variant, "seed": seed, "force_mse_mean": float(np.mean(per_textile)),
               "per_textile": {k: {"force_mse": f, "graph_mse": 1e-4} for k, f in zip(("30", "90"), per_textile)}}
    (directory / f"{seed}.json").write_text(json.dumps(payload))
    rows = ["k,step,displacement_m,true_force_n,predicted_force_n"]
    rows += [f"{k},{step},{0.04 * step},{step * 0.5},{step * 0.45}" for k in (30, 90) for step in (1, 2, 3)]
    forecasts = metrics.parent / "forecasts" / variant
    forecasts.mkdir(parents=True, exist_ok=True)
    (forecasts / f"{seed}.csv").write_text("\n".join(rows) + "\n")


@pytest.fixture()
def metrics(tmp_path):
    for (variant, seed), values in FORCE_MSE.items():
        write_run(tmp_path / "metrics", variant, seed, values)
    return tmp_path / "metrics"


def test_paired_statistics_by_hand():
    result = paired([1.0, 1.0, 4.0], [4.0, 1.0, 1.0])
    assert result["wins"] == 1 and result["pairs"] == 3
    assert math.isclose(result["geo_mean_ratio"], 1.0)  # (1/4 · 1 · 4)^(1/3)


def test_one_sided_p_is_half_the_two_sided_when_the_effect_points_that_way():
    a, b = [1.0, 2.0, 1.5, 0.5], [2.0, 5.0, 2.0, 4.0]
    result = paired(a, b)
    assert math.isclose(result["p_value_one_sided_t"], result["p_value_log_paired_t"] / 2)
    assert math.isclose(result["p_value_one_sided_wilcoxon"], 1 / 16)  # all 4 signs agree: 1 of 2^4 sign patterns
    assert paired(b, a)["p_value_one_sided_t"] > 0.5


def test_ratio_of_means_and_its_bootstrap_interval():
    result = ratio_of_means([4.0, 9.0, 1.0, 4.0], [1.0, 1.0, 0.25, 1.0])
    assert math.isclose(result["ratio"], 18 / 3.25) and result["pairs"] == 4
    assert result["ci95_low"] <= result["ratio"] <= result["ci95_high"]
    # each resample's ratio lies between the smallest and largest per-pair ratio (4 and 9)
    assert 4.0 <= result["ci95_low"] and result["ci95_high"] <= 9.0
    constant = ratio_of_means([2.0, 4.0, 6.0], [1.0, 2.0, 3.0])
    assert constant["ci95_low"] == constant["ci95_high"] == constant["ratio"] == 2.0


def test_table1_has_paired_comparisons_and_the_forecast_figure(metrics, tmp_path):
    summary = sim.write_report(metrics, metrics.parent / "forecasts", tmp_path / "reports", ["baseline", "ec1"], [0, 1], n_actions=33)
    ec1_vs_baseline = summary["comparisons"]["ec1_vs_baseline"]
    # both seeds test k = 30 and 90: the unit is the textile, its MSE averaged over the two runs:
    # ec1 1.0 and 0.625 against baseline 6.5 and 2.5; 2 textiles cannot decide anything (p ≥ 0.5): not tested
    assert ec1_vs_baseline.n == 2 and ec1_vs_baseline.detail["wins"] == 2
    assert math.isclose(ec1_vs_baseline.effect, math.sqrt(1.0 / 6.5 * 0.625 / 2.5))
    assert ec1_vs_baseline.p is None and ec1_vs_baseline.too_few and ec1_vs_baseline.kind == "undecided"
    assert math.isclose(summary["ratios"]["baseline_over_ec1"], 4.5 / 0.8125)
    interval = summary["ratio_intervals"]["baseline_over_ec1"]
    assert math.isclose(interval["ratio"], 4.5 / 0.8125)
    assert interval["per_seed"] == {"0": 2.5 / 0.625, "1": 6.5 / 1.0} and interval["min_per_seed"] == 4.0
    assert (tmp_path / "reports" / "figures" / "sim_error_by_k.png").stat().st_size > 5000
    table = (tmp_path / "reports" / "table1.md").read_text()
    assert "| ec1 vs baseline | force MSE | 2 | 2 |" in table and "figures/sim_forecasts.png" in table
    assert "2 textiles: too few to decide (a signed-rank test on 2 cannot go below p = 0.5" in table
    assert (tmp_path / "reports" / "figures" / "table1_ratios.png").stat().st_size > 5000
    assert (tmp_path / "reports" / "figures" / "sim_forecasts.png").stat().st_size > 5000


def test_declared_table1_metrics_are_the_few_scalars_with_stable_keys(metrics, tmp_path):
    sim.write_report(metrics, metrics.parent / "forecasts", tmp_path / "reports", ["baseline", "ec1"], [0, 1], n_actions=33)
    declared = json.loads((tmp_path / "reports" / "table1.json").read_text())
    assert set(declared) == {"force_mse", "force_std", "graph_mse", "graph_std", "baseline_over_ec1",
                             "baseline_over_ec1_rms", "ec1_over_baseline_graph"}
    assert declared["force_mse"] == {"baseline": 4.5, "ec1": 0.8125}  # means over the 4 (seed, textile) pairs
    assert declared["graph_mse"] == {"baseline": 100.0, "ec1": 100.0}  # 1e-4 m² in mm²
    ratio = declared["baseline_over_ec1"]
    assert set(ratio) == {"ratio", "ci_low", "ci_high", "p_signed_rank", "textiles"}
    assert math.isclose(ratio["ratio"], 4.5 / 0.8125) and ratio["textiles"] == 2
    # the RMS reading: mean √MSE, baseline (2 + 1 + 3 + 2) / 4 over ec1 (1 + 0.5 + 1 + 1) / 4
    assert math.isclose(declared["baseline_over_ec1_rms"]["ratio"], 2.0 / 0.875)
    detail = json.loads((tmp_path / "reports" / "table1_detail.json").read_text())
    assert ratio["p_signed_rank"] == detail["comparisons"]["ec1_vs_baseline"]["p"]
    assert detail["comparisons"]["ec1_vs_baseline"]["kind"] == "undecided"

    def keys(tree, prefix=""):
        for key, value in tree.items():
            yield from keys(value, f"{prefix}{key}.") if isinstance(value, dict) else [f"{prefix}{key}"]
    assert all(" " not in key and not key.split(".")[-1].isdigit() for key in keys(declared))


def runs_with_errors(errors: list[float]) -> dict:
    """baseline, oracle and ec1 with the same force MSEs on every test textile of one seed."""
    per_textile = {str(k): {"force_mse": e, "graph_mse": 1e-4} for k, e in enumerate(errors)}
    return {variant: {0: {"per_textile": per_textile}} for variant in ("oracle", "baseline", "ec1")}


def test_the_paper_units_are_read_by_how_their_spread_matches_ours():
    # MSEs 1 and 4: std/mean 0.85 (ddof 1); their roots 1 and 2: 0.47. The paper's rows: 0.77, 1.15, 1.12.
    skewed_once = sim.units_reading(runs_with_errors([1.0, 4.0]))
    assert math.isclose(skewed_once["mse_spread"]["ec1"], math.sqrt(4.5) / 2.5)
    assert math.isclose(skewed_once["rms_spread"]["ec1"], math.sqrt(0.5) / 1.5)
    assert skewed_once["supported"] == "mse"
    # MSEs 0.01 and 1: 1.39; their roots 0.1 and 1: 1.16, now the closer one
    assert sim.units_reading(runs_with_errors([0.01, 1.0]))["supported"] == "rms"
    assert sim.units_reading(runs_with_errors([0.5])) is None  # one test textile: no spread, no sentence


def test_the_units_sentence_names_the_reading_its_numbers_chose(metrics, tmp_path):
    summary = sim.write_report(metrics, metrics.parent / "forecasts", tmp_path / "reports", ["baseline", "ec1"], [0, 1], n_actions=33)
    text = (tmp_path / "reports" / "table1.md").read_text()
    supported = summary["units_reading"]["supported"]
    assert "## Both readings of the paper's units" in text
    assert f"the paper's numbers read as {'MSEs' if supported == 'mse' else 'RMS errors'}" in text
    assert f"{summary['rms_ratio_intervals']['baseline_over_ec1']['ratio']:.2f}×" in text


def test_report_reads_exactly_the_runs_of_the_params(metrics, tmp_path):
    write_run(metrics, "ec1", 7, (100.0, 100.0))  # left over from an earlier params set
    summary = sim.write_report(metrics, metrics.parent / "forecasts", tmp_path / "reports", ["baseline", "ec1"], [0, 1], n_actions=33)
    assert summary["rows"]["ec1"]["seeds"] == [0, 1]
    with pytest.raises(DataError, match=r"ec2/0\.json: missing"):
        sim.write_report(metrics, metrics.parent / "forecasts", tmp_path / "reports", ["baseline", "ec2"], [0], n_actions=33)


def test_index_html_is_self_contained(metrics, tmp_path):
    sim.write_report(metrics, metrics.parent / "forecasts", tmp_path / "reports", ["baseline", "ec1"], [0, 1], n_actions=33)
    extra = tmp_path / "reports" / "figures" / "sim_forecasts.png"
    lead = tmp_path / "reports" / "lead.md"
    lead.write_text("| claim | verdict |\n|---|---|\n| a | **reproduced** |\n")
    html.write_index(tmp_path / "reports" / "index.html", "Results", "intro *with* `code`", lead,
                     [("a headline", extra)], [tmp_path / "reports" / "table1.md"], [("a caption", extra)])
    page = (tmp_path / "reports" / "index.html").read_text()
    # the lead's table first, then its headline figure before the intro
    assert page.index("<table>") < page.index("a headline") < page.index("<em>with</em>")
    # the lead, then Table I, its ratio table, both unit readings and its paired comparisons
    assert page.count("<table>") == 5 and "<code>code</code>" in page
    # the headline; the ratios, Fig. 5 and the error-by-k figures; the extra one
    assert page.count('src="data:image/png;base64,') == 5
    assert 'src="figures' not in page and "http" not in page.split("<body>")[1]


def test_a_p_value_that_cannot_be_computed_is_null_with_its_reason_never_nan():
    import json as json_module

    from elastic_context.stats.comparisons import format_p

    single = paired([1.0], [2.0])
    assert single["wins"] == 1 and single["p_value_log_paired_t"] is None and "1 pair(s)" in single["p_value_note"]
    equal = paired([1.0, 2.0], [1.0, 2.0])
    assert equal["p_value_one_sided_t"] is None and "equal" in equal["p_value_note"]
    diverged = paired([float("inf"), 1.0, 2.0], [1.0, 1.0, 1.0])  # a run whose error blew up: t-test undefined
    assert diverged["p_value_log_paired_t"] is None and diverged["p_value_one_sided_wilcoxon"] == 1.0
    assert "undefined" in diverged["p_value_note"]
    for result in (single, equal, diverged):
        assert "NaN" not in json_module.dumps(result)
    assert format_p(None) == "—" and format_p(0.012345) == "0.0123"


def _verdict(kind: str, p: float = 1e-4, n: int = 20, margin: float = 1.25) -> Verdict:
    return Verdict(kind, "signed-rank, two-sided", n, p, 0.05, 0.9, {"alpha": 0.05, "margin": margin, "wins": 20})


def _summary(oracle="equivalent", graph="equivalent", extremes="worse", baseline="better") -> dict:
    """A Table I summary as sim.summarize writes it, with the verdict each sentence reads set by hand."""
    def interval(values):
        return {"ratio": values[0], "ci95_low": values[1], "ci95_high": values[2], "pairs": 20, "min_per_seed": 5.0}

    return {"rows": {v: {"graph_mse_mean": 5e-5} for v in ("baseline", "oracle", "ec1")},
            "ratio_intervals": {"baseline_over_ec1": interval((9.0, 6.0, 14.0)), "ec1_over_oracle": interval((0.9, 0.7, 1.1))},
            "comparisons": {"ec1_vs_baseline": _verdict(baseline), "ec1_vs_oracle": _verdict(oracle, p=0.4)},
            "graph_comparisons": {"ec1_vs_baseline": _verdict(graph), "ec1_vs_oracle": _verdict("equivalent")},
            "paper_ratios": {"baseline_over_ec1": 11.78, "ec1_over_oracle": 1.30}, "margin": 1.25,
            "baseline_error_by_k": {"outer_over_inner": 3.0, "outer_mean": 0.9, "inner_mean": 0.3,
                                    "verdict": Verdict(extremes, "Mann–Whitney U, two-sided, 8 vs 12", 20, 0.01, 0.05)}}


def test_each_conclusion_of_table1_is_the_verdict_of_its_test():
    supported = "\n".join(sim.reading(_summary()))
    assert "Each comparison: the exact two-sided signed-rank test on the 20 test textiles" in supported
    assert "ec1's error is lower than baseline's (p = 0.0001); ec1 wins on 20 of 20 textiles." in supported
    assert ("ec1's and the oracle's errors are equivalent within 1.25× (p = 0.4): "
            "one EC value, measured by stretching the textile, tells the model as much as the true stiffness does") in supported
    assert "the variants move the cloth alike; what EC changes is the force" in supported
    assert "it forecasts one average textile" in supported

    # a non-significant difference is never read as "as much as": undecided, and what would decide it
    open_oracle = "\n".join(sim.reading(_summary(oracle="undecided")))
    assert "as much as the true stiffness" not in open_oracle
    assert "whether ec1's error differs from the oracle's is undecided" in open_oracle and "more test textiles" in open_oracle

    graphs_open = "\n".join(sim.reading(_summary(graph="undecided")))
    assert "move the cloth alike;" not in graphs_open and "no claim that the variants move the cloth alike" in graphs_open

    flat = "\n".join(sim.reading(_summary(extremes="undecided")))
    assert "one average textile" not in flat and "undecided on 20 textiles whether its error concentrates" in flat


def test_protocol_facts_come_from_the_params_not_from_literals(metrics, tmp_path):
    sim.write_report(metrics, metrics.parent / "forecasts", tmp_path / "reports", ["baseline", "ec1"], [0, 1], n_actions=11)
    assert "over the 11 actions" in (tmp_path / "reports" / "table1.md").read_text()
    from pathlib import Path

    sources = {path.name: path.read_text() for path in (Path(sim.__file__).parent).glob("*.py")}
    for known in ("33 actions", "one per stitch pattern", "one unseen textile per stitch", "4 unseen"):
        assert not [name for name, text in sources.items() if known in text], known


def test_the_real_sentences_are_the_verdicts_of_per_textile_tests():
    from elastic_context.reports.real import beyond_sentence, fig6b_sentence, within_sentence
    from elastic_context.stats.verdicts import compare_family, no_worse

    def scores(values):
        return {f"t{i:02d}": float(x) for i, x in enumerate(values)}

    cubic = scores([2.0 + 0.1 * i for i in range(16)])
    better = (scores([1.0] * 16), cubic)
    # the mean favours ec_curve at n_EC = 2 (0.81×) but it wins only 8 of 16: undecided, never "better"
    mixed = (scores([0.5, 1.3] * 8), scores([1.0] * 16))
    family = {"label": "EC curve vs monotone cubic, within the training range",
              "verdicts": compare_family({1: better, 2: mixed}, 0.05, 1.25)}
    assert family["verdicts"][2].effect < 1 and family["verdicts"][2].kind == "undecided"
    summary = {"models": ["ec_curve"], "margin": 1.25, "families": {"ec_curve/within_vs_pchip_reference": family},
               "beyond": {"ec_curve": {}}}
    sentence = within_sentence("ec_curve", summary)
    assert sentence == ("EC curve within its training range against the monotone cubic, on 16 textiles: better at 1; "
                        "no difference shown at 2 (p-values in the table).")
    assert "nothing is said about it there" in beyond_sentence("ec_curve", summary)
    four = {n: no_worse(scores([0.6, 1.8, 0.9, 1.5]), scores([1.0] * 4), 0.025, 1.25) for n in (1, 2)}
    stretch = {**summary, "beyond": {"ec_curve": four}}
    assert beyond_sentence("ec_curve", stretch) == (
        "EC curve beyond its training range, against the monotone cubic: 4 textiles: too few to decide (a signed-rank "
        "test on 4 cannot go below p = 0.12; 7 could decide it).")
    spread8 = {n: no_worse(scores([0.6, 1.8, 0.9, 1.5] * 2), scores([1.0] * 8), 0.025, 1.25) for n in (1, 2)}
    assert "not shown to be within 1.25× on 8 textiles" in beyond_sentence("ec_curve", {**summary, "beyond": {"ec_curve": spread8}})
    tight = {n: no_worse(scores([1.0, 1.01, 0.99, 1.0] * 2), scores([1.0] * 8), 0.025, 1.25) for n in (1, 2)}
    assert "is no worse than the monotone cubic within 1.25× at n_EC = 1 and 2" in beyond_sentence(
        "ec_curve", {**summary, "beyond": {"ec_curve": tight}})
    # the same tight ratios on 4 textiles: a t-test would pass, but 4 textiles decide nothing at 0.025
    four_tight = {n: no_worse(scores([1.0, 1.01, 0.99, 1.0]), scores([1.0] * 4), 0.025, 1.25) for n in (1, 2)}
    assert "4 textiles: too few to decide" in beyond_sentence("ec_curve", {**summary, "beyond": {"ec_curve": four_tight}})
    # Fig. 6b in words: the paper's word for the paper's MLP, the tests' own for the EC-curve model (ours)
    larger = {"models": ["mlp", "ec_curve"], "families": {
        "ec_curve/vs_nec1": {"verdicts": compare_family({2: better, 3: better}, 0.05, 1.25)},
        "mlp/vs_nec1": {"verdicts": compare_family({2: mixed, 3: mixed}, 0.05, 1.25)}}}
    assert fig6b_sentence(larger, "ec_curve") == ("`ec_curve` (ours) against n_EC = 1, on 16 unseen textiles: better "
                                                  "at every n_EC (2 and 3).")
    assert fig6b_sentence(larger, "mlp") == ("The paper's MLP, Fig. 6b's claim that n_EC = 2 and 3 beat n_EC = 1: not "
                                             "reproduced on 16 unseen textiles (no difference shown at every n_EC (2 and "
                                             "3)).")
    partly = {**larger, "families": {"mlp/vs_nec1": {"verdicts": compare_family({2: better, 3: mixed}, 0.05, 1.25)}}}
    assert fig6b_sentence(partly, "mlp") == ("The paper's MLP, Fig. 6b's claim that n_EC = 2 and 3 beat n_EC = 1: partly "
                                             "on 16 unseen textiles (at 2; no difference shown at 3).")

