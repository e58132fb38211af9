"""Verdicts the data can carry: every sentence of the project that draws a conclusion is one of these.

The convention (docs/statistics.md says it once for readers):
- The unit is the distinct test textile. A textile tested by several runs (seeds of another fold
  repetition, or the stretch split's seeds, which only change initial weights) enters once, as the
  mean over those runs; runs, frames and the pulls of one textile are never counted as independent.
- *better* / *worse*: the exact Wilcoxon signed-rank test, two-sided, on the per-textile log ratios
  log(a/b) of two errors (or on plain differences, for efficiencies), zero differences dropped, at
  level α; over a family of m comparisons (one comparison at every n_EC) Holm's step-down correction.
- *equivalent*: where no difference is found, Schuirmann's two one-sided t-tests (TOST) of the
  per-textile log ratios against ±log(margin), the margin a key of params.yaml fixed before the
  numbers were read; equivalent when the larger of the two p-values passes (Holm over the family).
  A t-test, not a signed-rank one: a rank test locates the pseudo-median, so textiles 2× better and
  1.5× worse in equal numbers would pass as "alike"; the mean log ratio and its spread do not.
  *no worse*: the one-sided t-test against +log(margin) alone.
- *undecided*: neither; the verdict says what was measured, on how many textiles, and what could
  decide it (a test on n textiles cannot go below p = 2/2ⁿ). That floor holds for every verdict:
  on fewer textiles than a signed-rank test needs to reach its level, no t-test decides either, so
  a normality assumption never settles what the textiles cannot.
- Rates against a bar: a violation rate *exceeds* α only when the exact one-sided binomial test
  (plans as trials) and a bootstrap that resamples textiles (plans of one textile share it) both put
  it above α; otherwise it is *consistent with* α, shown with its Clopper–Pearson interval. It is
  shown *below* α only when both put it under α (the one-sided binomial test the other way, and the
  bootstrap's upper bound).
- Too few textiles: a family whose textiles cannot reach Holm's first level (the signed-rank floor
  2/2ⁿ above α/m) is not tested at all: its verdicts are undecided, carry no p-value and say so.
- What a verdict is called in the reports, and the words of a claim, are reports/words.py's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy import stats

BETTER, WORSE, EQUIVALENT, NO_WORSE, UNDECIDED = "better", "worse", "equivalent", "no worse", "undecided"
EXCEEDS, CONSISTENT = "exceeds", "consistent"
BOOTSTRAP_SEED = 0


@dataclass(frozen=True)
class Verdict:
    """One conclusion: its kind, the test that chose it, on how many textiles, and its p-value."""

    kind: str
    test: str
    n: int
    p: float | None = None
    threshold: float | None = None  # the level p was held to (Holm's, in a family)
    effect: float | None = None  # geometric-mean ratio a/b (log tests) or mean difference
    detail: dict = field(default_factory=dict)

    @property
    def decided(self) -> bool:
        return self.kind != UNDECIDED

    def evidence(self) -> str:
        """The test, its n and its p, in brackets: what a sentence shows beside its claim."""
        parts = [f"{self.test} on {self.n} textile{'s' * (self.n != 1)}"]
        if self.p is not None:
            parts.append(f"p = {format_p(self.p)}" + (f" against {format_p(self.threshold)}" if self.threshold is not None
                                                       and self.threshold < self.detail.get("alpha", 1) else ""))
        return "(" + ", ".join(parts) + ")"

    @property
    def too_few(self) -> bool:
        """Whether the test was not run: too few textiles to decide anything at its level."""
        return bool(self.detail.get("too_few"))

    def why_undecided(self) -> str:
        """What was measured and what could decide it, for an undecided verdict."""
        floor = smallest_p(self.n)
        if self.too_few or (self.threshold and floor > self.threshold):
            level = self.detail.get("first_level") or self.threshold
            return (f"{self.n} textile{'s' * (self.n != 1)}: too few to decide (a signed-rank test on {self.n} cannot "
                    f"go below p = {format_p(floor)}; {textiles_needed(level)} could decide it)")
        if self.threshold == 0:
            return f"not tested on {self.n} textiles: Holm's step-down stopped at a smaller p of its family"
        if self.test.startswith("non-inferiority"):
            return (f"not shown to be within {self.detail['margin']:g}× on {self.n} textiles: more test textiles "
                    "would decide it")
        margin = self.detail.get("margin")
        equivalence = f", nor equivalence within {margin:g}×" if margin else ""
        return (f"no difference shown{equivalence} on {self.n} textiles: more test textiles (a new fold repetition "
                "tests the same ones) would decide it")


def format_p(value: float | None, digits: int = 2) -> str:
    return "—" if value is None else f"{value:.{digits}g}"


def smallest_p(n: int) -> float:
    """The smallest two-sided p an exact signed-rank test reaches on n nonzero differences."""
    return 1.0 if n == 0 else min(1.0, 2.0 / 2 ** n)


def decidable(n: int, level: float) -> bool:
    """Whether n textiles can decide anything at `level`: the signed-rank floor 2/2ⁿ reaches it."""
    return smallest_p(n) <= level


def textiles_needed(threshold: float) -> int:
    """The fewest textiles on which a two-sided signed-rank test can reach `threshold`."""
    return next(n for n in range(1, 64) if smallest_p(n) <= threshold)


def holm_thresholds(p_values: list[float | None], alpha: float) -> list[float]:
    """Holm's step-down levels: the i-th smallest p is held to α/(m − i) while every smaller one
    passed, and to 0 (nothing passes) after the first that failed; None counts as 1."""
    m = len(p_values)
    order = sorted(range(m), key=lambda i: 1.0 if p_values[i] is None else p_values[i])
    levels, stopped = [0.0] * m, False
    for rank, index in enumerate(order):
        level = alpha / (m - rank)
        levels[index] = 0.0 if stopped else level
        if p_values[index] is None or p_values[index] > level:
            stopped = True
    return levels


def per_textile(records) -> dict[str, float]:
    """{textile: mean value} from (textile, value) records, one per run that tested it."""
    grouped: dict[str, list[float]] = {}
    for textile, value in records:
        grouped.setdefault(str(textile), []).append(float(value))
    return {textile: float(np.mean(values)) for textile, values in sorted(grouped.items())}


def _differences(a: dict[str, float], b: dict[str, float], log: bool) -> np.ndarray:
    shared = sorted(set(a) & set(b))
    x, y = np.array([a[t] for t in shared], dtype=float), np.array([b[t] for t in shared], dtype=float)
    return np.log(x / y) if log else x - y


def _signed_rank(d: np.ndarray, alternative: str) -> float | None:
    d = d[d != 0]
    if d.size == 0:
        return None
    return float(stats.wilcoxon(d, alternative=alternative).pvalue)


def compare_family(pairs: dict, alpha: float, margin: float | None = None, log: bool = True) -> dict:
    """{key: Verdict} of a against b for every key of `pairs` ({key: (a per textile, b per textile)}),
    one family under Holm: better/worse by the two-sided signed-rank test; where that finds no
    difference and a margin (a ratio > 1) is given, equivalent by TOST; else undecided."""
    differences = {key: _differences(a, b, log) for key, (a, b) in pairs.items()}
    test = "signed-rank, two-sided" + (f", Holm over {len(pairs)}" if len(pairs) > 1 else "")
    first_level = alpha / max(len(pairs), 1)  # Holm's first step: nothing passes where the floor is above it
    too_few = {key: not decidable(int(d.size), first_level) for key, d in differences.items()}
    p_diff = {key: None if too_few[key] else _signed_rank(d, "two-sided") for key, d in differences.items()}
    levels = dict(zip(p_diff, holm_thresholds(list(p_diff.values()), alpha)))
    verdicts = {}
    for key, d in differences.items():
        effect = (float(np.exp(d.mean())) if log else float(d.mean())) if d.size else None
        p = p_diff[key]
        wins = int(np.sum(d < 0)) if log else int(np.sum(d > 0))  # the first's: lower error, or more efficiency
        detail = {"alpha": alpha, "margin": margin, "nonzero": int(np.sum(d != 0)), "wins": wins,
                  "first_level": first_level, "too_few": too_few[key]}
        if too_few[key]:
            verdicts[key] = Verdict(UNDECIDED, test, int(d.size), None, None, effect, detail)
        elif p is not None and p <= levels[key]:
            kind = BETTER if d.mean() < 0 else WORSE
            if not log:  # differences of a quantity where more is better (efficiency)
                kind = BETTER if d.mean() > 0 else WORSE
            verdicts[key] = Verdict(kind, test, int(d.size), p, levels[key], effect, detail)
        else:
            verdicts[key] = Verdict(UNDECIDED, test, int(d.size), p, levels[key], effect, detail)
    if margin is None or not log:
        return verdicts
    undecided = [key for key, v in verdicts.items() if not v.decided and not v.too_few]
    p_tost = {key: tost_p(differences[key], margin) for key in undecided}
    tost_levels = dict(zip(p_tost, holm_thresholds(list(p_tost.values()), alpha)))
    for key, p in p_tost.items():
        if p is not None and p <= tost_levels[key] and decidable(verdicts[key].n, tost_levels[key]):
            old = verdicts[key]
            verdicts[key] = Verdict(EQUIVALENT, f"TOST within {margin:g}×"
                                    + (f", Holm over {len(p_tost)}" if len(p_tost) > 1 else ""),
                                    old.n, p, tost_levels[key], old.effect, {**old.detail, "p_difference": old.p})
    return verdicts


def compare(a: dict[str, float], b: dict[str, float], alpha: float, margin: float | None = None,
            log: bool = True) -> Verdict:
    """One comparison of a against b (a family of one)."""
    return compare_family({"_": (a, b)}, alpha, margin, log)["_"]


def tost_p(log_ratios: np.ndarray, margin: float) -> float | None:
    """The TOST p-value that the mean log ratio lies within ±log(margin): the larger of two one-sided
    t-test p-values; None with fewer than 2 textiles or no spread to test against."""
    if log_ratios.size < 2 or np.ptp(log_ratios) == 0:
        return None
    bound = math.log(margin)
    lower = stats.ttest_1samp(log_ratios, -bound, alternative="greater").pvalue
    upper = stats.ttest_1samp(log_ratios, bound, alternative="less").pvalue
    return float(max(lower, upper))


def no_worse(a: dict[str, float], b: dict[str, float], alpha: float, margin: float) -> Verdict:
    """Non-inferiority of a's error against b's: the one-sided t-test that the mean per-textile log
    ratio log(a/b) lies below log(margin); undecided otherwise."""
    d = _differences(a, b, True)
    too_few = not decidable(int(d.size), alpha)
    p = (float(stats.ttest_1samp(d, math.log(margin), alternative="less").pvalue)
         if d.size > 1 and np.ptp(d) > 0 and not too_few else None)
    effect = float(np.exp(d.mean())) if d.size else None
    kind = NO_WORSE if p is not None and p <= alpha else UNDECIDED
    return Verdict(kind, f"non-inferiority t-test within {margin:g}×", int(d.size), p, None if too_few else alpha,
                   effect, {"alpha": alpha, "margin": margin, "first_level": alpha, "too_few": too_few})


@dataclass(frozen=True)
class RateVerdict:
    """A violation rate held to its target α: counts, intervals and which side of α it lies on."""

    kind: str  # EXCEEDS or CONSISTENT
    target: float
    violations: int
    plans: int
    textiles: int
    p_binomial: float
    clopper_pearson: tuple[float, float]
    cluster_low: float | None  # the textile bootstrap's one-sided lower bound (level 1 − alpha)
    worst_textile: tuple[str, int] | None  # the textile with the most violations, and how many
    alpha: float  # the level both tests are held to
    p_below: float  # the exact one-sided binomial p that the rate is below the target
    cluster_high: float | None  # the textile bootstrap's one-sided upper bound (level 1 − alpha)

    @property
    def below(self) -> bool:
        """Shown below the target: the binomial test and the textile bootstrap both put it under."""
        return self.p_below <= self.alpha and (self.cluster_high is None or self.cluster_high < self.target)

    def evidence(self) -> str:
        low, high = self.clopper_pearson
        text = (f"{self.violations} of {self.plans} plans on {self.textiles} textiles, Clopper–Pearson 95 % "
                f"{100 * low:.1f}–{100 * high:.1f} %, exact binomial p = {format_p(self.p_binomial)} for > "
                f"{100 * self.target:g} %")
        if self.worst_textile and self.violations > 1:
            text += f"; {self.worst_textile[1]} of the {self.violations} on one textile ({self.worst_textile[0]})"
        return "(" + text + ")"


def _cluster_bootstrap(statistic, clusters: list, resamples: int, confidence: float, alternative: str):
    """scipy's percentile bootstrap over the clusters (textiles): each resample draws whole textiles."""
    return _textile_bootstrap(lambda idx: statistic([clusters[i] for i in idx]), len(clusters), resamples, confidence,
                              alternative, vectorized=False)


