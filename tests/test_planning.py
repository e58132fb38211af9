"""The force-limited pulling planner (planning.py): hand-computed pulls, the conformal margin's
ranks, monotonicity in the limit, and coverage on exchangeable pulls."""

import math

import numpy as np
import pytest

from elastic_context import planning
from elastic_context.errors import ConfigError

ACTIONS = np.array([1.0, 2.0, 3.0, 4.0, 5.0])  # mm
FORECAST = np.array([1.0, 2.0, 3.0, 4.0, 5.0])  # N
TRUTH = np.array([1.0, 2.0, 4.0, 5.0, 6.0])  # N: the forecast falls 1 N short from the third action on


def test_a_hand_made_pull_its_stop_its_best_stop_and_its_violation():
    # limit 3.5 N: the forecast allows 3 actions (3 ≤ 3.5 < 4), the truth 2 (4 > 3.5 at the third)
    assert planning.planned_stop(FORECAST, 3.5) == 3 and planning.best_stop(TRUTH, 3.5) == 2
    assert planning.judge(FORECAST, TRUTH, ACTIONS, 3.5) == planning.PullOutcome(3, 2, True, 0.0)
    # a 1 N margin plans on 2.5 N: 2 actions, exactly a_opt
    assert planning.judge(FORECAST, TRUTH, ACTIONS, 3.5, margin=1.0) == planning.PullOutcome(2, 2, False, 1.0)
    # a 1.6 N margin plans on 1.9 N: 1 action, half of a_opt
    assert planning.judge(FORECAST, TRUTH, ACTIONS, 3.5, margin=1.6) == planning.PullOutcome(1, 2, False, 0.5)
    # the margin this pull needs: 3.5 − max(1, 2, 3) = 0.5; only a margin above it avoids the violation
    assert planning.margin_score(FORECAST, TRUTH, 3.5) == 0.5
    assert planning.judge(FORECAST, TRUTH, ACTIONS, 3.5, margin=0.5).violation
    assert not planning.judge(FORECAST, TRUTH, ACTIONS, 3.5, margin=0.51).violation


def test_edge_pulls_never_exceeding_and_exceeding_at_once():
    assert planning.margin_score(FORECAST, TRUTH, 10.0) == -math.inf  # no margin needed
    assert planning.judge(FORECAST, TRUTH, ACTIONS, 10.0) == planning.PullOutcome(5, 5, False, 1.0)
    # the first true force already exceeds 0.5 N: not pulling is right (efficiency 1), pulling is not
    assert planning.judge(FORECAST + 1, TRUTH, ACTIONS, 0.5) == planning.PullOutcome(0, 0, False, 1.0)
    assert planning.judge(FORECAST * 0, TRUTH, ACTIONS, 0.5).violation


def test_the_calibrated_margin_is_the_conformal_rank_and_infinite_where_n_cannot_certify_alpha():
    scores = np.arange(1, 20) / 10  # 0.1 … 1.9, n = 19
    assert planning.calibrated_margin(scores, 0.05) == pytest.approx(1.9) and planning.calibrated_margin(scores, 0.05) > 1.9
    assert planning.calibrated_margin(scores, 0.10) == pytest.approx(1.8)  # rank ⌈20 · 0.9⌉ = 18
    assert planning.calibrated_margin(scores[::-1], 0.10) == planning.calibrated_margin(scores, 0.10)  # order-free
    assert planning.calibrated_margin(scores[:15], 0.05) == math.inf  # ⌈16 · 0.95⌉ = 16 > 15
    assert planning.calibrated_margin(scores[:15], 0.10) == pytest.approx(1.5)  # ⌈16 · 0.9⌉ = 15: the largest
    assert planning.calibrated_margin([-2.0, -1.0, -math.inf] * 7, 0.05) == 0.0  # never below 0


def test_a_higher_limit_never_gives_an_earlier_stop():
    rng = np.random.default_rng(0)
    for _ in range(200):
        forecast = np.cumsum(rng.normal(0.2, 0.5, size=33))  # not even monotone
        limits = np.sort(rng.uniform(-2, 8, size=12))
        for margin in (0.0, 0.3):
            stops = [planning.planned_stop(forecast, limit, margin) for limit in limits]
            assert stops == sorted(stops)


