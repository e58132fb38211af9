"""The work of one task of studies/sim_stiffening: fit a crimped PyBullet cloth to one real loading
curve, then simulate that textile's whole episode (stretch and dressing task) under the stability
guard; or simulate today's flat cloth at one k, the cost reference. Importable by name, so that the
worker processes of studies/tasks.run_tasks can run it.

The crimp is sim/mesh.py's (a zigzag rest shape across the stretch direction): it stays inside
PyBullet, only the mesh given to loadSoftBody changes.
"""

from __future__ import annotations

import dataclasses
import math
import time
from pathlib import Path

import numpy as np
from scipy.optimize import minimize

from elastic_context.config import load_params
from elastic_context.ec import elastic_context
from elastic_context.data.real_dataset import read_dataset
from elastic_context.data.real_samples import extrapolating_interp
from elastic_context.data.sim_stretch import stress_scale
from elastic_context.errors import SimulationError
from elastic_context.sim import episode
from elastic_context.sim.dataset import episode_config
from elastic_context.sim.records import EpisodeConfig

RANGE_POINTS = 40  # strains at which a simulated curve is compared with the real one, over (0, ε_max]
STRETCH_CAP = 1.5  # a fitting stretch stops at this multiple of the real peak stress ...
STRAIN_ALLOWANCE = 2.5  # ... or fails past this multiple of the real strain range (plus 0.3)
FAILED_FIT = 10.0  # the fit's objective for an unstable cloth: far above any stable one's


def key(row: dict) -> str:
    return f"{row['kind']}:{row['name']}"


def base_config(params: str | None) -> EpisodeConfig:
    return episode_config(load_params(params or "params.yaml").simulate)


def real_curve(dataset: str, textile: str, scale: float) -> tuple[np.ndarray, np.ndarray]:
    """The textile's context trial's loading envelope: strain and stress in the simulator's Pa."""
    textiles, _ = read_dataset(dataset)
    trial = next(t for t in textiles if t.sample_id == textile).trials[0]
    return trial.curve_strain, trial.curve_stress / scale


def rms_of_peak(sim_strain, sim_stress, strain, stress) -> float:
    """RMS of (simulated − real) stress over RANGE_POINTS strains of the real range, over the real
    peak; the simulated curve continues past its last strain along its end tangent."""
    grid = np.linspace(0.0, float(strain[-1]), RANGE_POINTS + 1)[1:]
    real = np.interp(grid, strain, stress)
    sim = extrapolating_interp(grid, np.asarray(sim_strain), np.asarray(sim_stress))
    return float(np.sqrt(np.mean((sim - real) ** 2)) / float(stress[-1]))


def with_damping(cfg: EpisodeConfig, damping: float) -> EpisodeConfig:
    return dataclasses.replace(cfg, scene=dataclasses.replace(cfg.scene, damping=damping))


def fitting_stretch(k: float, crimp: float, damping: float, cfg: EpisodeConfig, peak_pa: float, strain_range: float):
    """(strain, stress [Pa]) of a context stretch of the crimped cloth up to STRETCH_CAP × the real peak."""
    stretch_cfg = dataclasses.replace(with_damping(cfg, damping), sigma_max_pa=STRETCH_CAP * peak_pa / 1.1,
                                      max_stretch_strain=STRAIN_ALLOWANCE * strain_range + 0.3)
    strain, stress, _raw, _steps = episode.context_stretch(k, stretch_cfg, crimp)
    return strain, stress


def starting_point(strain: np.ndarray, stress: np.ndarray, flat_modulus_per_k: float, with_crimp: bool = True
                   ) -> tuple[float, float]:
    """(k, crimp) read off the real curve. With a crimp: its end tangent (over the last 30 % of its
    strain range) gives k through the flat cloth's secant modulus per unit k, and that tangent's
    zero-stress strain the crimp. Without: the secant at the peak gives k, and the crimp is 0."""
    if not with_crimp:
        return max(float(stress[-1] / strain[-1]) / flat_modulus_per_k, 1.0), 0.0
    tail = strain >= 0.7 * strain[-1]
    slope, intercept = np.polyfit(strain[tail], stress[tail], 1)
    return max(float(slope) / flat_modulus_per_k, 1.0), max(float(-intercept / slope), 0.0)


