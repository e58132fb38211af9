"""Paired comparisons of two models evaluated on the same splits (same seed → same test textiles).

Conventions: standard deviations are stats/describe.py's (ddof = 1). p-values come from a paired t-test on log MSE (MSEs are skewed; their logs are closer
to normal), two-sided, and one-sided for "a has the lower error"; the Wilcoxon signed-rank test on
the same log ratios is given as a check that does not assume normality. A ratio of mean errors
carries a 95 % percentile bootstrap interval that resamples the pairs (so both models are always
drawn on the same textiles), 10 000 resamples from a fixed seed.
"""

from __future__ import annotations

import numpy as np
from scipy import stats

BOOTSTRAP_RESAMPLES = 10_000
BOOTSTRAP_SEED = 0


P_VALUES = ("p_value_log_paired_t", "p_value_one_sided_t", "p_value_one_sided_wilcoxon")


def paired(a, b) -> dict:
    """MSEs of model a vs model b, pair by pair: wins of a, geometric-mean ratio a/b, and p-values.

    A p-value that cannot be computed is None (JSON null, never NaN), and `p_value_note` says why."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    result = {"wins": int(np.sum(a < b)), "pairs": int(a.size), "geo_mean_ratio": float(np.exp(np.mean(np.log(a / b)))),
              **dict.fromkeys(P_VALUES)}
    if a.size < 2:
        result["p_value_note"] = f"{a.size} pair(s): a paired test needs at least 2"
        return result
    log_a, log_b = np.log(a), np.log(b)
    if np.all(log_a == log_b):
        result["p_value_note"] = "every pair is equal: no difference to test"
        return result
    result["p_value_log_paired_t"] = float(stats.ttest_rel(log_a, log_b).pvalue)
    result["p_value_one_sided_t"] = float(stats.ttest_rel(log_a, log_b, alternative="less").pvalue)
    result["p_value_one_sided_wilcoxon"] = float(stats.wilcoxon(log_a, log_b, alternative="less").pvalue)
    undefined = [key for key in P_VALUES if not np.isfinite(result[key])]  # e.g. an infinite MSE
    if undefined:
        result.update(dict.fromkeys(undefined))
        result["p_value_note"] = f"{', '.join(undefined)}: undefined for these pairs (a non-finite MSE?)"
    return result


def format_p(value: float | None, digits: int = 3) -> str:
    """A p-value for a table; — where none could be computed (see `p_value_note`)."""
    return "—" if value is None else f"{value:.{digits}g}"


def ratio_of_means(numerator, denominator) -> dict:
    """mean(numerator) / mean(denominator) over paired values, with its bootstrap interval."""
    x, y = np.asarray(numerator, dtype=float), np.asarray(denominator, dtype=float)
    ratio = float(x.mean() / y.mean())
    rng = np.random.default_rng(BOOTSTRAP_SEED)
    draws = rng.integers(0, x.size, size=(BOOTSTRAP_RESAMPLES, x.size))
    resampled = x[draws].mean(axis=1) / y[draws].mean(axis=1)
    low, high = np.percentile(resampled, [2.5, 97.5])
    return {"ratio": ratio, "ci95_low": float(low), "ci95_high": float(high), "pairs": int(x.size)}