def test_on_exchangeable_pulls_the_calibrated_plan_violates_at_most_alpha_of_the_time():
    rng = np.random.default_rng(1)
    actions = np.arange(1, 34) / 33
    alpha, n, trials, violations = 0.1, 19, 4000, 0

    def pull():
        truth = 4 * actions ** 2 * rng.uniform(0.8, 1.2)
        return truth * rng.uniform(0.85, 1.15) + rng.normal(0, 0.05, actions.size), truth

    for _ in range(trials):
        margin = planning.calibrated_margin([planning.margin_score(*pull(), 2.0) for _ in range(n)], alpha)
        forecast, truth = pull()
        violations += planning.judge(forecast, truth, actions, 2.0, margin).violation
    # split conformal: P(violation) ≤ α (here at most 0.1, exactly 1 − 18/20 = 0.1 for continuous scores)
    assert violations / trials <= alpha + 3 * math.sqrt(alpha * (1 - alpha) / trials)
    assert violations > 0  # and not trivially: the margin is not simply huge


def test_the_range_guard_never_lets_a_plan_go_further_and_stops_it_at_its_reach():
    forecast, truth, actions = np.zeros(5), np.array([0.0, 1.0, 2.0, 9.0, 9.0]), np.arange(1, 6) / 5.0
    assert planning.planned_stop(forecast, 3.0) == 5 and planning.planned_stop(forecast, 3.0, reach=2) == 2
    assert planning.planned_stop(np.array([0.0, 5.0, 0.0]), 3.0, reach=3) == 1  # the forecast stops it first
    outcome = planning.judge(forecast, truth, actions, 3.0, reach=3)
    assert (outcome.stop, outcome.best, outcome.violation, outcome.efficiency) == (3, 3, False, 1.0)
    assert planning.judge(forecast, truth, actions, 3.0).violation


def test_the_textile_margin_is_the_conformal_rank_over_one_score_a_textile():
    # three calibration textiles, each the largest score of its pulls: 0.5, 1.0 and 2.0 N
    pulls = {"a": [(FORECAST, TRUTH)],  # its one pull needs 3.5 − 3 = 0.5 at 3.5 N
             "b": [(FORECAST - 0.5, TRUTH), (FORECAST, TRUTH - 3.0)],  # 3.5 − 2.5 = 1.0; and none needed (−inf)
             "c": [(FORECAST - 1.5, TRUTH)]}  # 3.5 − 1.5 = 2.0
    scores = [planning.textile_score(p, 3.5) for p in pulls.values()]
    assert scores == [0.5, 1.0, 2.0]
    # α = 0.25: rank ⌈4 · 0.75⌉ = 3, just above the largest; α = 0.5: rank 2, just above 1.0
    assert planning.textile_margin(scores, 0.25) == pytest.approx(2.0) and planning.textile_margin(scores, 0.25) > 2.0
    assert planning.textile_margin(scores[::-1], 0.5) == pytest.approx(1.0)
    # the margin keeps the plans of a textile whose score lies below it under the limit, not those above
    delta = planning.textile_margin(scores, 0.5)
    assert not any(planning.judge(f, t, ACTIONS, 3.5, delta).violation for f, t in (*pulls["a"], pulls["b"][1]))
    assert planning.judge(*pulls["c"][0], ACTIONS, 3.5, delta).violation
    assert planning.smallest_level(3) == 0.25 and planning.textile_margin(scores, planning.smallest_level(3)) > 2.0
    assert planning.textile_score([(FORECAST, TRUTH)], 10.0) == -math.inf


def test_a_level_the_textiles_cannot_promise_is_a_clear_error_not_an_infinite_margin():
    assert planning.textiles_needed(0.05) == 19 and planning.textiles_needed(1 / 13) == 12
    assert planning.smallest_level(12) == pytest.approx(1 / 13) and planning.smallest_level(15) == pytest.approx(0.0625)
    with pytest.raises(ConfigError, match=r"^α = 0\.05: 12 calibration textiles cannot promise it .* they promise 0\.0769 "
                                          r"at best, and 19 textiles would promise 0\.05$"):
        planning.textile_margin(np.arange(12.0), 0.05)
    assert planning.textile_margin(np.arange(12.0), 1 / 13) == pytest.approx(11.0)  # the largest of the 12
    assert planning.textile_margin(np.arange(19.0), 0.05) == pytest.approx(18.0)
