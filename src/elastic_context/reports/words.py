"""One word for one result: the words every report, the results at a glance, README.md and
reports/index.html give a test's outcome, and the rule that sums a claim made at several n_EC into
one word (docs/statistics.md states both for readers).

- A comparison's own word is its test's: *better*, *worse*, *equivalent*, *no worse*, *no difference
  shown* (tested, neither side shown) or *too few textiles* (not tested: the signed-rank floor lies
  above the level).
- A rate against its target: *below*, *consistent with*, *exceeds*; a median efficiency against its
  bar: *reaches*, *straddles*, *falls short of*.
- The paper's claims take one of four words, `REPRODUCED`, `NOT_REPRODUCED`, `CONTRADICTED`, `UNDECIDED`, and a claim
  over several n_EC `PARTLY` where some n_EC confirm it and none opposes it (`claim_summary`).

The verdicts themselves are stats/verdicts.py's; this module only names them, so that a report-only change
reruns only the stages that write reports.
"""

from __future__ import annotations

from elastic_context.stats.verdicts import (BETTER, EQUIVALENT, EXCEEDS, NO_WORSE, UNDECIDED, WORSE, EfficiencyVerdict,
                                      RateVerdict, Verdict, n_ec_list)

LOWER, HIGHER, ALIKE = "lower", "higher", "alike"  # what a claim says of the first's error against the second's
REPRODUCED, NOT_REPRODUCED, CONTRADICTED = "reproduced", "not reproduced", "contradicted"  # and UNDECIDED

NO_DIFFERENCE, NOT_NO_WORSE, TOO_FEW = "no difference shown", "not shown no worse", "too few textiles"
TEST_WORDS = (BETTER, WORSE, EQUIVALENT, NO_WORSE, NO_DIFFERENCE, NOT_NO_WORSE, TOO_FEW)  # the order a family's clauses take
PARTLY = "partly"
CLAIM_WORDS = (REPRODUCED, PARTLY, NOT_REPRODUCED, CONTRADICTED, UNDECIDED)
BELOW, CONSISTENT_WITH, EXCEEDS_WORD = "below", "consistent with", "exceeds"
REACHES, STRADDLES, FALLS_SHORT = "reaches", "straddles", "falls short of"

CONFIRMS, OPPOSES, NOT_A_DIFFERENCE, OPEN, FEW = "confirms", "opposes", "equivalent", "open", "few"

RULE = ("A claim's word, from its test at each n_EC: *reproduced* when every n_EC confirms it; *contradicted* when "
        "any n_EC opposes it; *partly* when some confirm it and none opposes it, the rest named; *not reproduced* "
        "when none confirms or opposes a claim of a difference and every n_EC was tested; *undecided* when none "
        "confirms or opposes it and some n_EC had too few textiles, or a claim of alike shows neither side. For a "
        "claim of a difference, *equivalent* at an n_EC is a no there, not an opposition; for a claim of alike it "
        "confirms.")


def test_word(verdict: Verdict) -> str:
    """A comparison's word, as its test chose it."""
    if verdict.too_few:
        return TOO_FEW
    if verdict.kind == UNDECIDED:
        return NOT_NO_WORSE if verdict.test.startswith("non-inferiority") else NO_DIFFERENCE
    return verdict.kind


def stance(word: str, claim: str) -> str:
    """What a test's word does to a claim that the first's error is LOWER, HIGHER or ALIKE."""
    if word == TOO_FEW:
        return FEW
    if word in (NO_DIFFERENCE, NOT_NO_WORSE):
        return OPEN
    if claim == ALIKE:
        return CONFIRMS if word == EQUIVALENT else OPPOSES if word in (BETTER, WORSE) else OPEN
    confirming, opposing = (BETTER, WORSE) if claim == LOWER else (WORSE, BETTER)
    if word == confirming:
        return CONFIRMS
    if word == opposing:
        return OPPOSES
    return NOT_A_DIFFERENCE if word == EQUIVALENT else OPEN


