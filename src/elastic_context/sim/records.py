"""What a simulated textile is and how it was made, free of the simulator: the scene and episode
configs and the episode record. Storage (sim/storage.py) and every reader of episodes import this,
never PyBullet; the simulator (scene.py, episode.py) fills it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class TextileSpec:
    """What makes one simulated textile: its spring stiffness k, its crimp (0: today's flat cloth;
    sim/mesh.py) and its spring damping (None: the scene's)."""

    k: float
    crimp: float = 0.0
    damping: float | None = None

    @property
    def plain(self) -> bool:
        """Today's textile: a flat cloth with the scene's damping, set by k alone."""
        return self.crimp == 0.0 and self.damping is None


@dataclass(frozen=True, kw_only=True)
class SceneConfig:
    """The scene: every field is a simulate.* param (config.py: their meaning, range and one default)."""

    cloth_mass_kg: float
    bending: float
    damping: float
    n_vertices: int
    side_m: float
    friction: float
    collision_margin_m: float
    face_contact: int
    gripper_mass_kg: float
    kp: float  # N/m
    grasp_count: int
    sphere_radius_m: float
    cloth_height_m: float  # cloth plane above the sphere centre
    max_node_speed: float  # m/s
    max_force: float  # N
    max_penetration_m: float


@dataclass(frozen=True, kw_only=True)
class EpisodeConfig:
    """One textile's episode: every field but `scene` is a simulate.* param (sim/dataset.py's
    `episode_config` fills them from config.py's SimulateConfig, their one default)."""

    scene: SceneConfig
    sigma_max_pa: float  # see docs/data.md: the paper's 3e4 Pa is out of reach for k = 20
    n_ec: tuple[int, ...]
    stretch_dt: float  # no contact in stage 1: stable at the coarser step
    task_dt: float  # cloth–sphere contact under tension needs it for k up to 119
    task_stable_k: float  # a stiffer textile's task step is cut into physics substeps (`task_substeps`)
    stretch_speed: float  # m/s per gripper
    task_speed: float  # m/s
    a_max_m: float
    n_actions: int
    area_m2: float  # A0 (paper)
    stretch_settle_s: float  # the hanging cloth must be at rest before the tare
    task_settle_s: float
    max_stretch_strain: float
    n_coarse: int
    contact_rise_n: float  # force rise over its running minimum that marks first contact
    max_approach_m: float
    smooth_window: int
    smooth_polyorder: int


def task_substeps(k: float, cfg: EpisodeConfig) -> int:
    """PyBullet substeps of each task step: ceil(k / task_stable_k), so that the step each spring
    sees shrinks with its stiffness while the task's time base (task_dt, and with it the time span
    of smooth_window and the contact rule) stays as it is."""
    return max(1, math.ceil(k / cfg.task_stable_k))


@dataclass
class Episode:
    k: float
    stretch_strain: np.ndarray  # (S,)
    stretch_stress: np.ndarray  # (S,) [Pa], smoothed
    stretch_force_raw: np.ndarray  # (S,) [N]
    ec: dict[int, np.ndarray]  # n → (n,) [Pa]
    positions: np.ndarray  # (n_actions + 1, n_coarse², 3) [m]
    actions: np.ndarray  # (n_actions, 3) [m]
    force_vectors: np.ndarray  # (n_actions + 1, 2, 3) [N], smoothed
    force: np.ndarray  # (n_actions + 1,) [N] mean gripper force magnitude, smoothed
    steps: int
    crimp: float = 0.0  # the textile's (TextileSpec)
    damping: float | None = None
    task_strain: float = math.nan  # the largest strain the dressing task gave the cloth (mesh.stretch_strain)
    approach_m: float = math.nan  # the descent to first contact

    @property
    def textile(self) -> TextileSpec:
        return TextileSpec(self.k, self.crimp, self.damping)
