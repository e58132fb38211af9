"""The Elastic Context (paper §III-A): secant moduli of a stress–strain curve.

EC = [e_1, ..., e_n] with e_i = σ_i / ε_i, evaluated at the n equidistant stresses
σ_i = i · σ_max / n (i = 1..n). Stress and strain are size-normalised, so the EC of one
material is the same whatever the size of the sample it was measured on, as long as σ_max
is fixed.

Only numpy and scipy are used here, so the module can be reused outside the pipeline.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import isotonic_regression
from scipy.signal import savgol_filter

__all__ = ["stress_strain", "elastic_context", "loading_envelope", "smooth", "ec_stresses"]


def _as_finite_1d(name: str, values) -> np.ndarray:
    array = np.asarray(values, dtype=float)
    if array.ndim != 1:
        raise ValueError(f"{name} must be one-dimensional, got shape {array.shape}")
    if not np.all(np.isfinite(array)):
        bad = int(np.count_nonzero(~np.isfinite(array)))
        raise ValueError(f"{name} contains {bad} NaN or infinite value(s)")
    return array


def _check_pair(strain_name: str, strain, stress_name: str, stress) -> tuple[np.ndarray, np.ndarray]:
    x = _as_finite_1d(strain_name, strain)
    y = _as_finite_1d(stress_name, stress)
    if x.shape != y.shape:
        raise ValueError(f"length mismatch: {strain_name} has {x.size} points, {stress_name} has {y.size}")
    if x.size < 3:
        raise ValueError(f"a stress–strain curve needs at least 3 points, got {x.size}")
    return x, y


def stress_strain(force, extension, l0: float, area: float) -> tuple[np.ndarray, np.ndarray]:
    """Convert a force [N] vs extension [m] recording to (strain [-], stress [Pa]).

    strain = Δl / l0, stress = F / A. `area` may be a line width [m] instead of a cross-section
    [m²]; the stress then comes out in N/m (the textile-engineering line stress).
    """
    extension, force = _check_pair("extension", extension, "force", force)
    if not np.isfinite(l0) or l0 <= 0:
        raise ValueError(f"l0 must be a positive length, got {l0}")
    if not np.isfinite(area) or area <= 0:
        raise ValueError(f"area must be positive, got {area}")
    return extension / l0, force / area


def loading_envelope(strain, stress) -> tuple[np.ndarray, np.ndarray]:
    """The monotone loading branch of a recording, as strictly increasing (strain, stress) knots.

    The loading branch is the recording up to its peak stress. Noise and relaxation in holds make
    it non-monotone, so stress is fitted by an increasing isotonic regression over strain (least
    squares, pool-adjacent-violators). Each pooled block becomes one knot at its mean strain, which
    makes the knots strictly increasing in stress and the curve invertible by interpolation. On a
    clean monotone curve every point is its own block and the envelope is the data itself.
    """
    strain, stress = _check_pair("strain", strain, "stress", stress)
    peak = int(np.argmax(stress))
    strain, stress = strain[: peak + 1], stress[: peak + 1]
    if strain.size < 3:
        raise ValueError(f"the loading branch (up to the peak stress) has only {strain.size} point(s); need at least 3")
    order = np.argsort(strain, kind="stable")
    strain, stress = strain[order], stress[order]
    fitted = isotonic_regression(stress, increasing=True).x
    # Block boundaries: where the fitted value changes.
    starts = np.flatnonzero(np.r_[True, np.diff(fitted) > 0])
    block_strain = np.add.reduceat(strain, starts) / np.diff(np.r_[starts, strain.size])
    block_stress = fitted[starts]
    return block_strain, block_stress


def ec_stresses(n_ec: int, sigma_max: float) -> np.ndarray:
    """The stresses σ_i = i·σ_max/n, i = 1..n, at which the EC is evaluated."""
    n_ec = _check_n_ec(n_ec)
    return sigma_max * np.arange(1, n_ec + 1) / n_ec if n_ec else np.empty(0)


def _check_n_ec(n_ec) -> int:
    if isinstance(n_ec, bool) or not isinstance(n_ec, (int, np.integer)):
        raise ValueError(f"n_ec must be an integer, got {n_ec!r}")
    if n_ec < 0:
        raise ValueError(f"n_ec must be >= 0, got {n_ec}")
    return int(n_ec)


def elastic_context(strain, stress, n_ec: int, sigma_max: float) -> np.ndarray:
    """EC vector of shape (n_ec,): secant moduli σ_i/ε(σ_i), in the unit of `stress`.

    ε(σ_i) is read off the monotone loading envelope by linear interpolation. `n_ec = 0` returns
    an empty vector (the "no context" input).
    """
    n_ec = _check_n_ec(n_ec)
    strain, stress = _check_pair("strain", strain, "stress", stress)
    if not np.isfinite(sigma_max) or sigma_max <= 0:
        raise ValueError(f"sigma_max must be positive, got {sigma_max}")
    if n_ec == 0:
        return np.empty(0)
    knot_strain, knot_stress = loading_envelope(strain, stress)
    reached = float(knot_stress[-1])
    if sigma_max > reached:
        raise ValueError(
            f"sigma_max = {sigma_max:g} is above the curve's maximum (loading-envelope) stress {reached:g}"
        )
    targets = ec_stresses(n_ec, sigma_max)
    if targets[0] < knot_stress[0]:
        raise ValueError(
            f"the recording starts at stress {knot_stress[0]:g}, above the first EC stress {targets[0]:g}: "
            "the start of the loading branch is missing (pre-loaded recording)"
        )
    strain_at = np.interp(targets, knot_stress, knot_strain)
    if np.any(strain_at <= 0):
        raise ValueError("the loading envelope reaches an EC stress at zero or negative strain; check l0 and the zero of extension")
    return targets / strain_at


def smooth(signal, window: int = 21, polyorder: int = 3) -> np.ndarray:
    """Savitzky–Golay smoothing, as the paper smooths forces (window 21, cubic).

    A signal shorter than `window` is smoothed with the largest odd window that fits it, and the
    polynomial order is lowered to window − 1 when needed; a signal of fewer than 3 samples is
    returned unchanged (nothing to fit).
    """
    values = _as_finite_1d("signal", signal)
    if window < 1 or polyorder < 0:
        raise ValueError(f"window must be >= 1 and polyorder >= 0, got window={window}, polyorder={polyorder}")
    window = min(window, values.size)
    if window % 2 == 0:
        window -= 1
    if window < 3:
        return values.copy()
    polyorder = min(polyorder, window - 1)
    return savgol_filter(values, window_length=window, polyorder=polyorder, mode="interp")
