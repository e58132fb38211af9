"""Sim-to-real: a simulated stretch as a real-textile record (hand-computed on a straight curve), the
folds over the simulated textiles, and the comparisons and words the report draws from hand-made runs."""

import numpy as np
import pytest

from elastic_context.stats import verdicts as v
from elastic_context.data.sim_stretch import stress_scale, stretch_textile
from elastic_context.errors import DataError
from elastic_context.reports import glance
from elastic_context.reports import sim_to_real as report
from elastic_context.training.sim_to_real import sim_folds


def test_a_straight_simulated_stretch_maps_onto_the_real_line_stress_at_the_same_fractions_of_sigma_max():
    scale = stress_scale(180.0, 6000.0)
    assert scale == pytest.approx(0.03)
    strain = np.linspace(0.0, 0.5, 51)
    textile = stretch_textile(20.0, strain, 12000.0 * strain, scale, 0.18, 180.0, 2, 33)  # reaches 6000 Pa at 0.5
    trial = textile.trials[0]
    assert textile.sample_id == "sim k=20" and textile.width_m == 0.18 and len(textile.trials) == 1
    # 12000 Pa × 0.03 = 360 N/m: σ_1 = 90 N/m at ε = 0.25, σ_2 = 180 N/m at ε = 0.5, both secants 360 N/m
    np.testing.assert_allclose(trial.ec[1], [360.0])
    np.testing.assert_allclose(trial.ec[2], [360.0, 360.0])
    assert trial.step_strain.size == 33 and trial.step_strain[-1] == pytest.approx(0.5)
    np.testing.assert_allclose(trial.step_force, 0.18 * 360.0 * trial.step_strain)  # F = w·σ


def test_a_stretch_that_stops_short_of_sigma_max_is_refused_naming_its_textile():
    strain = np.linspace(0.0, 0.5, 51)
    with pytest.raises(DataError, match=r"sim k=35: its stretch cannot give an EC \(sigma_max = 180"):
        stretch_textile(35.0, strain, 6000.0 * strain, 0.03, 0.18, 180.0, 1, 33)  # ends at 3000 Pa: 90 N/m


def test_the_simulated_folds_are_stratified_over_k():
    ks = [20.0 + 5 * i for i in range(10)]
    textiles = [stretch_textile(k, np.linspace(0, 0.5, 11), 12000.0 * np.linspace(0, 0.5, 11), 0.03, 0.18, 180.0, 1, 5)
                for k in ks]
    folds = sim_folds(textiles, ks, 5)
    for fold in range(5):
        members = sorted(float(name.split("=")[1]) for name, f in folds.items() if f == fold)
        assert len(members) == 2 and members[0] <= 40 < members[1]  # one from each block of 5 consecutive k
    with pytest.raises(DataError, match="10 simulated textiles are too few for 11 cross-validation folds"):
        sim_folds(textiles, ks, 11)


REAL = [f"real {i}" for i in range(6)]
SIM = [f"sim k={20 + 5 * i}" for i in range(6)]


def hand_made():
    """Six real and six simulated textiles, one model at n_EC = 1: the sim-trained runs' MSE on a real
    textile is 2× and 6× the real-trained one's in its two folds (mean 4×); on the simulated textiles
    the real-trained runs are 3× the sim-trained ones."""
    real_mse = {t: 1.0 + i for i, t in enumerate(REAL)}
    sim_mse = {t: 0.1 * (1 + i) for i, t in enumerate(SIM)}
    runs = {"mapping": {"real_sigma_max": 180.0, "sim_sigma_max_pa": 6000.0, "scale": 0.03, "side_m": 0.18,
                        "physical_line_stress_at_sigma_max": 6.0},
            "sim_folds": {t: i % 2 for i, t in enumerate(SIM)}, "real_seeds": [0],
            "sim_trained": [{"model": "mlp", "n_ec": 1, "fold": fold,
                             "real_per_textile": {t: factor * m for t, m in real_mse.items()},
                             "real_beyond_fraction": {t: 0.25 * fold for t in REAL},
                             "sim_per_textile": {t: m for t, m in sim_mse.items() if SIM.index(t) % 2 == fold}}
                            for fold, factor in ((0, 2.0), (1, 6.0))],
            "real_trained_on_sim": {"mlp": {"1": {"0": {t: 3.0 * m for t, m in sim_mse.items()}}}},
            "cubic_on_sim": {"1": dict(sim_mse)}}
    real_runs = {"mlp": {1: {0: {"per_textile": real_mse, "pchip_reference_per_textile": {t: 4.0 * m for t, m in
                                                                                         real_mse.items()}}}}}
    return runs, real_runs


