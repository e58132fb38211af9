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
- `textile_margin`: the same quantile over calibration *textiles*, the unit a robot meets. A
  textile's score (`textile_score`) is the largest of its pulls' scores: a margin above it keeps
  every one of its plans under the limit. For m textile scores and a new textile exchangeable with
  them, a margin above the ⌈(m + 1)(1 − α)⌉-th smallest leaves the new textile *violated* (any of its
  plans over the limit) with probability at most α. m textiles promise no level below 1/(m + 1)
  (`smallest_level`); a level they cannot promise is an error that says so, never an infinite margin.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from elastic_context.errors import ConfigError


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
    return _above(scores, rank)


def _above(sorted_scores: np.ndarray, rank: int) -> float:
    return max(0.0, float(np.nextafter(sorted_scores[rank - 1], math.inf)))


def conformal_rank(n: int, alpha: float) -> int:
    """The rank of the split-conformal quantile over n textile scores at level α: ⌈(n + 1)(1 − α)⌉,
    computed so that the level 1/(n + 1) itself lands on n (in floating point it can land above)."""
    return math.ceil(round((n + 1) * (1 - alpha), 9))


def smallest_level(textiles: int) -> float:
    """The smallest violation level m calibration textiles can promise: 1/(m + 1)."""
    return 1.0 / (textiles + 1)


def textiles_needed(alpha: float) -> int:
    """The fewest calibration textiles that can promise level α: the smallest m with
    ⌈(m + 1)(1 − α)⌉ ≤ m."""
    return next(m for m in range(1, 100_000) if conformal_rank(m, alpha) <= m)


def textile_score(pulls, limit: float) -> float:
    """One calibration textile's score at `limit`: the margin every one of its pulls ((forecast,
    truth) pairs) needs, the largest of their scores (−inf: none needs one)."""
    return max((margin_score(forecast, truth, limit) for forecast, truth in pulls), default=-math.inf)


def textile_margin(scores, alpha: float) -> float:
    """δ that keeps a new textile's plans under the limit with probability ≥ 1 − α, from one score per
    calibration textile (module docstring); a ConfigError that names the level, the textiles and
    what they can promise where the level is out of their reach."""
    scores = np.sort(np.asarray(scores, dtype=float))
    m = scores.size
    rank = conformal_rank(m, alpha)
    if rank > m:
        raise ConfigError(f"α = {alpha:.3g}: {m} calibration textiles cannot promise it (a split-conformal bound needs "
                          f"⌈(m + 1)(1 − α)⌉ ≤ m); they promise {smallest_level(m):.3g} at best, and "
                          f"{textiles_needed(alpha)} textiles would promise {alpha:.3g}")
    return _above(scores, rank)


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
