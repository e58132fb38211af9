"""Descriptive statistics every table and metric of the project shares (training and reports alike).

A standard deviation is the sample one (ddof = 1; 0 for a single value). Tests and verdicts live in
stats/verdicts.py; this module is what training may import without depending on the reports' prose.
"""

from __future__ import annotations

import numpy as np


def sample_std(values) -> float:
    """The sample standard deviation (ddof = 1) of `values`; 0.0 for a single value."""
    values = np.asarray(values, dtype=float)
    return float(values.std(ddof=1)) if values.size > 1 else 0.0
