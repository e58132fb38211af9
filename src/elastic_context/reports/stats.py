"""Paired comparisons of two models evaluated on the same splits (same seed → same test textiles)."""

from __future__ import annotations

import numpy as np
from scipy import stats


def paired(a, b) -> dict:
    """MSEs of model a vs model b, pair by pair: wins of a, geometric-mean ratio a/b, and the
    p-value of a paired t-test on log MSE (MSEs are skewed; their logs are closer to normal)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    p = float(stats.ttest_rel(np.log(a), np.log(b)).pvalue) if a.size > 1 else float("nan")
    return {"wins": int(np.sum(a < b)), "pairs": int(a.size), "geo_mean_ratio": float(np.exp(np.mean(np.log(a / b)))),
            "p_value_log_paired_t": p}
