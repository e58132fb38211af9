"""One simulated textile k: the context stretch (stage 1) and the dressing task (stage 2).

Stage 1 (no sphere): after settling, the tension sensed while holding still (the sag of the
hanging cloth) is tared to zero, as with a real F/T sensor; then both grippers move apart along y
at `stretch_speed` until the tared tension reaches 1.1·F_max (F_max = σ_max·A0) or `max_stretch_strain`; strain = Δseparation/l0,
stress = tension/A0, tension = mean of the two grippers' y forces; the force is smoothed with
Savitzky–Golay on the per-step signal before the EC.

Stage 2 (fresh scene, sphere of radius r at the origin, cloth `cloth_height_m` above its centre):
the grippers move down (−z) at `task_speed`. The cloth drapes onto the sphere while it settles, and
the sensed force first falls (the sphere takes the cloth's weight); first contact is the instant the
force starts to rise, i.e. its moving average (smooth_window steps) exceeds its running minimum by
`contact_rise_n`. From there, `n_actions` equal
displacements of a_max/n_actions each. Recorded at contact and after each action: the 25×25
vertices downsampled to 12×12 (bilinear in (u, v)), the measured mean displacement of the grasped
nodes (the action), and the force on each gripper, smoothed (Savitzky–Golay, per-step signal)
before subsampling.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from elastic_context import ec
from elastic_context.sim import mesh
from elastic_context.errors import SimulationError
from elastic_context.sim.records import Episode, EpisodeConfig, task_substeps
from elastic_context.sim.scene import ClothScene


def _settle(scene: ClothScene, steps: int) -> np.ndarray:
    """Hold still for `steps`; returns the (steps, 2, 3) forces sensed meanwhile."""
    return np.asarray([scene.checked_step() for _ in range(steps)])


def context_stretch(k: float, cfg: EpisodeConfig, crimp: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """(strain, smoothed stress [Pa], raw tension [N], steps) of the stage-1 stretch."""
    scene_cfg = cfg.scene
    f_max = cfg.sigma_max_pa * cfg.area_m2
    with ClothScene(k, scene_cfg, cfg.stretch_dt, with_sphere=False, crimp=crimp) as scene:
        settle_steps = int(round(cfg.stretch_settle_s / cfg.stretch_dt))
        held = _settle(scene, settle_steps)
        # Tare, as with a real F/T sensor: the sag tension of the hanging cloth is the zero.
        held_tension = 0.5 * (held[-20:, 0, 1] - held[-20:, 1, 1])
        tare = float(np.mean(held_tension))
        start = scene.gripper_position(1)[1] - scene.gripper_position(0)[1]
        step_length = cfg.stretch_speed * cfg.stretch_dt
        # The recording starts at rest: the held samples at zero extension open the curve.
        extension, tension = [0.0] * held_tension.size, list(held_tension - tare)
        steps = settle_steps
        while True:
            scene.targets[0, 1] -= step_length
            scene.targets[1, 1] += step_length
            forces = scene.checked_step()
            steps += 1
            separation = scene.gripper_position(1)[1] - scene.gripper_position(0)[1]
            extension.append(separation - start)
            tension.append(0.5 * (forces[0, 1] - forces[1, 1]) - tare)  # the cloth pulls each gripper inward
            if tension[-1] >= 1.1 * f_max and len(tension) > cfg.smooth_window:
                break
            if extension[-1] / scene_cfg.side_m > cfg.max_stretch_strain:
                raise SimulationError(
                    f"k={k:g}: tension {max(tension):.2f} N never reached F_max = {f_max:.2f} N "
                    f"within strain {cfg.max_stretch_strain:g} (lower simulate.sigma_max_pa)")
    raw = np.asarray(tension)
    smoothed = ec.smooth(raw, cfg.smooth_window, cfg.smooth_polyorder)
    strain, stress = ec.stress_strain(smoothed, np.asarray(extension), scene_cfg.side_m, cfg.area_m2)
    return strain, stress, raw, steps


@dataclass(frozen=True)
class DressingTask:
    positions: np.ndarray  # (n_actions + 1, n_coarse², 3) [m]
    actions: np.ndarray  # (n_actions, 3) [m]
    force_vectors: np.ndarray  # (n_actions + 1, 2, 3) [N], smoothed
    force: np.ndarray  # (n_actions + 1,) [N]
    steps: int
    strain: float  # the largest strain of the cloth at a recorded instant (mesh.stretch_strain)
    approach_m: float  # the descent to first contact


def dressing_task(k: float, cfg: EpisodeConfig, crimp: float = 0.0) -> DressingTask:
    """Stage 2."""
    scene_cfg = cfg.scene
    weights = mesh.downsample_weights(scene_cfg.n_vertices, cfg.n_coarse)
    grasp = np.concatenate(mesh.grasped_nodes(scene_cfg.n_vertices, scene_cfg.grasp_count))
    with ClothScene(k, scene_cfg, cfg.task_dt, with_sphere=True, cloth_height=scene_cfg.cloth_height_m, crimp=crimp,
                    substeps=task_substeps(k, cfg)) as scene:
        steps = int(round(cfg.task_settle_s / cfg.task_dt))
        _settle(scene, steps)
        step_length = cfg.task_speed * cfg.task_dt
        approached, recent, lowest = 0.0, [], np.inf
        while True:  # approach until first contact: the force starts to rise above its running minimum
            scene.targets[:, 2] -= step_length
            approached += step_length
            forces = scene.checked_step()
            steps += 1
            recent = (recent + [float(np.linalg.norm(forces, axis=1).mean())])[-cfg.smooth_window:]
            level = float(np.mean(recent))
            lowest = min(lowest, level)
            if len(recent) == cfg.smooth_window and level > lowest + cfg.contact_rise_n:
                break
            if approached > cfg.max_approach_m:
                raise SimulationError(f"k={k:g}: the force never rose within {approached:.2f} m of descent")
        per_action = max(1, int(round(cfg.a_max_m / cfg.n_actions / step_length)))
        move = cfg.a_max_m / cfg.n_actions / per_action
        force_series = [forces]
        snapshots = [scene.last_positions]
        record_at = [0]
        for _ in range(cfg.n_actions):
            for _ in range(per_action):
                scene.targets[:, 2] -= move
                force_series.append(scene.checked_step())
                steps += 1
            snapshots.append(scene.last_positions)
            record_at.append(len(force_series) - 1)
    series = np.asarray(force_series)  # (T, 2, 3)
    smoothed = np.stack([[ec.smooth(series[:, g, c], cfg.smooth_window, cfg.smooth_polyorder)
                          for c in range(3)] for g in range(2)], axis=-1).transpose(1, 0, 2)  # (T, 2, 3)
    force_vectors = smoothed[record_at]
    fine = np.asarray(snapshots)  # (n_actions + 1, n², 3)
    positions = np.einsum("cf,tfd->tcd", weights, fine)
    grasp_mean = fine[:, grasp].mean(axis=1)
    actions = np.diff(grasp_mean, axis=0)
    force = np.linalg.norm(force_vectors, axis=-1).mean(axis=-1)
    strain = max(mesh.stretch_strain(snapshot, scene_cfg.n_vertices, scene_cfg.side_m) for snapshot in fine)
    return DressingTask(positions, actions, force_vectors, force, steps, strain, approached)


def simulate_textile(k: float, cfg: EpisodeConfig, crimp: float = 0.0, damping: float | None = None) -> Episode:
    """One textile's episode; a crimp and a damping (TextileSpec's) other than the scene's when given."""
    if damping is not None:
        cfg = dataclasses.replace(cfg, scene=dataclasses.replace(cfg.scene, damping=damping))
    strain, stress, raw, steps_1 = context_stretch(k, cfg, crimp)
    try:
        contexts = {n: ec.elastic_context(strain, stress, n, cfg.sigma_max_pa) for n in cfg.n_ec}
    except ValueError as error:
        raise SimulationError(f"k={k:g}: EC failed ({error})") from None
    task = dressing_task(k, cfg, crimp)
    return Episode(k=k, stretch_strain=strain, stretch_stress=stress, stretch_force_raw=raw, ec=contexts,
                   positions=task.positions, actions=task.actions, force_vectors=task.force_vectors, force=task.force,
                   steps=steps_1 + task.steps, crimp=crimp, damping=damping, task_strain=task.strain,
                   approach_m=task.approach_m)