def fit_textile(task: dict) -> dict:
    """Nelder–Mead over (log k, crimp, log damping) on the RMS of the real curve, `evaluations`
    stretches at most, from `starting_point` and the scene's damping; then the whole episode of the
    best cloth (pipeline σ_max stretch and dressing task) under the stability guard, timed. The
    spring damping is fitted because, at the stretch's 0.1 m/s, the scene's 1.5 alone holds the
    cloth's stress at small strains above a knit's (measured: 2.0 kPa at strain 0.5 against 0.1 kPa
    for Pearlized Cotton Rib X); the bending stiffness is the scene's."""
    cfg = base_config(task["params"])
    strain, stress = real_curve(task["dataset"], task["name"], task["scale"])
    zigzag = task["kind"] == "fit"  # "fit_flat": today's flat cloth, crimp 0, the same search over k and damping
    k0, crimp0 = starting_point(strain, stress, task["flat_modulus_per_k"], with_crimp=zigzag)
    attempts, curves = [], {}

    def objective(point) -> float:
        k, damping = float(math.exp(point[0])), float(math.exp(point[-1]))
        crimp = max(float(point[1]), 0.0) if zigzag else 0.0
        tried = {"k": k, "crimp": crimp, "damping": damping}
        try:
            sim_strain, sim_stress = fitting_stretch(k, crimp, damping, cfg, float(stress[-1]), float(strain[-1]))
            rms = rms_of_peak(sim_strain, sim_stress, strain, stress)
            curves[len(attempts)] = [sim_strain[::4].tolist(), sim_stress[::4].tolist()]
            attempts.append({**tried, "rms_of_peak": rms})
        except SimulationError as error:
            rms = FAILED_FIT
            attempts.append({**tried, "rms_of_peak": None, "failed": str(error)})
        return rms

    if zigzag:
        start = np.array([math.log(k0), crimp0, math.log(cfg.scene.damping)])
        simplex = np.array([start, start + [0.5, 0.0, 0.0], start + [0.0, 0.15, 0.0], start + [0.0, 0.0, -1.5]])
    else:
        start = np.array([math.log(k0), math.log(cfg.scene.damping)])
        simplex = np.array([start, start + [0.5, 0.0], start + [0.0, -1.5]])
    minimize(objective, start, method="Nelder-Mead",
             options={"maxfev": task["evaluations"], "initial_simplex": simplex, "xatol": 0.02, "fatol": 0.002})
    fitted = [index for index, a in enumerate(attempts) if a["rms_of_peak"] is not None]
    row = {"kind": task["kind"], "name": task["name"], "strain_range": float(strain[-1]), "peak_pa": float(stress[-1]),
           "start": {"k": k0, "crimp": crimp0, "damping": cfg.scene.damping}, "attempts": attempts}
    if not fitted:
        return {**row, "best": None, "episode": None}
    index = min(fitted, key=lambda i: attempts[i]["rms_of_peak"])
    best = {**attempts[index], "curve": curves[index]}  # the one simulated curve kept: the figure's
    if not zigzag:
        return {**row, "best": best, "episode": None}
    return {**row, "best": best, "episode": timed_episode(best["k"], best["crimp"], with_damping(cfg, best["damping"]),
                                                          strain_range=float(strain[-1]))}


def timed_episode(k: float, crimp: float, cfg: EpisodeConfig, strain_range: float) -> dict:
    """The whole episode as the simulate stage makes it (stretch to σ_max, dressing task), with
    the stretch allowed to the real strain range; its steps and wall time, or the guard's reason."""
    episode_cfg = dataclasses.replace(cfg, max_stretch_strain=max(cfg.max_stretch_strain,
                                                                  STRAIN_ALLOWANCE * strain_range + 0.3))
    started = time.perf_counter()
    try:
        result = episode.simulate_textile(k, episode_cfg, crimp)
    except SimulationError as error:
        return {"stable": False, "reason": str(error), "wall_s": time.perf_counter() - started}
    return {"stable": True, "steps": result.steps, "wall_s": time.perf_counter() - started,
            "force_at_a_max_n": float(result.force[-1])}


def flat_reference(task: dict) -> dict:
    """Today's flat cloth at one k: its whole episode's steps and wall time, and its secant modulus
    at σ_max per unit k (what `starting_point` divides by)."""
    cfg = base_config(task["params"])
    k = float(task["name"])
    started = time.perf_counter()
    result = episode.simulate_textile(k, cfg)
    wall = time.perf_counter() - started
    secant = float(elastic_context(result.stretch_strain, result.stretch_stress, 1, cfg.sigma_max_pa)[0])
    return {"kind": "reference", "name": task["name"], "steps": result.steps, "wall_s": wall,
            "secant_modulus_per_k": secant / k, "force_at_a_max_n": float(result.force[-1])}


def run(task: dict) -> dict:
    """A task's row: `reference` (today's flat cloth at one k), `fit` (the crimped cloth fitted to a
    real curve) or `fit_flat` (the flat cloth fitted to it, what the crimp is measured against)."""
    return flat_reference(task) if task["kind"] == "reference" else fit_textile(task)


def scale_of(params: str | None) -> float:
    p = load_params(params or "params.yaml")
    return stress_scale(p.real.sigma_max, p.simulate.sigma_max_pa)
