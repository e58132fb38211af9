"""Forecasting samples of the real textiles: splits, (context, target) pairs, features, references.

Protocol (paper §IV-C, adapted to the 16 stitch-by-stitch samples):
- Split by textile, stratified by stitch pattern: per stitch, `test_per_stitch` of its textiles
  are held out (seeded). Holding out both directions of one stitch is a far harder, different
  question; we never do it.
- A textile's EC comes from a *context* trial and the targets are its *other* trials. Test
  textiles use their first usable trial as context; training textiles use every ordered pair
  (context c, target t ≠ c), which teaches the model the trial-to-trial spread. A textile with a
  single usable trial pairs it with itself (marked `same_trial_context`).
- Inputs (`model_inputs`), per model of `train_real.models`:
  - `mlp` (the paper's): [strain, log EC_1..n] (the log keeps the 10× spread of moduli well scaled).
  - `ec_curve`: the EC read as points (ε_i = σ_i/e_i, σ_i) of the curve. Its input is the relative
    strain u = ε/ε_n (ε_n: the strain of the last EC point), and its base is the monotone-cubic
    reference stress through (0, 0) and those points (`pchip_reference_stress`); with no EC,
    u = ε and the base is 0.
  Output: line stress [N/m] at that strain, turned into force by the textile's known width
  (F = w·σ), so the model is size-invariant like the EC itself. Every metric is in N².
- No-learning references: the piecewise-linear and the monotone-cubic (PCHIP) curve through
  (0, 0) and the EC points, each continued linearly past the last point.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.interpolate import PchipInterpolator

from elastic_context import ec as ec_core
from elastic_context.data.real_records import Textile, Trial


@dataclass(frozen=True)
class Samples:
    """Flat arrays of forecasting samples; one row per (pair, step)."""

    features: np.ndarray  # (S, F)
    base_stress: np.ndarray  # (S,) [N/m]: the reference the model corrects (0 for the mlp)
    force: np.ndarray  # (S,) [N]
    width: np.ndarray  # (S,) [m]
    textile: np.ndarray  # (S,) sample ids
    target_trial: np.ndarray  # (S,) trial names


def split_textiles(textiles: list[Textile], seed: int, test_per_stitch: int) -> tuple[list[str], list[str]]:
    """(train ids, test ids): per stitch pattern, `test_per_stitch` textiles drawn with `seed`."""
    rng = np.random.default_rng(seed)
    by_stitch: dict[str, list[str]] = {}
    for textile in sorted(textiles, key=lambda t: t.sample_id):
        by_stitch.setdefault(textile.stitch, []).append(textile.sample_id)
    test: list[str] = []
    for stitch in sorted(by_stitch):
        members = by_stitch[stitch]
        if len(members) <= test_per_stitch:
            continue  # a stitch with too few textiles stays in training only
        test.extend(rng.choice(members, size=test_per_stitch, replace=False).tolist())
    train = [t.sample_id for t in textiles if t.sample_id not in test]
    return sorted(train), sorted(test)


def context_features(trial: Trial, n_ec: int) -> np.ndarray:
    return np.log(trial.ec[n_ec]) if n_ec > 0 else np.empty(0)


def ec_points(context: Trial, n_ec: int, sigma_max: float) -> tuple[np.ndarray, np.ndarray]:
    """The EC as curve points, (0, 0) first: strains ε_i = σ_i/e_i [-] and stresses σ_i [N/m]."""
    stresses = ec_core.ec_stresses(n_ec, sigma_max)
    return np.r_[0.0, stresses / context.ec[n_ec]], np.r_[0.0, stresses]


def n_features(model: str, n_ec: int) -> int:
    return 1 + n_ec if model == "mlp" else 1


def model_inputs(model: str, strain: np.ndarray, context: Trial, n_ec: int, sigma_max: float
                 ) -> tuple[np.ndarray, np.ndarray]:
    """(features (S, F), base stress (S,) [N/m]) of `model` at these strains, given the context trial."""
    strain = np.asarray(strain, dtype=float)
    if model == "mlp":
        features = np.column_stack([strain, np.tile(context_features(context, n_ec), (strain.size, 1))])
        return features, np.zeros(strain.size)
    if n_ec == 0:
        return strain[:, None], np.zeros(strain.size)
    last_strain = ec_points(context, n_ec, sigma_max)[0][-1]
    return (strain / last_strain)[:, None], pchip_reference_stress(strain, context, n_ec, sigma_max)


def _pair_rows(textile: Textile, context: Trial, target: Trial, n_ec: int, model: str, sigma_max: float) -> Samples:
    steps = target.step_strain.size
    features, base = model_inputs(model, target.step_strain, context, n_ec, sigma_max)
    return Samples(
        features=features, base_stress=base, force=target.step_force.copy(), width=np.full(steps, textile.width_m),
        textile=np.full(steps, textile.sample_id, dtype=object), target_trial=np.full(steps, target.name, dtype=object),
    )


def concat(parts: list[Samples], n_columns: int) -> Samples:
    if not parts:
        return Samples(np.empty((0, n_columns)), np.empty(0), np.empty(0), np.empty(0), np.empty(0, dtype=object),
                       np.empty(0, dtype=object))
    return Samples(*(np.concatenate([getattr(p, f) for p in parts]) for f in Samples.__dataclass_fields__))


def training_pairs(textiles: list[Textile]):
    """(textile, context trial, target trial) for every ordered pair of a textile's trials (its one
    trial with itself when it has only one)."""
    for textile in textiles:
        trials = textile.trials
        pairs = [(c, t) for c in trials for t in trials if c is not t] or [(trials[0], trials[0])]
        yield from ((textile, c, t) for c, t in pairs)


def training_samples(textiles: list[Textile], n_ec: int, model: str, sigma_max: float) -> Samples:
    parts = [_pair_rows(textile, c, t, n_ec, model, sigma_max) for textile, c, t in training_pairs(textiles)]
    return concat(parts, n_features(model, n_ec))


def test_pairs(textile: Textile) -> tuple[Trial, list[Trial], bool]:
    """(context trial, target trials, same_trial_context)."""
    context = textile.trials[0]
    targets = list(textile.trials[1:])
    return (context, targets, False) if targets else (context, [context], True)


def extrapolating_interp(x: np.ndarray, xp: np.ndarray, fp: np.ndarray, tail_fraction: float = 0.1) -> np.ndarray:
    """Linear interpolation that continues past xp[-1] with the slope of the curve's last tail."""
    x = np.asarray(x, dtype=float)
    inside = np.interp(x, xp, fp)
    start = int(np.searchsorted(xp, xp[-1] - tail_fraction * (xp[-1] - xp[0])))
    start = min(start, xp.size - 2)
    slope = (fp[-1] - fp[start]) / (xp[-1] - xp[start])
    return np.where(x > xp[-1], fp[-1] + slope * (x - xp[-1]), inside)


