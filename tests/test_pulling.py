"""Force-limited pulling over models and limits (evaluation/pulling.py, reports/pulling.py): the margin comes from the
calibration pulls alone, the tables and sentences follow the numbers."""

import math

import numpy as np
import pytest

from elastic_context import planning
from elastic_context.evaluation import pulling
from elastic_context.reports import pulling as pull_report

ACTIONS = np.arange(1, 6) / 5.0


def pull(seed: int, name: str, shortfall: float, scale: float = 1.0) -> pulling.Pull:
    truth = scale * np.array([1.0, 2.0, 3.0, 4.0, 5.0])
    return pulling.Pull(seed, name, ACTIONS, truth - shortfall, truth)


def calibration(n: int) -> list[pulling.Pull]:
    return [pull(i % 3, f"val{i}", shortfall=0.1 * (i + 1)) for i in range(n)]  # shortfalls 0.1 … 0.1·n N


LIMITS = {"3.5 N": {0: 3.5, 1: 3.5, 2: 3.5}}


def each_seed(pulls: list[pulling.Pull]) -> dict[int, list[pulling.Pull]]:
    """The same calibration pulls for each of the seeds 0-2."""
    return dict.fromkeys(range(3), pulls)


def test_the_margin_is_set_by_the_calibration_pulls_and_no_test_pull_moves_it():
    test = [pull(0, "t0", 0.5), pull(1, "t1", 0.0)]
    results = pulling.evaluate_model(each_seed(calibration(19)), test, LIMITS, [0.05, 0.1])["3.5 N"]
    # scores 3.5 − max(forecast up to the first true force above 3.5, i.e. the 4th): 3.5 − (4 − s) = s − 0.5
    assert results["alpha0.05"]["margin_n"] == pytest.approx(1.9 - 0.5)  # the 19th of 19
    assert results["alpha0.1"]["margin_n"] == pytest.approx(1.8 - 0.5)   # the 18th
    changed = [pull(0, "t0", 3.0, scale=2.0), pull(1, "t1", -1.0)]  # other test textiles' data entirely
    again = pulling.evaluate_model(each_seed(calibration(19)), changed, LIMITS, [0.05, 0.1])["3.5 N"]
    assert {k: v["margin_n"] for k, v in again.items()} == {k: v["margin_n"] for k, v in results.items()}
    assert [r["violation"] for r in results["uncalibrated"]["rows"]] == [True, False]
    assert results["uncalibrated"]["margin_n"] == 0.0 and results["alpha0.05"]["violations"] == 0


def test_too_few_calibration_pulls_give_an_infinite_margin_and_the_smallest_certifiable_rate():
    results = pulling.evaluate_model(each_seed(calibration(15)), [pull(0, "t", 0.5)], LIMITS, [0.05, 0.1])["3.5 N"]
    assert math.isinf(results["alpha0.05"]["margin_n"])  # ⌈16 · 0.95⌉ = 16 > 15
    assert results["alpha0.05"]["rows"][0] == {"seed": 0, "textile": "t", "limit_n": 3.5, "stop": 0, "best": 3,
                                               "violation": False, "efficiency": 0.0, "edge": False}
    assert results["alpha_min"]["alpha"] == 1 / 16 and results["alpha_min"]["margin_n"] == pytest.approx(1.5 - 0.5)


