"""The one place verdicts are decided (elastic_context/stats/verdicts.py): fed numbers where the mean and the
test disagree, equivalence inside and outside the margin, and rate bars on exact counts."""

import math

import pytest
from scipy import stats

from elastic_context.stats import verdicts as v


def textiles(values) -> dict[str, float]:
    return {f"t{i:02d}": float(x) for i, x in enumerate(values)}


def test_a_mean_that_favours_one_side_without_a_test_that_does_is_undecided():
    # a's error is lower on average (geometric mean 0.77×), but wins only 5 of 8: p = 0.36
    a = textiles([1.0] * 8)
    b = textiles([2.0, 2.0, 2.0, 0.5, 0.5, 3.0, 0.7, 2.0])
    verdict = v.compare(a, b, alpha=0.05)
    assert verdict.effect < 1 and verdict.kind == v.UNDECIDED
    assert verdict.p == pytest.approx(stats.wilcoxon([math.log(1 / x) for x in b.values()]).pvalue)
    assert verdict.n == 8 and verdict.detail["wins"] == 5
    assert "more test textiles" in verdict.why_undecided()


def test_a_consistent_difference_on_every_textile_is_better_and_its_p_is_the_exact_floor():
    a, b = textiles([1.0] * 7), textiles([2.0, 3.0, 1.5, 4.0, 2.5, 1.2, 5.0])
    verdict = v.compare(a, b, alpha=0.05)
    assert verdict.kind == v.BETTER and verdict.p == pytest.approx(2 / 2 ** 7)  # 0.0156: 7 of 7, exact
    assert v.compare(b, a, alpha=0.05).kind == v.WORSE


def test_few_textiles_under_holm_are_not_tested_and_the_verdict_says_how_many_would_decide():
    # 7 textiles: the smallest p is 2/128 = 0.0156; Holm over 5 n_EC holds the first to 0.01
    pair = (textiles([1.0] * 7), textiles([2.0, 3.0, 1.5, 4.0, 2.5, 1.2, 5.0]))
    family = v.compare_family({n: pair for n in range(1, 6)}, alpha=0.05)
    assert all(verdict.kind == v.UNDECIDED and verdict.too_few and verdict.p is None for verdict in family.values())
    assert family[1].why_undecided() == ("7 textiles: too few to decide (a signed-rank test on 7 cannot go below "
                                         "p = 0.016; 8 could decide it)")
    assert v.smallest_p(4) == 0.125 and v.textiles_needed(0.05) == 6
    # the same textiles alone reach α = 0.05: tested, and decided
    assert v.compare(*pair, alpha=0.05).kind == v.BETTER


def test_holm_steps_down_and_stops_at_the_first_failure():
    assert v.holm_thresholds([0.001, 0.04, 0.02], 0.05) == [0.05 / 3, 0.05 / 1, 0.05 / 2]
    levels = v.holm_thresholds([0.001, 0.3, 0.04], 0.05)
    assert levels[0] == 0.05 / 3 and levels[2] == 0.05 / 2 and levels[1] == 0.0  # 0.04 > 0.025: stop


def test_equivalence_inside_the_margin_and_not_outside_it():
    # ratios within ±5 % of 1 on 16 textiles: no difference, and TOST within 1.25× passes
    ratios = [1.0 + 0.05 * ((-1) ** i) * (i % 3 + 1) / 3 for i in range(16)]
    inside = v.compare(textiles(ratios), textiles([1.0] * 16), alpha=0.05, margin=1.25)
    assert inside.kind == v.EQUIVALENT and inside.p < 0.05
    # the same spread around 1.3×: no equivalence within 1.25× (and a difference: worse)
    outside = v.compare(textiles([1.3 * r for r in ratios]), textiles([1.0] * 16), alpha=0.05, margin=1.25)
    assert outside.kind == v.WORSE
    # ratios spread too widely to show either: undecided, never "alike"
    wide = v.compare(textiles([0.5, 2.0, 0.6, 1.8, 0.7, 1.5, 1.1, 0.9]), textiles([1.0] * 8), alpha=0.05, margin=1.25)
    assert wide.kind == v.UNDECIDED and "nor equivalence within 1.25×" in wide.why_undecided()


