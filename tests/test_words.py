"""The words every report and the results at a glance give a result (reports/words.py): a test's own
word, the paper's word for a claim, the rule that sums a claim over several n_EC, and the words of a
rate and an efficiency against their bars. Fed verdicts of hand-made textiles and hand-written families."""

import pytest

from elastic_context.stats import verdicts as v
from elastic_context.reports import words as w

SHIFTS = [0.55, 0.6, 0.5, 0.7, 0.45, 0.65, 0.52, 0.58, 0.62, 0.48, 0.57, 0.66, 0.53, 0.61, 0.59, 0.5]
NO_DIFF, FEW = w.NO_DIFFERENCE, w.TOO_FEW


def textiles(values) -> dict[str, float]:
    return {f"t{i:02d}": float(x) for i, x in enumerate(values)}


def rows(plans_by_textile: dict[str, tuple[int, int]]):
    return [(name, i < bad) for name, (bad, total) in plans_by_textile.items() for i in range(total)]


def test_each_verdict_is_called_by_its_tests_word():
    better = v.compare(textiles(SHIFTS), textiles([1.0] * 16), 0.05, 1.25)
    none = v.compare(textiles([2.0, 0.5] * 8), textiles([1.0] * 16), 0.05, 1.25)  # 2× and ½×: neither side
    alike = v.compare(textiles([1.0 + 0.01 * (-1) ** i for i in range(16)]), textiles([1.0] * 16), 0.05, 1.25)
    two = v.compare(textiles([0.5, 0.6]), textiles([1.0, 1.0]), 0.05, 1.25)
    assert [w.test_word(x) for x in (better, none, alike, two)] == [w.BETTER, NO_DIFF, w.EQUIVALENT, FEW]
    assert two.too_few and two.p is None
    assert w.test_word(v.no_worse(textiles([1.0, 2.0] * 8), textiles([1.0] * 16), 0.05, 1.25)) == w.NOT_NO_WORSE


@pytest.mark.parametrize("word, claim, expected", [
    (w.BETTER, w.LOWER, w.REPRODUCED), (w.WORSE, w.HIGHER, w.REPRODUCED), (NO_DIFF, w.LOWER, w.NOT_REPRODUCED),
    (w.EQUIVALENT, w.LOWER, w.NOT_REPRODUCED), (w.WORSE, w.LOWER, w.CONTRADICTED), (FEW, w.LOWER, w.UNDECIDED),
    (w.EQUIVALENT, w.ALIKE, w.REPRODUCED), (w.BETTER, w.ALIKE, w.CONTRADICTED), (NO_DIFF, w.ALIKE, w.UNDECIDED),
])
def test_one_comparison_gives_a_claim_the_papers_word(word, claim, expected):
    assert w.single_claim_word(word, claim) == expected


# The four families of the rule: every n_EC confirms; some confirm and none opposes; one opposes; too few.
ALL_CONFIRM = {2: w.BETTER, 3: w.BETTER, 4: w.BETTER, 5: w.BETTER}
MIXED = {2: w.BETTER, 3: w.BETTER, 4: NO_DIFF, 5: NO_DIFF}
OPPOSED = {2: w.BETTER, 3: w.WORSE, 4: NO_DIFF, 5: NO_DIFF}
TOO_FEW = {2: FEW, 3: FEW, 4: FEW, 5: FEW}


def test_a_family_confirmed_at_every_n_ec_is_reproduced():
    assert w.claim_summary(ALL_CONFIRM, w.LOWER) == (w.REPRODUCED, "better at every n_EC (2–5)")


def test_a_family_confirmed_at_some_n_ec_and_opposed_at_none_reads_partly_never_a_bare_negative():
    assert w.claim_summary(MIXED, w.LOWER) == (w.PARTLY, "at 2 and 3; no difference shown at 4 and 5")
    # equivalence is a no at its n_EC for a claim of a difference, not an opposition
    assert w.claim_summary({**MIXED, 5: w.EQUIVALENT}, w.LOWER) == (
        w.PARTLY, "at 2 and 3; equivalent at 5; no difference shown at 4")


