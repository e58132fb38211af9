"""Forecasting samples of the real textiles: splits, (context, target) pairs, features, references.

Protocol (paper §IV-C, adapted to the 16 stitch-by-stitch samples):
- Split by textile (`train_real.splits`):
  - `stitch`: stratified K-fold cross-validation over textiles (`stitch_folds`): each stitch's
    textiles are dealt into the folds, and seed s tests fold s mod K of repetition s // K, so seeds
    0 … K−1 test every textile exactly once (with 4 textiles a stitch and K = 4: one a stitch per
    fold). Holding out both directions of one stitch is a far harder, different question; with
    K = 4 it never happens.
  - `stretch`: the `stretch_test_textiles` textiles whose test trials stretch furthest past their
    last EC point (largest u, below) are held out, so that the forecasts must reach beyond the
    range of every training textile. It does not depend on the seed.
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
- The range variable (`relative_strain`): u = ε/ε_n, the strain relative to the last EC point (for
  every n_EC ≥ 1 that point sits at σ_max, so u does not depend on n_EC), or the strain itself
  with no EC. A test frame lies *within* a model's training range when its u is at most the
  largest u of the model's training samples, and *beyond* it otherwise (`range_scores`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.interpolate import PchipInterpolator

from elastic_context import ec as ec_core
from elastic_context.data.real_records import Textile, Trial
from elastic_context.errors import DataError


@dataclass(frozen=True)
class Samples:
    """Flat arrays of forecasting samples; one row per (pair, step)."""

    features: np.ndarray  # (S, F)
    base_stress: np.ndarray  # (S,) [N/m]: the reference the model corrects (0 for the mlp)
    force: np.ndarray  # (S,) [N]
    width: np.ndarray  # (S,) [m]
    textile: np.ndarray  # (S,) sample ids
    target_trial: np.ndarray  # (S,) trial names
    relative_strain: np.ndarray  # (S,) the range variable u

    def up_to(self, max_relative_strain: float) -> "Samples":
        """The rows whose u is at most `max_relative_strain` (training on truncated curves)."""
        keep = self.relative_strain <= max_relative_strain
        return Samples(*(getattr(self, name)[keep] for name in Samples.__dataclass_fields__))


def split_textiles(textiles: list[Textile], seed: int, folds: int) -> tuple[list[str], list[str]]:
    """(train ids, test ids) of one run of stratified `folds`-fold cross-validation over textiles.

    The seed picks a repetition and a fold in it, as train_sim's seeds do: seed s tests fold
    s mod folds of repetition s // folds, so seeds 0 … folds−1 test every textile exactly once.
    Within a repetition each stitch's textiles are shuffled (seeded by the repetition) and dealt
    to the folds in turn (the turn running on from one stitch to the next), so the folds' sizes
    differ by at most one and each holds about len/folds textiles of every stitch."""
    if len(textiles) < folds:
        raise DataError(f"{len(textiles)} textiles are too few for {folds} cross-validation folds "
                        "(train_real.stitch_folds)")
    repetition, fold = divmod(seed, folds)
    rng = np.random.default_rng([repetition, 2])
    by_stitch: dict[str, list[str]] = {}
    for textile in sorted(textiles, key=lambda t: t.sample_id):
        by_stitch.setdefault(textile.stitch, []).append(textile.sample_id)
    dealt = [sample_id for stitch in sorted(by_stitch) for sample_id in rng.permutation(by_stitch[stitch]).tolist()]
    test = sorted(dealt[fold::folds])
    return sorted(set(dealt) - set(test)), test


def inner_folds(textiles: list[Textile], seed: int, folds: int) -> list[list[str]]:
    """The ids each of `folds` inner folds holds out of `textiles` (a run's training textiles),
    stratified by stitch like the stitch split: each stitch's textiles, shuffled with `seed`, are
    dealt to the folds in turn, so every textile is held out exactly once and the folds' sizes
    differ by at most one."""
    rng = np.random.default_rng(seed)
    by_stitch: dict[str, list[str]] = {}
    for textile in sorted(textiles, key=lambda t: t.sample_id):
        by_stitch.setdefault(textile.stitch, []).append(textile.sample_id)
    held: list[list[str]] = [[] for _ in range(folds)]
    turn = 0
    for stitch in sorted(by_stitch):
        for sample_id in rng.permutation(by_stitch[stitch]).tolist():
            held[turn % folds].append(sample_id)
            turn += 1
    return [sorted(ids) for ids in held]


def stretch(textile: Textile, sigma_max: float) -> float:
    """The largest u of a textile's test frames (its targets' strains over its context's ε(σ_max))."""
    context, targets, _ = test_pairs(textile)
    return max(float(relative_strain(t.step_strain, context, 1, sigma_max).max()) for t in targets)


def stretch_split(textiles: list[Textile], n_test: int, sigma_max: float) -> tuple[list[str], list[str]]:
    """(train ids, test ids): the `n_test` textiles of largest `stretch` are held out."""
    ranked = sorted(textiles, key=lambda t: (-stretch(t, sigma_max), t.sample_id))
    test = [t.sample_id for t in ranked[:n_test]]
    return sorted(t.sample_id for t in textiles if t.sample_id not in test), sorted(test)


def relative_strain(strain: np.ndarray, context: Trial, n_ec: int, sigma_max: float) -> np.ndarray:
    """u = ε/ε_n given the context trial's EC (the strain itself for n_ec = 0)."""
    strain = np.asarray(strain, dtype=float)
    return strain / ec_points(context, n_ec, sigma_max)[0][-1] if n_ec > 0 else strain


def context_features(trial: Trial, n_ec: int) -> np.ndarray:
    return np.log(trial.ec[n_ec]) if n_ec > 0 else np.empty(0)


def ec_points(context: Trial, n_ec: int, sigma_max: float) -> tuple[np.ndarray, np.ndarray]:
    """The EC as curve points, (0, 0) first: strains ε_i = σ_i/e_i [-] and stresses σ_i [N/m]."""
    stresses = ec_core.ec_stresses(n_ec, sigma_max)
    return np.r_[0.0, stresses / context.ec[n_ec]], np.r_[0.0, stresses]


def n_features(model: str, n_ec: int) -> int:
    return 1 + n_ec if model == "mlp" else 1


def model_inputs(model: str, strain: np.ndarray, context: Trial, n_ec: int, sigma_max: float, tail: str = "tangent"
                 ) -> tuple[np.ndarray, np.ndarray]:
    """(features (S, F), base stress (S,) [N/m]) of `model` at these strains, given the context trial;
    `tail` is how ec_curve's base continues past the last EC point (`pchip_reference_stress`)."""
    strain = np.asarray(strain, dtype=float)
    if model == "mlp":
        features = np.column_stack([strain, np.tile(context_features(context, n_ec), (strain.size, 1))])
        return features, np.zeros(strain.size)
    if n_ec == 0:
        return strain[:, None], np.zeros(strain.size)
    return (relative_strain(strain, context, n_ec, sigma_max)[:, None],
            pchip_reference_stress(strain, context, n_ec, sigma_max, tail))


def _pair_rows(textile: Textile, context: Trial, target: Trial, n_ec: int, model: str, sigma_max: float,
               tail: str) -> Samples:
    steps = target.step_strain.size
    features, base = model_inputs(model, target.step_strain, context, n_ec, sigma_max, tail)
    return Samples(
        features=features, base_stress=base, force=target.step_force.copy(), width=np.full(steps, textile.width_m),
        textile=np.full(steps, textile.sample_id, dtype=object), target_trial=np.full(steps, target.name, dtype=object),
        relative_strain=relative_strain(target.step_strain, context, n_ec, sigma_max),
    )


def concat(parts: list[Samples], n_columns: int) -> Samples:
    if not parts:
        return Samples(np.empty((0, n_columns)), np.empty(0), np.empty(0), np.empty(0), np.empty(0, dtype=object),
                       np.empty(0, dtype=object), np.empty(0))
    return Samples(*(np.concatenate([getattr(p, f) for p in parts]) for f in Samples.__dataclass_fields__))


def training_pairs(textiles: list[Textile]):
    """(textile, context trial, target trial) for every ordered pair of a textile's trials (its one
    trial with itself when it has only one)."""
    for textile in textiles:
        trials = textile.trials
        pairs = [(c, t) for c in trials for t in trials if c is not t] or [(trials[0], trials[0])]
        yield from ((textile, c, t) for c, t in pairs)


def training_samples(textiles: list[Textile], n_ec: int, model: str, sigma_max: float, tail: str = "tangent") -> Samples:
    parts = [_pair_rows(textile, c, t, n_ec, model, sigma_max, tail) for textile, c, t in training_pairs(textiles)]
    return concat(parts, n_features(model, n_ec))


def test_pairs(textile: Textile) -> tuple[Trial, list[Trial], bool]:
    """(context trial, target trials, same_trial_context)."""
    context = textile.trials[0]
    targets = list(textile.trials[1:])
    return (context, targets, False) if targets else (context, [context], True)


def calibration_pairs(textile: Textile, contexts: str) -> list[tuple[Trial, Trial]]:
    """A calibration textile's (context, target) trial pairs: every ordered pair of its trials
    (`contexts="every"`), as training pairs them, or its first trial as the context of each other
    (`"first"`), as a test textile is forecast."""
    if contexts == "every":
        return [(context, target) for _, context, target in training_pairs([textile])]
    context, targets, _ = test_pairs(textile)
    return [(context, target) for target in targets]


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


TAILS = ("tangent", "curvature")


def pchip_reference_stress(strain: np.ndarray, context: Trial, n_ec: int, sigma_max: float,
                           tail: str = "tangent") -> np.ndarray:
    """No-learning reference [N/m]: the monotone cubic (PCHIP) through (0, 0) and the EC points.
    Monotone and zero at zero strain, as every loading curve is; with one EC point it is the line
    through it. Past the last point it continues along its end tangent (`tail="tangent"`, the
    reference), or with the stiffening the last three points show (`"curvature"`: the quadratic
    with the end tangent's slope and the curvature κ = 2·(s_n − s_{n−1})/(ε_n − ε_{n−2}) of the
    last two secant slopes s, exact on a quadratic curve; κ < 0 is taken as 0, so the tail never
    softens). With one EC point there is no curvature to read: both tails are the line."""
    if tail not in TAILS:
        raise ValueError(f"tail {tail!r}: allowed {', '.join(TAILS)}")
    xp, fp = ec_points(context, n_ec, sigma_max)
    curve = PchipInterpolator(xp, fp, extrapolate=False)
    end_slope = float(curve.derivative()(xp[-1]))
    bend = 0.0
    if tail == "curvature" and xp.size > 2:
        secants = np.diff(fp[-3:]) / np.diff(xp[-3:])
        bend = max(2.0 * (secants[1] - secants[0]) / (xp[-1] - xp[-3]), 0.0)
    strain = np.asarray(strain, dtype=float)
    inside = curve(np.clip(strain, 0.0, xp[-1]))
    past = strain - xp[-1]
    return np.where(past > 0, fp[-1] + end_slope * past + 0.5 * bend * past**2, inside)


def pchip_reference_force(strain: np.ndarray, context: Trial, width_m: float, n_ec: int, sigma_max: float) -> np.ndarray:
    return width_m * pchip_reference_stress(strain, context, n_ec, sigma_max)


def floor_force(strain: np.ndarray, context: Trial, width_m: float) -> np.ndarray:
    """The floor: predict with the context trial's own full loading curve (extrapolated at the end)."""
    return width_m * extrapolating_interp(strain, context.curve_strain, context.curve_stress)


def frame_errors(textiles: list[Textile], predict, n_ec: int, sigma_max: float
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(sample id, u, squared force error [N²]) of every test frame; predict as in per_textile_mse."""
    ids, u, errors = [], [], []
    for textile in textiles:
        context, targets, _ = test_pairs(textile)
        for target in targets:
            ids += [textile.sample_id] * target.step_strain.size
            u.append(relative_strain(target.step_strain, context, n_ec, sigma_max))
            errors.append((predict(textile, context, target) - target.step_force) ** 2)
    return np.asarray(ids, dtype=object), np.concatenate(u), np.concatenate(errors)


def range_scores(u: np.ndarray, squared_errors: np.ndarray, max_relative_strain: float) -> dict:
    """Force MSE [N²] pooled over the frames within (u ≤ max_relative_strain) and beyond it; None
    where there is no such frame."""
    beyond = u > max_relative_strain
    pooled = lambda mask: float(np.mean(squared_errors[mask])) if mask.any() else None  # noqa: E731
    return {"within_mse": pooled(~beyond), "beyond_mse": pooled(beyond),
            "within_frames": int((~beyond).sum()), "beyond_frames": int(beyond.sum())}


def per_textile_mse(textiles: list[Textile], predict) -> dict[str, float]:
    """MSE [N²] over every target trial and step of each textile; predict(textile, context, target) → force."""
    scores = {}
    for textile in textiles:
        context, targets, _ = test_pairs(textile)
        errors = [np.mean((predict(textile, context, t) - t.step_force) ** 2) for t in targets]
        scores[textile.sample_id] = float(np.mean(errors))
    return scores