def test_no_t_test_decides_on_fewer_textiles_than_a_signed_rank_test_could():
    tight = textiles([1.0, 1.01, 0.99, 1.0])
    assert v.no_worse(tight, textiles([1.0] * 4), 0.05, 1.25).kind == v.UNDECIDED  # a t-test alone: p < 1e-4
    assert v.compare(tight, textiles([1.0] * 4), 0.05, 1.25).kind == v.UNDECIDED
    assert v.compare(textiles([1.0, 1.01, 0.99, 1.0] * 2), textiles([1.0] * 8), 0.05, 1.25).kind == v.EQUIVALENT


def test_no_worse_needs_the_one_sided_test_against_the_margin():
    held = v.no_worse(textiles([1.02, 0.98, 1.05, 0.97, 1.01, 1.03, 0.99, 1.0]), textiles([1.0] * 8), 0.05, 1.25)
    assert held.kind == v.NO_WORSE
    # the same mean with a wide spread: the upper end of the t interval passes 1.25×
    spread = v.no_worse(textiles([0.6, 1.8, 0.9, 1.5, 1.0, 0.7, 1.4, 1.1]), textiles([1.0] * 8), 0.05, 1.25)
    assert spread.kind == v.UNDECIDED and "not shown to be within 1.25× on 8 textiles" in spread.why_undecided()
    worse = v.no_worse(textiles([1.5, 1.6, 1.4, 1.55]), textiles([1.0] * 4), 0.05, 1.25)
    assert worse.kind == v.UNDECIDED and worse.effect > 1.25


def rows(plans_by_textile: dict[str, tuple[int, int]]):
    """(textile, violated) rows from {textile: (violations, plans)}."""
    return [(name, i < bad) for name, (bad, total) in plans_by_textile.items() for i in range(total)]


def test_six_violations_of_one_hundred_are_consistent_with_five_percent():
    verdict = v.violation_rate(rows({f"t{i}": (1 if i < 6 else 0, 5) for i in range(20)}), 0.05, 0.05)
    assert verdict.kind == v.CONSISTENT
    assert verdict.p_binomial == pytest.approx(stats.binom.sf(5, 100, 0.05))  # P(X ≥ 6) ≈ 0.38
    low, high = verdict.clopper_pearson
    assert low < 0.05 < high and (verdict.violations, verdict.plans, verdict.textiles) == (6, 100, 20)


def test_fourteen_violations_of_one_hundred_spread_over_textiles_exceed_five_percent():
    verdict = v.violation_rate(rows({f"t{i}": (1 if i < 14 else 0, 5) for i in range(20)}), 0.05, 0.05)
    assert verdict.kind == v.EXCEEDS and verdict.p_binomial < 0.001 and verdict.cluster_low > 0.05


def test_the_clustered_test_sees_violations_that_one_textile_holds():
    # 4 of the 6 violations on one textile: the textile bootstrap's interval is wider than when spread
    concentrated = v.violation_rate(rows({"t0": (4, 5), "t1": (1, 5), "t2": (1, 5),
                                          **{f"t{i}": (0, 5) for i in range(3, 20)}}), 0.05, 0.05)
    assert concentrated.worst_textile == ("t0", 4) and "4 of the 6 on one textile (t0)" in concentrated.evidence()
    # 12 of 100, 8 of them on one textile: the binomial test alone would say "exceeds"; the textiles do not
    clustered = v.violation_rate(rows({"t0": (8, 10), **{f"t{i}": (1 if i <= 4 else 0, 10) for i in range(1, 10)}}),
                                 0.05, 0.05)
    assert clustered.p_binomial < 0.05 and clustered.cluster_low <= 0.05 and clustered.kind == v.CONSISTENT
    spread = v.violation_rate(rows({f"t{i}": (1 if i < 12 else 0, 5) for i in range(20)}), 0.05, 0.05)
    assert spread.kind == v.EXCEEDS


def test_a_median_efficiency_is_held_to_its_bar_by_an_interval_over_textiles():
    high = v.median_efficiency([(f"t{i // 5}", 0.95 + 0.01 * (i % 3)) for i in range(100)], 0.9)
    assert high.kind == "meets" and high.interval[0] >= 0.9
    low = v.median_efficiency([(f"t{i // 5}", 0.5 + 0.01 * (i % 3)) for i in range(100)], 0.9)
    assert low.kind == "below"
    straddling = v.median_efficiency([(f"t{i // 5}", 0.6 if (i // 5) % 2 else 1.0) for i in range(100)], 0.9)
    assert straddling.kind == v.UNDECIDED


def test_per_textile_averages_the_runs_that_tested_a_textile():
    assert v.per_textile([("a", 1.0), ("b", 4.0), ("a", 3.0)]) == {"a": 2.0, "b": 4.0}