def _textile_bootstrap(of_indices, count: int, resamples: int, confidence: float, alternative: str,
                       vectorized: bool = True):
    """The same bootstrap with the statistic given on the drawn textiles' indices: `vectorized`, of a
    stack of resamples at once (indices on the last axis), rather than one Python call per resample.
    The draws are the same either way (one array of indices from the seeded generator)."""
    statistic = (lambda idx, axis=-1: of_indices(np.moveaxis(idx, axis, -1))) if vectorized else of_indices
    result = stats.bootstrap((np.arange(count),), statistic, vectorized=vectorized, n_resamples=resamples,
                             confidence_level=confidence, method="percentile", alternative=alternative,
                             rng=np.random.default_rng(BOOTSTRAP_SEED))
    return result.confidence_interval


def violation_rate(rows, target: float, alpha: float, resamples: int = 2000) -> RateVerdict:
    """`rows`: (textile, violated) per plan. Exceeds `target` only when the exact one-sided binomial
    test and the textile bootstrap's lower bound both put the rate above it."""
    by_textile: dict[str, list[bool]] = {}
    for textile, violated in rows:
        by_textile.setdefault(str(textile), []).append(bool(violated))
    plans = sum(len(v) for v in by_textile.values())
    violations = sum(sum(v) for v in by_textile.values())
    binomial = stats.binomtest(violations, plans, target, alternative="greater")
    p_below = float(stats.binomtest(violations, plans, target, alternative="less").pvalue)
    interval = stats.binomtest(violations, plans, target).proportion_ci(confidence_level=0.95, method="exact")
    cluster_low = cluster_high = None
    if len(by_textile) > 1 and 0 < violations < plans:
        # the pooled rate of the drawn textiles: their violations over their plans (whole numbers, so exact)
        violated = np.array([sum(v) for v in by_textile.values()], dtype=float)
        planned = np.array([len(v) for v in by_textile.values()], dtype=float)
        pooled = lambda idx: violated[idx].sum(axis=-1) / planned[idx].sum(axis=-1)  # noqa: E731
        cluster_low = float(_textile_bootstrap(pooled, len(by_textile), resamples, 1 - alpha, "greater").low)
        cluster_high = float(_textile_bootstrap(pooled, len(by_textile), resamples, 1 - alpha, "less").high)
    exceeds = binomial.pvalue <= alpha and (cluster_low is None or cluster_low > target)
    worst = max(by_textile.items(), key=lambda item: sum(item[1]), default=None)
    return RateVerdict(EXCEEDS if exceeds else CONSISTENT, target, violations, plans, len(by_textile),
                       float(binomial.pvalue), (float(interval.low), float(interval.high)), cluster_low,
                       None if worst is None else (worst[0], int(sum(worst[1]))), alpha, p_below, cluster_high)