def span(n_ecs) -> str:
    """n_EC values as a reader scans them: "2–5" for a run of three or more, else "1, 3 and 5"."""
    values = sorted(n_ecs)
    if len(values) > 2 and values == list(range(values[0], values[-1] + 1)):
        return f"{values[0]}–{values[-1]}"
    return n_ec_list(values).removeprefix("n_EC = ")


def clauses(words: dict[int, str], whole: bool = True) -> str:
    """`words` ({n_ec: test word}) grouped by word in TEST_WORDS's order: "better at 1, 2 and 3; no
    difference shown at 4 and 5"; a single word over every n_EC of a `whole` family says so."""
    groups: dict[str, list[int]] = {}
    for n_ec, word in sorted(words.items()):
        groups.setdefault(word, []).append(n_ec)
    if whole and len(groups) == 1 and len(words) > 1:
        word, n_ecs = next(iter(groups.items()))
        return f"{word} at every n_EC ({span(n_ecs)})"
    return "; ".join(f"{word} at {span(groups[word])}" for word in TEST_WORDS if word in groups)


def claim_summary(words: dict[int, str], claim: str) -> tuple[str, str]:
    """(word, what it rests on) for a claim made at every n_EC of `words` ({n_ec: test word}), by RULE."""
    stances = {n: stance(word, claim) for n, word in words.items()}
    of = {kind: [n for n, s in stances.items() if s == kind] for kind in (CONFIRMS, OPPOSES, NOT_A_DIFFERENCE, OPEN, FEW)}
    if of[OPPOSES]:
        return CONTRADICTED, clauses(words)
    if of[CONFIRMS] and len(of[CONFIRMS]) == len(words):
        return REPRODUCED, clauses(words)
    if of[CONFIRMS]:
        return PARTLY, f"at {span(of[CONFIRMS])}; " + clauses({n: words[n] for n in words if stances[n] != CONFIRMS},
                                                              whole=False)
    # no n_EC decided either way: a difference not found, or for a claim of alike neither side shown
    return (UNDECIDED if of[FEW] or claim == ALIKE else NOT_REPRODUCED), clauses(words)


def single_claim_word(word: str, claim: str) -> str:
    """The paper's word for a claim made by one comparison whose test said `word`."""
    return claim_summary({0: word}, claim)[0]


def rate_word(rate: RateVerdict) -> str:
    """A violation rate against its target, as docs/statistics.md's rule decides it."""
    return EXCEEDS_WORD if rate.kind == EXCEEDS else BELOW if rate.below else CONSISTENT_WITH


def rate_reason(rate: RateVerdict) -> str:
    """Why the rate has its word, in three words or fewer."""
    if rate.kind == EXCEEDS:
        return "both tests above"
    if rate.below:
        return "both tests below"
    if rate.p_binomial <= rate.alpha:
        return "clustered on textiles"  # the binomial test alone, plans as trials, would put it above
    return "not shown below"


def efficiency_word(efficiency: EfficiencyVerdict) -> str:
    """A median efficiency against its bar: its interval over textiles reaches it, straddles it or lies under it."""
    return {"meets": REACHES, "below": FALLS_SHORT}.get(efficiency.kind, STRADDLES)


def efficiency_phrase(efficiency: EfficiencyVerdict) -> str:
    return f"{efficiency_word(efficiency)} the {100 * efficiency.bar:.0f} % efficiency bar"


def rate_phrase(rate: RateVerdict) -> str:
    return f"{rate_word(rate)} {100 * rate.target:.3g} %"


def rate_clause(rate: RateVerdict) -> str:
    """The rate's verdict as a sentence's predicate: "is consistent with 5 %", "exceeds 5 %"."""
    clause = rate_phrase(rate) if rate.kind == EXCEEDS else f"is {rate_phrase(rate)}"
    if rate_reason(rate) == "clustered on textiles":
        clause += (" at the textile level, though not plan by plan (the binomial test alone would put it above; its "
                   "violations concentrate on few textiles)")
    return clause