def test_a_family_opposed_at_any_n_ec_is_contradicted():
    assert w.claim_summary(OPPOSED, w.LOWER) == (w.CONTRADICTED, "better at 2; worse at 3; no difference shown at 4 and 5")


def test_a_family_with_too_few_textiles_is_undecided_and_one_with_no_difference_anywhere_not_reproduced():
    assert w.claim_summary(TOO_FEW, w.LOWER) == (w.UNDECIDED, "too few textiles at every n_EC (2–5)")
    assert w.claim_summary({2: NO_DIFF, 3: NO_DIFF}, w.LOWER) == (w.NOT_REPRODUCED, "no difference shown at every n_EC (2 and 3)")
    assert w.claim_summary({1: w.EQUIVALENT, 2: w.EQUIVALENT}, w.ALIKE)[0] == w.REPRODUCED
    assert w.claim_summary({1: NO_DIFF, 2: w.EQUIVALENT}, w.ALIKE)[0] == w.PARTLY


def test_the_clauses_group_a_familys_n_ec_under_their_words_in_one_order():
    assert w.clauses({0: NO_DIFF, 1: w.WORSE, 2: w.WORSE, 3: w.WORSE}) == "worse at 1–3; no difference shown at 0"
    assert w.clauses({1: w.BETTER}) == "better at 1"
    assert w.span([1, 3, 5]) == "1, 3 and 5" and w.span([0, 1, 2, 3]) == "0–3" and w.span([4, 5]) == "4 and 5"


def test_a_rate_is_below_consistent_with_or_exceeds_its_target_with_its_reason():
    below = v.violation_rate(rows({f"t{i}": (0, 10) for i in range(20)}), 0.05, 0.05)
    consistent = v.violation_rate(rows({f"t{i}": (1 if i < 6 else 0, 5) for i in range(20)}), 0.05, 0.05)
    exceeds = v.violation_rate(rows({f"t{i}": (1 if i < 14 else 0, 5) for i in range(20)}), 0.05, 0.05)
    clustered = v.violation_rate(rows({"t0": (8, 10), **{f"t{i}": (1 if i <= 4 else 0, 10) for i in range(1, 10)}}),
                                 0.05, 0.05)
    assert [w.rate_phrase(r) for r in (below, consistent, exceeds, clustered)] == [
        "below 5 %", "consistent with 5 %", "exceeds 5 %", "consistent with 5 %"]
    assert [w.rate_reason(r) for r in (below, consistent, exceeds, clustered)] == [
        "both tests below", "not shown below", "both tests above", "clustered on textiles"]
    assert all(len(w.rate_reason(r).split()) <= 3 for r in (below, consistent, exceeds, clustered))
    assert w.rate_clause(consistent) == "is consistent with 5 %" and w.rate_clause(exceeds) == "exceeds 5 %"
    assert w.rate_clause(clustered).startswith("is consistent with 5 % at the textile level, though not plan by plan")


def test_an_efficiency_interval_reaches_straddles_or_falls_short_of_its_bar():
    high = v.median_efficiency([(f"t{i // 5}", 0.95 + 0.01 * (i % 3)) for i in range(100)], 0.9)
    low = v.median_efficiency([(f"t{i // 5}", 0.5 + 0.01 * (i % 3)) for i in range(100)], 0.9)
    straddling = v.median_efficiency([(f"t{i // 5}", 0.6 if (i // 5) % 2 else 1.0) for i in range(100)], 0.9)
    assert [w.efficiency_word(e) for e in (high, straddling, low)] == [w.REACHES, w.STRADDLES, w.FALLS_SHORT]
    assert w.efficiency_phrase(straddling) == "straddles the 90 % efficiency bar"
