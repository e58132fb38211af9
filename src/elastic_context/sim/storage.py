"""One HDF5 file per simulated textile: data/sim/episodes/k<k>.h5.

Layout (units in each dataset's `units` attribute):
- `/` attrs: k, config_hash (the simulate params that produced it), steps, wall_s,
  sigma_max_pa, area_m2, l0_m, a_max_m.
- `positions` (n_actions + 1, 144, 3) [m]: the 12×12 graph G^t, t = 0 at first contact.
- `actions` (n_actions, 3) [m]: a^t, mean displacement of the grasped nodes from G^t to G^t+1.
- `force_vectors` (n_actions + 1, 2, 3) [N]: smoothed force of the cloth on each gripper.
- `force` (n_actions + 1,) [N]: mean gripper force magnitude; F^{t+1} = force[t + 1].
- `edges` (2, E): directed 12×12 grid edges; `grasped` (G,): graph nodes that carry the action.
- `stretch/strain`, `stretch/stress` [Pa] (smoothed), `stretch/force_raw` [N]: the stage-1 curve,
  so any n_ec can be derived later without re-simulating; `ec/<n>` (n,) [Pa].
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
        handle.attrs.update(k=episode.k, config_hash=config_hash, steps=episode.steps, wall_s=episode.wall_s,
                            sigma_max_pa=cfg.sigma_max_pa, area_m2=cfg.area_m2, l0_m=cfg.scene.side_m,
                            a_max_m=cfg.a_max_m)
        for name, data, units in (("positions", episode.positions, "m"), ("actions", episode.actions, "m"),
                                  ("force_vectors", episode.force_vectors, "N"), ("force", episode.force, "N")):
            handle.create_dataset(name, data=data).attrs["units"] = units
        handle.create_dataset("edges", data=mesh.grid_edges(n_coarse))
        handle.create_dataset("grasped", data=graph_grasp)
        stretch = handle.create_group("stretch")
        stretch.create_dataset("strain", data=episode.stretch_strain).attrs["units"] = "1"
        stretch.create_dataset("stress", data=episode.stretch_stress).attrs["units"] = "Pa"
        stretch.create_dataset("force_raw", data=episode.stretch_force_raw).attrs["units"] = "N"
        contexts = handle.create_group("ec")
        for n, vector in episode.ec.items():
            contexts.create_dataset(str(n), data=vector).attrs["units"] = "Pa"


def read_episode(path: Path) -> Episode:
    try:
        with h5py.File(path, "r") as handle:
            return Episode(
                k=float(handle.attrs["k"]), stretch_strain=handle["stretch/strain"][()],
                stretch_stress=handle["stretch/stress"][()], stretch_force_raw=handle["stretch/force_raw"][()],
                ec={int(n): handle["ec"][n][()] for n in handle["ec"]}, positions=handle["positions"][()],
                actions=handle["actions"][()], force_vectors=handle["force_vectors"][()], force=handle["force"][()],
                steps=int(handle.attrs["steps"]), wall_s=float(handle.attrs["wall_s"]))
    except (OSError, KeyError) as error:
        raise DataError(f"{path}: not a valid episode file ({error})") from None


def stored_hash(path: Path) -> str | None:
    """The config hash of a finished episode file, or None when it is missing or unreadable."""
    try:
        with h5py.File(path, "r") as handle:
            return str(handle.attrs["config_hash"])
    except (OSError, KeyError):
        return None
