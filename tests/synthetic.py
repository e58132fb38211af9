"""Small synthetic stitch-by-stitch recordings with hand-known physics, written in tmp_path."""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np

CLAMP_PX = 35.5  # with the 35.5 mm clamp: exactly 1 mm per pixel


def trial_arrays(modulus_n_per_m: float, width_m: float, l0_mm: float = 50.0, max_strain: float = 1.0,
                 frames: int = 400, points: int = 7, preload_n: float = 0.0, curvature: float = 0.0):
    """forces (N,), traj (P, 2, N): stress = E·ε·(1 + curvature·ε), clamps along y, 1 mm/px.

    The first 30 frames are a hold at zero strain, as in the real recordings before the ramp.
    """
    strain = np.r_[np.zeros(30), np.linspace(0.0, max_strain, frames - 30)]
    stress = modulus_n_per_m * strain * (1.0 + curvature * strain)
    forces = np.round(stress * width_m, 2) + preload_n
    traj = np.zeros((points, 2, frames))
    traj[-2, 1] = 200.0  # bottom clamp (y down)
    traj[-1, 1] = 200.0 - l0_mm * (1.0 + strain)  # top clamp
    traj[:-2, 0] = np.arange(points - 2)[:, None]
    return forces, traj


def write_recording(path: Path, trials: dict[str, tuple[np.ndarray, np.ndarray]], fabric_px: float = 100.0,
                    clamp_px: float = CLAMP_PX, skip: tuple[str, ...] = ()) -> Path:
    with h5py.File(path, "w") as handle:
        if "clampSize" not in skip:
            handle["clampSize"] = np.array([clamp_px])
        if "fabricSize" not in skip:
            handle["fabricSize"] = np.array([fabric_px])
        handle.attrs["description"] = np.array([path.stem.encode()])  # an array, as in some origin files
        for name, (forces, traj) in trials.items():
            group = handle.create_group(name)
            group["frames"] = np.arange(1, forces.size + 1, dtype=float)
            if "forces" not in skip:
                group["forces"] = forces
            if "traj" not in skip:
                group["traj"] = traj
    return path


def write_textile(directory: Path, sample_id: str, modulus: float, n_trials: int = 3, points: int = 7,
                  curvature: float = 0.0, **kwargs) -> Path:
    """A sample with video1..videoN; video1 is 10 % stiffer (the conditioning stretch)."""
    width = 0.1  # fabric_px 100 at 1 mm/px
    trials = {}
    for index in range(1, n_trials + 1):
        stiffer = 1.1 if index == 1 else 1.0
        trials[f"video{index}"] = trial_arrays(modulus * stiffer, width, points=points, curvature=curvature)
    return write_recording(directory / f"outputData_{sample_id}.h5", trials, **kwargs)
