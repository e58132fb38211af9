"""What a simulated textile is and how it was made, free of the simulator: the scene and episode
configs and the episode record. Storage (sim/storage.py) and every reader of episodes import this,
never PyBullet; the simulator (scene.py, episode.py) fills it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, kw_only=True)
class SceneConfig:
    """The scene. The keys without a default are params (simulate.*, config.py: their one default)."""

    cloth_mass_kg: float
    bending: float
    damping: float
    n_vertices: int = 25
    side_m: float = 0.18
    friction: float = 0.5
    collision_margin_m: float = 0.003
    face_contact: int = 1
    gripper_mass_kg: float = 0.2
    kp: float = 400.0  # N/m
    grasp_count: int = 5
    sphere_radius_m: float = 0.05
    cloth_height_m: float = 0.08  # cloth plane above the sphere centre
    max_node_speed: float = 20.0  # m/s
    max_force: float = 200.0  # N
    max_penetration_m: float = 0.01


@dataclass(frozen=True, kw_only=True)
class EpisodeConfig:
    """One textile's episode. The keys without a default are params (simulate.*; sim/dataset.py's
    `episode_config` fills them from config.py's SimulateConfig, their one default)."""

    scene: SceneConfig
    sigma_max_pa: float  # see docs/data.md: the paper's 3e4 Pa is out of reach for k = 20
    n_ec: tuple[int, ...]
    stretch_dt: float  # no contact in stage 1: stable at the coarser step
    task_dt: float  # cloth–sphere contact under tension needs it for k up to 119
    stretch_speed: float  # m/s per gripper
    task_speed: float  # m/s
    a_max_m: float
    n_actions: int
    area_m2: float = 0.18e-3  # A0 (paper)
    stretch_settle_s: float = 0.5  # the hanging cloth must be at rest before the tare
    task_settle_s: float = 0.25
    max_stretch_strain: float = 1.5
    n_coarse: int = 12
    contact_rise_n: float = 0.05  # force rise over its running minimum that marks first contact
    max_approach_m: float = 0.15
    smooth_window: int = 21
    smooth_polyorder: int = 3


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
    wall_s: float