@dataclass(frozen=True)
class EfficiencyVerdict:
    """A median efficiency against its bar, with a 95 % interval that resamples textiles."""

    kind: str  # "meets", "below" or UNDECIDED
    bar: float
    median: float
    interval: tuple[float, float]
    textiles: int

    def evidence(self) -> str:
        low, high = self.interval
        return (f"(median {100 * self.median:.0f} %, 95 % interval {100 * low:.0f}–{100 * high:.0f} % "
                f"resampling {self.textiles} textiles)")


def median_efficiency(rows, bar: float, resamples: int = 2000) -> EfficiencyVerdict:
    """`rows`: (textile, efficiency) per plan: meets the bar when the interval's lower end reaches it,
    below when its upper end is under it, undecided when the interval straddles it."""
    by_textile: dict[str, list[float]] = {}
    for textile, value in rows:
        by_textile.setdefault(str(textile), []).append(float(value))
    clusters = [np.asarray(v) for v in by_textile.values()]
    median = float(np.median(np.concatenate(clusters)))
    if len(clusters) > 1 and np.ptp(np.concatenate(clusters)) > 0:
        if len({c.size for c in clusters}) == 1:  # as many plans per textile: the drawn plans, a row per resample
            table = np.stack(clusters)
            ci = _textile_bootstrap(lambda idx: np.median(table[idx].reshape(*idx.shape[:-1], -1), axis=-1),
                                    len(clusters), resamples, 0.95, "two-sided")
        else:
            ci = _cluster_bootstrap(lambda chosen: float(np.median(np.concatenate(chosen))), clusters, resamples,
                                    0.95, "two-sided")
        low, high = float(ci.low), float(ci.high)
    else:
        low = high = median
    kind = "meets" if low >= bar else "below" if high < bar else UNDECIDED
    return EfficiencyVerdict(kind, bar, median, (low, high), len(clusters))


