"""Force-limited pulling: how far a robot may pull a textile, planned on a force forecast, so that the
force stays under a limit F_lim; judged against the true force.

A pull is T actions a_1 < … < a_T (gripper displacements, or strains), with a forecast force f̂_i
and the true force f_i at each.
- `planned_stop`: the largest i such that f̂_1 … f̂_i all stay ≤ F_lim − δ (0: do not pull, when the
  first forecast already exceeds it).
- `best_stop`: the same on the true forces with δ = 0, a_opt: the furthest a pull could go.
- `judge`: a **violation** when a true force at or before the planned stop exceeds F_lim;
  **efficiency** a* / a_opt (1 when both are 0: not pulling was right). A violating plan gets
  efficiency 0: it reached nothing safely.
- The **range guard** (`reach`): the number of leading actions within the model's training range;
  a guarded plan never goes past them, so it stops at the range edge where the forecast would let
  it go further. It only ever stops earlier, so a margin calibrated without it stays valid.
- `calibrated_margin`: δ by split conformal prediction over calibration pulls that no test pull
  touches. A calibration pull's score is the margin it needs: F_lim − max(f̂_1 … f̂_k), k its first
  action whose true force exceeds F_lim (−∞ when none does). For scores s_1 … s_n and a test pull
  exchangeable with them, a margin above the ⌈(n + 1)(1 − α)⌉-th smallest score is violated with
  probability at most α. Where that rank exceeds n, n pulls cannot certify α and δ is infinite
  (the plan never pulls). δ is never below 0: a negative margin would plan past the forecast.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


def planned_stop(forecast, limit: float, margin: float = 0.0, reach: int | None = None) -> int:
    """How many actions the plan takes: the longest prefix of `forecast` that stays ≤ limit − margin,
    and at most `reach` (the range guard; None: no guard)."""
    above = np.flatnonzero(np.asarray(forecast, dtype=float) > limit - margin)
    stop = int(above[0]) if above.size else len(forecast)
    return stop if reach is None else min(stop, reach)


def best_stop(truth, limit: float) -> int:
    """How many actions keep the true force ≤ limit (the plan a perfect forecast would make)."""
    return planned_stop(truth, limit, 0.0)


def margin_score(forecast, truth, limit: float) -> float:
    """The margin a pull needs so that its plan does not violate `limit` (−inf: none needed); a margin
    strictly above it suffices."""
    k = best_stop(truth, limit)  # the index of the first action whose true force exceeds the limit
    if k == len(truth):
        return -math.inf
    return float(limit - np.max(np.asarray(forecast, dtype=float)[:k + 1]))


def calibrated_margin(scores, alpha: float) -> float:
    """Split-conformal δ over calibration scores (module docstring): just above the
    ⌈(n + 1)(1 − α)⌉-th smallest, at least 0; inf where n scores cannot certify α."""
    scores = np.sort(np.asarray(scores, dtype=float))
    rank = math.ceil((scores.size + 1) * (1 - alpha))
    if rank > scores.size:
        return math.inf
    return max(0.0, float(np.nextafter(scores[rank - 1], math.inf)))


@dataclass(frozen=True)
class PullOutcome:
    stop: int          # actions the plan takes
    best: int          # actions the truth allows
    violation: bool
    efficiency: float  # a* / a_opt; 0 for a violation


def judge(forecast, truth, actions, limit: float, margin: float = 0.0, reach: int | None = None) -> PullOutcome:
    """Plan on `forecast` with `margin` (and the range guard `reach`), judge by `truth`; `actions` are
    a_1 … a_T (increasing, > 0)."""
    stop, best = planned_stop(forecast, limit, margin, reach), best_stop(truth, limit)
    violation = stop > best
    reached = float(actions[stop - 1]) if stop else 0.0
    allowed = float(actions[best - 1]) if best else 0.0
    if violation:
        efficiency = 0.0
    elif allowed == 0.0:
        efficiency = 1.0
    else:
        efficiency = reached / allowed
    return PullOutcome(stop, best, violation, efficiency)