def ec_reference_force(strain: np.ndarray, context: Trial, width_m: float, n_ec: int, sigma_max: float) -> np.ndarray:
    """No-learning reference: piecewise-linear σ(ε) through (0, 0) and the EC points, extrapolated."""
    xp, fp = ec_points(context, n_ec, sigma_max)
    return width_m * extrapolating_interp(strain, xp, fp, tail_fraction=1.0 / n_ec)


def pchip_reference_stress(strain: np.ndarray, context: Trial, n_ec: int, sigma_max: float) -> np.ndarray:
    """No-learning reference [N/m]: the monotone cubic (PCHIP) through (0, 0) and the EC points,
    continued past the last point along its end tangent. Monotone and zero at zero strain, as every
    loading curve is; with one EC point it is the line through it."""
    xp, fp = ec_points(context, n_ec, sigma_max)
    curve = PchipInterpolator(xp, fp, extrapolate=False)
    end_slope = float(curve.derivative()(xp[-1]))
    strain = np.asarray(strain, dtype=float)
    inside = curve(np.clip(strain, 0.0, xp[-1]))
    return np.where(strain > xp[-1], fp[-1] + end_slope * (strain - xp[-1]), inside)


def pchip_reference_force(strain: np.ndarray, context: Trial, width_m: float, n_ec: int, sigma_max: float) -> np.ndarray:
    return width_m * pchip_reference_stress(strain, context, n_ec, sigma_max)


def floor_force(strain: np.ndarray, context: Trial, width_m: float) -> np.ndarray:
    """The floor: predict with the context trial's own full loading curve (extrapolated at the end)."""
    return width_m * extrapolating_interp(strain, context.curve_strain, context.curve_stress)


def per_textile_mse(textiles: list[Textile], predict) -> dict[str, float]:
    """MSE [N²] over every target trial and step of each textile; predict(textile, context, target) → force."""
    scores = {}
    for textile in textiles:
        context, targets, _ = test_pairs(textile)
        errors = [np.mean((predict(textile, context, t) - t.step_force) ** 2) for t in targets]
        scores[textile.sample_id] = float(np.mean(errors))
    return scores