def test_the_sentences_follow_the_numbers():
    small = [pull(i % 3, f"v{i}", 0.02 * (i + 1)) for i in range(15)]  # scores ≤ −0.2: the margin is 0
    good = pulling.evaluate_model(each_seed(small), [pull(s, f"t{s}", 0.2) for s in range(3)], LIMITS, [0.05])
    bad = pulling.evaluate_model(each_seed([pull(i % 3, f"v{i}", 0.05) for i in range(15)]),
                                 [pull(s, f"t{s}", 1.5) for s in range(3)], LIMITS, [0.05])
    text = "\n".join(pull_report.sim_markdown({"ec1": good, "baseline": bad}, [0.05], 0.05, 0.9))
    assert "**α = 5 % cannot be certified** by 15 calibration pulls" in text
    assert ("ec1's calibrated plan: its violation rate is consistent with 5 % (0 of 3 plans on 3 textiles, "
            "Clopper–Pearson 95 % 0.0–70.8 %") in text
    assert "its efficiency reaches the 90 % efficiency bar (median 100 %" in text
    assert "Where ec1's plan fails: nowhere." in text
    # 3 textiles cannot tell which plans reach further: the sentence says so, and why
    assert "whether ec1's plans reach further than baseline's is undecided" in text and "too few to decide" in text
    flipped = "\n".join(pull_report.sim_markdown({"ec1": bad, "baseline": good}, [0.05], 0.05, 0.9))
    assert "its violation rate exceeds 5 % (3 of 3 plans on 3 textiles" in flipped
    assert "its efficiency falls short of the 90 % efficiency bar" in flipped
    assert "ec1's margin is wider than baseline's" not in flipped and "baseline's margin is wider than ec1's at 0 of 1" in flipped
    assert "Where ec1's plan fails: t0 (seed 0, 3.5 N); t1 (seed 1, 3.5 N); t2 (seed 2, 3.5 N)." in flipped


def test_the_brief_follows_the_numbers_in_words_only_one_claim_a_sentence():
    small = [pull(i % 3, f"v{i}", 0.02 * (i + 1)) for i in range(19)]  # 19 pulls certify α = 5 %
    good = pulling.evaluate_model(each_seed(small), [pull(s, f"t{s}", 0.2) for s in range(3)], LIMITS, [0.05])
    bad = pulling.evaluate_model(each_seed([pull(i % 3, f"v{i}", 0.05) for i in range(19)]),
                                 [pull(s, f"t{s}", 1.5) for s in range(3)], LIMITS, [0.05])

    def real(shortfall_curve: float, shortfall_cubic: float) -> dict:
        one = {0: 3.5}
        return {"ec_curve": {n: pulling.evaluate_model({}, [pull(0, "r", shortfall_curve)], {"p50": one}, [], guard=True)
                             for n in (1, 5)},
                "monotone cubic": {n: pulling.evaluate_model({}, [pull(0, "r", shortfall_cubic)], {"p50": one}, [],
                                                             guard=True) for n in (1, 5)}}

    lines = pull_report.brief({"ec1": good, "baseline": bad}, real(0.0, 1.0), [0.05], 0.05, 0.9, [1, 5], 0.08, 0.85)
    assert lines[0] == ("- On unseen simulated textiles, ec1's calibrated plans let the force exceed its limit in 0 % of "
                        "plans: that rate is consistent with 5 %, the target.")
    assert lines[1] == "- Their median efficiency is 100 %: it reaches the 90 % efficiency bar."
    # 3 textiles cannot tell which plans reach further: the sentence says so, with no p-value
    assert lines[2].startswith("- baseline's calibrated margin is wider at no limit, and whether ec1's plans reach "
                               "further than baseline's is undecided: 3 textiles: too few to decide")
    assert "On unseen real textiles at n_EC = 5, ec_curve's plans exceed the limit in 0 % of plans" in "\n".join(lines)
    assert not any("(p = " in line for line in lines)  # the tables carry the p-values
    flipped = pull_report.brief({"ec1": bad, "baseline": good}, real(1.0, 0.0), [0.05], 0.05, 0.9, [1, 5], 0.08, 0.85)
    assert "100 % of plans: that rate exceeds 5 %, the target" in flipped[0]
    assert flipped[1].endswith("it falls short of the 90 % efficiency bar.")
    few = pulling.evaluate_model(each_seed(small[:15]), [pull(0, "t0", 0.2)], LIMITS, [0.05])
    assert "cannot certify 5 %" in pull_report.brief({"ec1": few, "baseline": few}, {}, [0.05], 0.05, 0.9, [1, 5],
                                                     0.08, 0.85)[0]