def test_the_report_averages_a_textile_over_the_runs_that_tested_it_and_tests_each_direction():
    runs, real_runs = hand_made()
    summary = report.summarize(runs, real_runs, alpha=0.05, margin=1.25)
    assert summary["scores"]["real"]["sim_trained"]["mlp"][1]["real 2"] == pytest.approx(4.0 * 3.0)
    families = summary["families"]
    transfer = families["mlp/sim_vs_real_trained"]
    # six textiles all 4× worse: the signed-rank test's floor 2/2⁶ = 0.031 passes α = 0.05
    assert transfer["verdicts"][1].kind == v.WORSE and transfer["verdicts"][1].p == pytest.approx(2 / 64)
    assert transfer["intervals"][1] == pytest.approx((4.0, 4.0, 4.0))
    cubic = families["mlp/sim_trained_vs_cubic"]["verdicts"][1]  # 4× the real-trained MSE on both sides: a tie
    assert (cubic.kind, cubic.effect, cubic.detail["nonzero"]) == (v.UNDECIDED, pytest.approx(1.0), 0)
    assert families["mlp/real_vs_sim_trained_on_sim"]["verdicts"][1].kind == v.WORSE
    assert families["mlp/real_vs_sim_trained_on_sim"]["intervals"][1] == pytest.approx((3.0, 3.0, 3.0))
    assert summary["beyond_fraction"] == {"mlp": {1: pytest.approx(0.125)}}
    assert report.transfer_sentence(summary, "mlp") == (
        "Trained on simulated textiles, the paper's MLP against itself trained on real ones, on 6 unseen real "
        "textiles: worse at 1.")


def test_the_glance_row_states_what_is_tested_in_the_tests_words_with_its_ratio_and_sources():
    runs, real_runs = hand_made()
    summary = report.summarize(runs, real_runs, alpha=0.05, margin=1.25)
    rows = glance.sim_to_real_rows(v.as_json(summary))
    assert [(r.key, r.table, r.ours, r.interval, r.textiles, r.word) for r in rows] == [
        ("sim_to_real_mlp", glance.BEYOND, "4.00× at n_EC = 1", "4.00–4.00 (95 %)", 6, "worse at 1")]
    assert rows[0].cells == {1: {"ratio": pytest.approx(4.0), "word": "worse"}}
    assert [s["path"] for s in rows[0].sources][-1] == ["families", "mlp/sim_vs_real_trained", "verdicts", "1", "n"]


def test_which_model_transfers_best_is_a_family_of_the_two_sim_trained_models_on_the_real_textiles():
    runs, real_runs = hand_made()
    runs["sim_trained"] += [{**run, "model": "ec_curve", "real_per_textile": {t: m / 2 for t, m in
                                                                            run["real_per_textile"].items()}}
                            for run in runs["sim_trained"]]
    runs["real_trained_on_sim"]["ec_curve"] = runs["real_trained_on_sim"]["mlp"]
    real_runs["ec_curve"] = real_runs["mlp"]
    summary = report.summarize(runs, real_runs, alpha=0.05, margin=1.25)
    best = summary["families"]["sim_trained/ec_curve_vs_mlp"]  # half the MLP's MSE on each of 6 textiles
    assert best["verdicts"][1].kind == v.BETTER and best["intervals"][1] == pytest.approx((0.5, 0.5, 0.5))
    assert report.best_sentence(summary) == ("Both trained on simulated textiles, `ec_curve` against the paper's MLP on "
                                             "6 unseen real textiles: better at 1: `ec_curve` transfers best at n_EC = 1.")
    assert glance.sim_to_real_rows(v.as_json(summary))[-1].key == "sim_to_real_best"


def test_on_too_few_textiles_the_sentence_says_so_and_the_word_is_undecided():
    runs, real_runs = hand_made()
    real_runs["mlp"][1][0]["per_textile"] = {t: m for t, m in real_runs["mlp"][1][0]["per_textile"].items()
                                             if t in REAL[:3]}
    summary = report.summarize(runs, real_runs, alpha=0.05, margin=1.25)
    assert report.transfer_sentence(summary, "mlp").startswith(
        "Trained on simulated textiles, the paper's MLP against itself trained on real ones, on 3 unseen real "
        "textiles: 3 textiles: too few to decide")
    assert glance.sim_to_real_rows(v.as_json(summary))[0].word == "too few textiles at 1"
