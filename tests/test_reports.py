"""Report stage pieces: Table I with paired comparisons, Fig. 5 from the forecast CSVs, index.html."""

import json
import math

import numpy as np
import pytest

from elastic_context.errors import DataError
from elastic_context.reports import html, sim
from elastic_context.reports.stats import paired, ratio_of_means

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
    # per seed: ec1 means 0.625 and 1.0 vs baseline 2.5 and 6.5
    assert ec1_vs_baseline["per_seed"]["wins"] == 2
    assert math.isclose(ec1_vs_baseline["per_seed"]["geo_mean_ratio"], math.sqrt(0.625 / 2.5 * 1.0 / 6.5))
    # per textile: ratios 1/4, 1/4, 1/9, 1/4
    assert ec1_vs_baseline["per_textile"]["pairs"] == 4
    assert math.isclose(ec1_vs_baseline["per_textile"]["geo_mean_ratio"], (1 / 4 * 1 / 4 * 1 / 9 * 1 / 4) ** 0.25)
    assert math.isclose(summary["ratios"]["baseline_over_ec1"], 4.5 / 0.8125)
    interval = summary["ratio_intervals"]["baseline_over_ec1"]
    assert math.isclose(interval["ratio"], 4.5 / 0.8125)
    assert interval["per_seed"] == {"0": 2.5 / 0.625, "1": 6.5 / 1.0} and interval["min_per_seed"] == 4.0
    assert (tmp_path / "reports" / "figures" / "sim_error_by_k.png").stat().st_size > 5000
    table = (tmp_path / "reports" / "table1.md").read_text()
    assert "| ec1 vs baseline | 2 / 2 |" in table and "figures/sim_forecasts.png" in table
    assert (tmp_path / "reports" / "figures" / "sim_forecasts.png").stat().st_size > 5000


def test_declared_table1_metrics_are_the_few_scalars_with_stable_keys(metrics, tmp_path):
    sim.write_report(metrics, metrics.parent / "forecasts", tmp_path / "reports", ["baseline", "ec1"], [0, 1], n_actions=33)
    declared = json.loads((tmp_path / "reports" / "table1.json").read_text())
    assert set(declared) == {"force_mse", "force_std", "graph_mse", "graph_std", "baseline_over_ec1",
                             "baseline_over_ec1_rms"}
    assert declared["force_mse"] == {"baseline": 4.5, "ec1": 0.8125}  # means over the 4 (seed, textile) pairs
    assert declared["graph_mse"] == {"baseline": 100.0, "ec1": 100.0}  # 1e-4 m² in mm²
    ratio = declared["baseline_over_ec1"]
    assert set(ratio) == {"ratio", "ci_low", "ci_high", "p_one_sided"} and math.isclose(ratio["ratio"], 4.5 / 0.8125)
    # the RMS reading: mean √MSE, baseline (2 + 1 + 3 + 2) / 4 over ec1 (1 + 0.5 + 1 + 1) / 4
    assert math.isclose(declared["baseline_over_ec1_rms"]["ratio"], 2.0 / 0.875)
    detail = json.loads((tmp_path / "reports" / "table1_detail.json").read_text())
    assert ratio["p_one_sided"] == detail["comparisons"]["ec1_vs_baseline"]["per_textile"]["p_value_one_sided_t"]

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
    html.write_index(tmp_path / "reports" / "index.html", "Results", "intro *with* `code`",
                     [tmp_path / "reports" / "table1.md"], [("a caption", extra)])
    page = (tmp_path / "reports" / "index.html").read_text()
    # Table I, its ratio table, both unit readings and its paired comparisons; Fig. 5, the error-by-k figure and the extra one
    assert page.count("<table>") == 4 and "<em>with</em>" in page and "<code>code</code>" in page
    assert page.count('src="data:image/png;base64,') == 3
    assert 'src="figures' not in page and "http" not in page.split("<body>")[1]


def test_a_p_value_that_cannot_be_computed_is_null_with_its_reason_never_nan():
    import json as json_module

    from elastic_context.reports.stats import format_p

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


def _summary(ec1_over_oracle=(0.8, 0.6, 1.05), graphs=(5.0e-5, 5.2e-5, 5.1e-5), outer_over_inner=3.0,
             baseline_over_ec1=(9.0, 6.0, 14.0)) -> dict:
    """A Table I summary as sim.summarize writes it, with the numbers each sentence reads set by hand."""
    def interval(values):
        return {"ratio": values[0], "ci95_low": values[1], "ci95_high": values[2], "pairs": 20, "min_per_seed": 5.0}

    test = {"wins": 20, "pairs": 20, "p_value_one_sided_t": 1e-8}
    return {"rows": {v: {"graph_mse_mean": g} for v, g in zip(("baseline", "oracle", "ec1"), graphs)},
            "ratio_intervals": {"baseline_over_ec1": interval(baseline_over_ec1), "ec1_over_oracle": interval(ec1_over_oracle)},
            "comparisons": {"ec1_vs_baseline": {"per_textile": test}}, "paper_ratios": {"ec1_over_oracle": 1.30},
            "baseline_error_by_k": {"outer_over_inner": outer_over_inner, "outer_mean": 0.9, "inner_mean": 0.3}}