def test_the_range_guard_stops_a_plan_at_the_range_edge_and_says_so():
    truth = np.array([1.0, 2.0, 3.0, 4.0, 5.0])
    edge = pulling.Pull(0, "r", ACTIONS, truth - 2.0, truth, reach=2)  # forecasts too low; the model knows 2 actions
    results = pulling.evaluate_model({}, [edge], LIMITS, [], guard=True)["3.5 N"]
    plain, guarded = results["uncalibrated"]["rows"][0], results["uncalibrated_guarded"]["rows"][0]
    assert (plain["stop"], plain["violation"], plain["edge"]) == (5, True, False)  # 5.5 − 2 ≤ … every forecast ≤ 3.5
    assert (guarded["stop"], guarded["violation"], guarded["edge"]) == (2, False, True)
    assert guarded["efficiency"] == pytest.approx(ACTIONS[1] / ACTIONS[2])  # stopped at 2 of the 3 safe actions
    assert results["uncalibrated_guarded"]["stopped_at_edge"] == 1
    # a pull without a range (the cubic) is planned the same with and without the guard
    free = pulling.evaluate_model({}, [pulling.Pull(0, "c", ACTIONS, truth - 2.0, truth)], LIMITS, [], guard=True)["3.5 N"]
    assert free["uncalibrated_guarded"]["rows"][0]["stop"] == free["uncalibrated"]["rows"][0]["stop"] == 5


def test_a_real_pulls_reach_is_the_actions_within_the_models_training_range():
    assert pulling.reach_of(np.array([0.2, 0.9, 1.2, 1.25, 1.6]), 1.2) == 3
    assert pulling.reach_of(np.array([0.2, 0.9]), 1.2) == 2 and pulling.reach_of(np.array([1.3, 1.4]), 1.2) == 0


def test_stored_calibration_pulls_give_the_margin_of_their_scores():
    truth = [1.0, 2.0, 3.0, 4.0, 5.0]
    # shortfall s: the 4th true force is the first above 3.5, so the score is 3.5 − (4 − s) = s − 0.5
    payload = {"calibration_pulls": [{"textile": f"x{i}", "trial": "video2", "strain": ACTIONS.tolist(), "true_n": truth,
                                      "forecast_n": [t - 0.1 * (i + 1) for t in truth]} for i in range(19)]}
    stored = pulling.stored_calibration(payload, seed=0)
    assert [p.textile for p in stored[:2]] == ["x0 / video2", "x1 / video2"] and stored[0].reach is None
    results = pulling.evaluate_model({0: stored}, [pull(0, "t", 0.0)], {"3.5 N": {0: 3.5}}, [0.05, 0.1])["3.5 N"]
    assert results["alpha0.05"]["margins_n"][0] == pytest.approx(1.9 - 0.5)
    assert results["alpha0.1"]["margins_n"][0] == pytest.approx(1.8 - 0.5)


def test_cross_calibration_gives_each_seed_every_out_of_fold_pull_but_those_of_its_own_test_textiles():
    validation = [pull(0, "k20", 0.1), pull(1, "k50", 0.2), pull(1, "k80", 0.3)]  # seed 1 validates on seed 0's k80
    test = [pull(0, "k80", 0.4), pull(1, "k20", 0.5), pull(2, "k110", 0.6)]
    by_seed = pulling.cross_calibration(validation, test)
    names = {seed: [(p.seed, p.textile) for p in pulls] for seed, pulls in by_seed.items()}
    assert names == {0: [(0, "k20"), (1, "k50"), (1, "k20"), (2, "k110")],
                     1: [(1, "k50"), (1, "k80"), (0, "k80"), (2, "k110")],
                     2: [(0, "k20"), (1, "k50"), (1, "k80"), (0, "k80"), (1, "k20")]}


