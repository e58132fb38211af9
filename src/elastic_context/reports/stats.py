"""Paired comparisons of two models evaluated on the same splits (same seed → same test textiles).

Conventions: p-values come from a paired t-test on log MSE (MSEs are skewed; their logs are closer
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


def paired(a, b) -> dict:
    """MSEs of model a vs model b, pair by pair: wins of a, geometric-mean ratio a/b, and p-values."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    result = {"wins": int(np.sum(a < b)), "pairs": int(a.size), "geo_mean_ratio": float(np.exp(np.mean(np.log(a / b)))),
              "p_value_log_paired_t": float("nan"), "p_value_one_sided_t": float("nan"),
              "p_value_one_sided_wilcoxon": float("nan")}
    if a.size > 1:
        log_a, log_b = np.log(a), np.log(b)
        result["p_value_log_paired_t"] = float(stats.ttest_rel(log_a, log_b).pvalue)
        result["p_value_one_sided_t"] = float(stats.ttest_rel(log_a, log_b, alternative="less").pvalue)
        if np.any(log_a != log_b):
            result["p_value_one_sided_wilcoxon"] = float(stats.wilcoxon(log_a, log_b, alternative="less").pvalue)
    return result


def ratio_of_means(numerator, denominator) -> dict:
    """mean(numerator) / mean(denominator) over paired values, with its bootstrap interval."""
    x, y = np.asarray(numerator, dtype=float), np.asarray(denominator, dtype=float)
    ratio = float(x.mean() / y.mean())
    rng = np.random.default_rng(BOOTSTRAP_SEED)
    draws = rng.integers(0, x.size, size=(BOOTSTRAP_RESAMPLES, x.size))
    resampled = x[draws].mean(axis=1) / y[draws].mean(axis=1)
    low, high = np.percentile(resampled, [2.5, 97.5])
    return {"ratio": ratio, "ci95_low": float(low), "ci95_high": float(high), "pairs": int(x.size)}