def test_each_conclusion_of_table1_follows_its_numbers():
    supported = "\n".join(sim.reading(_summary()))
    assert "tells the model as much as the true stiffness does" in supported
    assert "all variants move the cloth alike; what EC changes is the force" in supported
    assert "it forecasts one average textile" in supported

    worse_than_oracle = "\n".join(sim.reading(_summary(ec1_over_oracle=(2.0, 1.6, 2.5))))
    assert "as much as the true stiffness" not in worse_than_oracle
    assert "2.00× that of the oracle" in worse_than_oracle and "the true stiffness tells the model more" in worse_than_oracle

    graphs_apart = "\n".join(sim.reading(_summary(graphs=(5.0e-5, 9.0e-5, 5.0e-5))))
    assert "all variants move the cloth alike" not in graphs_apart
    assert "(1.80× apart): more than 1.25× apart, so the variants do not move the cloth alike" in graphs_apart

    no_force_effect = "\n".join(sim.reading(_summary(baseline_over_ec1=(1.1, 0.8, 1.4))))
    assert "what EC changes is the force" not in no_force_effect and "includes no difference" in no_force_effect

    flat = "\n".join(sim.reading(_summary(outer_over_inner=1.2)))
    assert "one average textile" not in flat and "1.2× its error" in flat and "not concentrated at the extremes" in flat


def test_protocol_facts_come_from_the_params_not_from_literals(metrics, tmp_path):
    sim.write_report(metrics, metrics.parent / "forecasts", tmp_path / "reports", ["baseline", "ec1"], [0, 1], n_actions=11)
    assert "over the 11 actions" in (tmp_path / "reports" / "table1.md").read_text()
    from pathlib import Path

    sources = {path.name: path.read_text() for path in (Path(sim.__file__).parent).glob("*.py")}
    for known in ("33 actions", "one per stitch pattern", "one unseen textile per stitch", "4 unseen"):
        assert not [name for name, text in sources.items() if known in text], known


def test_the_beyond_range_sentence_of_the_real_report_follows_its_ratios():
    from elastic_context.reports.real import beyond_sentence

    def rows(*ratios):
        return [{"n_ec": n, "ec_curve_beyond_ratio": r} for n, r in enumerate(ratios)]

    held = beyond_sentence("ec_curve", rows(None, 1.02, 0.8, 0.5))
    assert held == ("EC curve beyond its training range stays within 1.05× of the monotone cubic at every n_EC ≥ 1 "
                    "with such frames (0.50–1.02×).")
    broken = beyond_sentence("ec_curve", rows(None, 1.02, 1.30, 0.5))
    assert "stays within" not in broken and broken.endswith("by more than 1.05× at n_EC = 2: 1.30×.")
    assert "nothing is said about it there" in beyond_sentence("ec_curve", rows(None, None, None))


def test_the_within_range_sentence_and_the_readme_paragraph_say_n_ec_by_n_ec_where_ec_curve_beats_the_cubic():
    from elastic_context.reports.real import readme_paragraph, within_sentence

    def rows(model_within, cubic_within, beyond):
        return [{"n_ec": n, "ec_curve_within_mse": m, "pchip_reference_within_mse": c, "ec_curve_beyond_ratio": b}
                for n, (m, c, b) in enumerate(zip(model_within, cubic_within, beyond))]

    mixed = rows([9.0, 2.0, 1.0, 3.0], [None, 3.0, 1.5, 2.0], [None, None, None, None])
    assert within_sentence("ec_curve", mixed) == ("EC curve within its training range beats the monotone cubic at "
                                                  "n_EC = 1 and 2, not at n_EC = 3.")
    everywhere = rows([9.0, 2.0, 1.0], [None, 3.0, 1.5], [None, 0.9, 1.2])
    assert within_sentence("ec_curve", everywhere).endswith("at every n_EC ≥ 1 (n_EC = 1 and 2).")
    text = readme_paragraph({"stitch": {"models": ["mlp", "ec_curve"], "range_rows": mixed},
                             "stretch": {"models": ["mlp", "ec_curve"], "range_rows": everywhere}})
    assert text == ("**Real textiles** (paper Fig. 6b, `reports/real_nec.md`): against the monotone cubic through the "
                    "same EC points, `ec_curve` forecasts the force of unseen textiles better within its training range "
                    "on the stitch split at n_EC = 1 and 2 but not at n_EC = 3; on the stretch split at every n_EC; past "
                    "its training range it is worse than the cubic at n_EC = 2.")