def n_ec_list(values) -> str:
    values = list(values)
    return "n_EC = " + (", ".join(map(str, values[:-1])) + " and " if len(values) > 1 else "") + str(values[-1])


def geometric_ratio_interval(a: dict[str, float], b: dict[str, float], confidence: float = 0.95,
                             resamples: int = 2000) -> tuple[float, float, float]:
    """The geometric-mean ratio a/b over the textiles both have, and its percentile-bootstrap interval
    resampling textiles."""
    d = _differences(a, b, True)
    effect = float(np.exp(d.mean()))
    if d.size < 2 or np.ptp(d) == 0:
        return effect, effect, effect
    ci = _cluster_bootstrap(lambda chosen: float(np.mean(chosen)), list(d), resamples, confidence, "two-sided")
    return effect, float(np.exp(ci.low)), float(np.exp(ci.high))


def as_json(value):
    """`value` with every verdict as a plain mapping (kind, test, n, p, …) and every key a string: for
    the reports' detail JSON."""
    if isinstance(value, (Verdict, RateVerdict, EfficiencyVerdict)):
        return {"kind": value.kind, **{k: as_json(v) for k, v in vars(value).items() if k != "kind"}}
    if isinstance(value, dict):
        return {str(key): as_json(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [as_json(item) for item in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def unpaired(x, y, alpha: float) -> Verdict:
    """Two independent groups of textiles (e.g. the extremes of k against the middle): the exact
    Mann–Whitney U test, two-sided; *worse* when x's values are the larger, *better* when smaller."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    n = int(x.size + y.size)
    if x.size == 0 or y.size == 0:
        return Verdict(UNDECIDED, "Mann–Whitney U, two-sided", n, None, alpha, None, {"alpha": alpha})
    p = float(stats.mannwhitneyu(x, y, alternative="two-sided").pvalue)
    effect = float(np.mean(x) / np.mean(y))
    kind = UNDECIDED if p > alpha else WORSE if np.median(x) > np.median(y) else BETTER
    return Verdict(kind, f"Mann–Whitney U, two-sided, {x.size} vs {y.size}", n, p, alpha, effect, {"alpha": alpha})


def mean_interval(by_textile: dict[str, float], confidence: float = 0.95, resamples: int = 2000
                  ) -> tuple[float, float, float]:
    """(mean over textiles, and its percentile-bootstrap interval resampling textiles) of one value
    per textile; the interval is the mean itself where fewer than two textiles differ."""
    values = np.asarray(list(by_textile.values()), dtype=float)
    mean = float(values.mean())
    if values.size < 2 or np.ptp(values) == 0:
        return mean, mean, mean
    ci = _cluster_bootstrap(lambda chosen: float(np.mean(chosen)), list(values), resamples, confidence, "two-sided")
    return mean, float(ci.low), float(ci.high)
