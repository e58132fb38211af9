"""The simulated textiles' context stretches as real-textile records, so that the real-world force
models (data/real_samples.py, training/real.py) train and test on either side with the same inputs.

The mapping, fixed before any sim-to-real number was read (reports/sim_to_real.md says it):
- strain is dimensionless on both sides and is kept;
- stress is mapped by the ratio of the two sides' EC stresses: σ_line = σ_sim · real.sigma_max /
  simulate.sigma_max_pa, so the simulated σ_max lands on the real σ_max and the EC points
  e_i = σ_i/ε_i of both sides are read at the same fractions i/n of it. (The physical line stress
  of the simulated cloth, its force over its 0.18 m width, reaches 6 N/m at σ_max: 3 % of the real
  σ_max, where no real EC is defined.) A mapped EC is therefore the simulated EC times the same ratio;
- a simulated textile is one trial (its one stretch), whose width is the cloth's side
  (simulate.side_m), and its forecasting steps are `n_steps` strains from 0 to its last envelope
  strain, as a real trial's (data/real.py).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from elastic_context import ec as ec_core
from elastic_context.data.real_records import Textile, Trial
from elastic_context.errors import DataError
from elastic_context.sim import storage


def stress_scale(real_sigma_max: float, sim_sigma_max_pa: float) -> float:
    """[N/m per Pa]: the factor that takes a simulated stress onto the real line stress."""
    return real_sigma_max / sim_sigma_max_pa


def textile_name(k: float) -> str:
    return f"sim k={k:g}"


def stretch_textile(k: float, strain: np.ndarray, stress_pa: np.ndarray, scale: float, side_m: float,
                    real_sigma_max: float, n_ec_max: int, n_steps: int) -> Textile:
    """One simulated stretch as a one-trial Textile in the real records' units (line stress [N/m]); the
    square cloth's side is its width and its l0."""
    name = textile_name(k)
    try:
        knot_strain, knot_stress = ec_core.loading_envelope(strain, np.asarray(stress_pa, dtype=float) * scale)
        contexts = {n: ec_core.elastic_context(knot_strain, knot_stress, n, real_sigma_max)
                    for n in range(1, n_ec_max + 1)}
    except ValueError as error:
        raise DataError(f"{name}: its stretch cannot give an EC ({error})") from None
    step_strain = np.linspace(0.0, float(knot_strain[-1]), n_steps)
    step_force = side_m * np.interp(step_strain, knot_strain, knot_stress)
    trial = Trial("stretch", side_m, 0, knot_strain, knot_stress, contexts, step_strain, step_force)
    return Textile(name, "simulated", "mass-spring", "-", side_m, (trial,))


def load_stretch_textiles(episode_dir: str | Path, real_sigma_max: float, sim_sigma_max_pa: float, side_m: float,
                          n_ec_max: int, n_steps: int) -> tuple[list[Textile], list[float]]:
    """(textiles, their k) of every episode file in `episode_dir`, sorted by k."""
    paths = sorted(Path(episode_dir).glob("k*.h5"), key=lambda p: float(p.stem[1:]))
    if not paths:
        raise DataError(f"{episode_dir}: no simulated episodes (run the simulate stage first)")
    scale = stress_scale(real_sigma_max, sim_sigma_max_pa)
    textiles, ks = [], []
    for path in paths:
        episode = storage.read_episode(path)
        textiles.append(stretch_textile(episode.k, episode.stretch_strain, episode.stretch_stress, scale, side_m,
                                        real_sigma_max, n_ec_max, n_steps))
        ks.append(episode.k)
    return textiles, ks
