"""A processed real textile and its trials: what the derived dataset (data/real/dataset.h5) holds.

Free of the cleaning rules (data/real.py makes these from raw recordings), so that training and
everything else that reads the dataset depends on its content, not on how it was cleaned.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Trial:
    name: str
    l0_m: float
    n_outliers: int
    curve_strain: np.ndarray  # monotone loading envelope knots [-]
    curve_stress: np.ndarray  # [N/m]
    ec: dict[int, np.ndarray]  # n → (n,) [N/m]
    step_strain: np.ndarray  # (n_steps,) [-]
    step_force: np.ndarray  # (n_steps,) [N]

    @property
    def max_strain(self) -> float:
        return float(self.curve_strain[-1])


@dataclass(frozen=True)
class Textile:
    sample_id: str
    yarn: str
    stitch: str
    direction: str
    width_m: float
    trials: tuple[Trial, ...]
    excluded: tuple[tuple[str, str], ...] = ()  # (trial, reason)