def test_a_seeds_margin_does_not_move_with_its_own_test_textiles_data():
    validation = [pull(i % 3, f"v{i}", 0.1 * (i + 1)) for i in range(19)]
    test = [pull(s, f"t{s}", 0.2 * (s + 1)) for s in range(3)]
    results = pulling.evaluate_model(pulling.cross_calibration(validation, test), test, LIMITS, [0.05])["3.5 N"]
    changed = [pull(0, "t0", 3.0, scale=2.0), *test[1:]]  # seed 0's test textile, its forecast and force changed
    again = pulling.evaluate_model(pulling.cross_calibration(validation, changed), changed, LIMITS, [0.05])["3.5 N"]
    assert again["alpha0.05"]["margins_n"][0] == results["alpha0.05"]["margins_n"][0]
    # the other seeds calibrate on it (cross-conformal): their margins may move, and here they do
    assert again["alpha0.05"]["margins_n"][1] != results["alpha0.05"]["margins_n"][1]
    assert results["alpha0.05"]["calibration_pulls"] == 19 + 2


def test_a_calibration_textile_keeps_the_pulls_a_test_textile_gets_its_first_trial_as_context():
    named = [pull(0, name, 0.1) for name in ("a / t1 → t2", "a / t1 → t3", "a / t2 → t1", "a / t3 → t1", "b / u1 → u1",
                                              "k20")]
    kept = pulling.first_context(named)
    assert {t: [p.textile for p in pulls] for t, pulls in kept.items()} == {
        "a": ["a / t1 → t2", "a / t1 → t3"], "b": ["b / u1 → u1"], "k20": ["k20"]}


def test_on_simulated_textiles_a_seeds_calibration_textiles_are_its_repetitions_other_test_textiles():
    test = [pull(seed, f"k{seed}{i}", 0.1) for seed in range(4) for i in range(2)]  # 2 folds a repetition, 2 repetitions
    by_seed = pulling.sim_textile_calibration(test, folds=2)
    assert {s: sorted(t) for s, t in by_seed.items()} == {0: ["k10", "k11"], 1: ["k00", "k01"], 2: ["k30", "k31"],
                                                          3: ["k20", "k21"]}
    assert all(len(pulls) == 1 for textiles in by_seed.values() for pulls in textiles.values())


def test_the_textile_plan_runs_at_the_smallest_level_its_textiles_promise_and_counts_textiles():
    # 3 calibration textiles a seed; a pull short by s needs s − 0.5 at 3.5 N, so textile k (its pulls short by
    # 0.5 + 0.1·k and 0.6 + 0.1·k) scores 0.1·k + 0.1: 0.2, 0.3 and 0.4
    textiles = {f"c{k}": [pull(0, f"c{k} / x → y", 0.5 + 0.1 * k), pull(0, f"c{k} / x → z", 0.6 + 0.1 * k)]
                for k in (1, 2, 3)}
    test = [pull(0, "t0 / a", 0.2), pull(0, "t0 / b", 1.0), pull(1, "t1 / a", 0.0)]
    results = pulling.evaluate_model(each_seed(calibration(19)), test, LIMITS, [0.05],
                                     textile_calibration=dict.fromkeys(range(3), textiles))["3.5 N"]
    plan = results[pulling.TEXTILE_MIN]
    assert plan["alpha"] == 0.25 and plan["calibration_textiles"] == 3  # 5 % is out of reach of 3 textiles: 1/4
    largest = max(planning.textile_score([(p.forecast, p.truth) for p in pulls], 3.5) for pulls in textiles.values())
    assert largest == pytest.approx(0.4) and plan["margin_n"] == pytest.approx(0.4) and plan["margin_n"] > largest
    # t0's second pull needs 0.5 (1.0 − 0.5): t0 is one violated textile for its two plans, t1 none
    assert plan["violations"] == 1 and (plan["violated_textiles"], plan["textile_units"]) == (1, 2)
    assert pulling.textile_units(plan["rows"]) == [("t0", True), ("t1", False)]
    assert results["alpha0.05"]["calibration_textiles"] is None and "textile0.05" not in results
    facts = pulling.textile_facts({"3.5 N": results}, [0.05], 0.9)
    assert (facts.key, facts.level, facts.rate.violations, facts.rate.plans, facts.plans.plans) == (
        pulling.TEXTILE_MIN, 0.25, 1, 2, 3)
