"""One HDF5 file per simulated textile: data/sim/episodes/k<k>.h5.

Layout (units in each dataset's `units` attribute):
- `/` attrs: k, config_hash (the simulate params that produced it), steps, sigma_max_pa, area_m2,
  l0_m, a_max_m.
- `positions` (n_actions + 1, 144, 3) [m]: the 12×12 graph G^t, t = 0 at first contact.
- `actions` (n_actions, 3) [m]: a^t, mean displacement of the grasped nodes from G^t to G^t+1.
- `force_vectors` (n_actions + 1, 2, 3) [N]: smoothed force of the cloth on each gripper.
- `force` (n_actions + 1,) [N]: mean gripper force magnitude; F^{t+1} = force[t + 1].
- `edges` (2, E): directed 12×12 grid edges; `grasped` (G,): graph nodes that carry the action.
- `stretch/strain`, `stretch/stress` [Pa] (smoothed), `stretch/force_raw` [N]: the stage-1 curve,
  so any n_ec can be derived later without re-simulating; `ec/<n>` (n,) [Pa].
- `textile` attrs, only for a textile that stiffens (sim/records.py TextileSpec): crimp, damping,
  task_strain (the largest strain of its dressing task) and approach_m (its descent to contact).

A file holds only what the physics computed, written in a fixed layout with no object timestamps:
the same params give the same bytes, so DVC's md5 of the folder names the data (the simulator's
wall times go to data/sim/timings.json).
"""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np

from elastic_context.errors import DataError
from elastic_context.io import atomic_path
from elastic_context.sim import mesh
from elastic_context.sim.records import Episode, EpisodeConfig


def episode_path(directory: Path, k: float) -> Path:
    return Path(directory) / f"k{k:g}.h5"


def write_episode(path: Path, episode: Episode, cfg: EpisodeConfig, config_hash: str) -> None:
    n_coarse = cfg.n_coarse
    graph_grasp = np.concatenate(mesh.coarse_grasped_nodes(cfg.scene.n_vertices, n_coarse, cfg.scene.grasp_count))
    with atomic_path(path) as tmp, h5py.File(tmp, "w") as handle:
        handle.attrs.update(k=episode.k, config_hash=config_hash, steps=episode.steps, sigma_max_pa=cfg.sigma_max_pa,
                            area_m2=cfg.area_m2, l0_m=cfg.scene.side_m, a_max_m=cfg.a_max_m)
        for name, data, units in (("positions", episode.positions, "m"), ("actions", episode.actions, "m"),
                                  ("force_vectors", episode.force_vectors, "N"), ("force", episode.force, "N")):
            _dataset(handle, name, data, units)
        _dataset(handle, "edges", mesh.grid_edges(n_coarse))
        _dataset(handle, "grasped", graph_grasp)
        stretch = handle.create_group("stretch")
        _dataset(stretch, "strain", episode.stretch_strain, "1")
        _dataset(stretch, "stress", episode.stretch_stress, "Pa")
        _dataset(stretch, "force_raw", episode.stretch_force_raw, "N")
        contexts = handle.create_group("ec")
        for n, vector in episode.ec.items():
            _dataset(contexts, str(n), vector, "Pa")
        if not episode.textile.plain:  # today's flat cloth's files are as they were before textiles stiffened
            handle.create_group("textile").attrs.update(
                crimp=episode.crimp, damping=cfg.scene.damping if episode.damping is None else episode.damping,
                task_strain=episode.task_strain, approach_m=episode.approach_m)


def _dataset(group, name: str, data, units: str | None = None) -> None:
    """A dataset without a creation timestamp (the bytes depend on the data alone)."""
    dataset = group.create_dataset(name, data=data, track_times=False)
    if units is not None:
        dataset.attrs["units"] = units


def read_episode(path: Path) -> Episode:
    try:
        with h5py.File(path, "r") as handle:
            return Episode(
                k=float(handle.attrs["k"]), stretch_strain=handle["stretch/strain"][()],
                stretch_stress=handle["stretch/stress"][()], stretch_force_raw=handle["stretch/force_raw"][()],
                ec={int(n): handle["ec"][n][()] for n in handle["ec"]}, positions=handle["positions"][()],
                actions=handle["actions"][()], force_vectors=handle["force_vectors"][()], force=handle["force"][()],
                steps=int(handle.attrs["steps"]), **_textile(handle))
    except (OSError, KeyError) as error:
        raise DataError(f"{path}: not a valid episode file ({error})") from None


def _textile(handle) -> dict:
    """A stiffening textile's crimp, damping, task strain and approach; nothing for a flat cloth."""
    if "textile" not in handle:
        return {}
    attrs = handle["textile"].attrs
    return {"crimp": float(attrs["crimp"]), "damping": float(attrs["damping"]),
            "task_strain": float(attrs["task_strain"]), "approach_m": float(attrs["approach_m"])}


def stored_hash(path: Path) -> str | None:
    """The config hash of a finished episode file, or None when it is missing or unreadable."""
    try:
        with h5py.File(path, "r") as handle:
            return str(handle.attrs["config_hash"])
    except (OSError, KeyError):
        return None
