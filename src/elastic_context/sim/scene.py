"""One PyBullet deformable world: a mass–spring cloth held by two PD-driven gripper bodies.

Force sensing: each gripper is a small dynamic body (no collision shape, so it never pushes on the
cloth) anchored to its grasped nodes and driven to a target by a gravity-compensated, critically
damped PD force. Newton on the gripper, m·a = F_pd + m·g + F_textile, gives the textile's force
F_textile = m·a − F_pd − m·g, with a from the velocity change over the step. Hard constraints
read with getConstraintState saturate at maxForce and are no force sensor, hence this design.

Stability guard (`SimulationError`, naming k): any NaN, a node faster than `max_node_speed`, a
sensed force above `max_force`, or a node deeper than `max_penetration` inside the sphere.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
import pybullet as pb

from elastic_context.errors import SimulationError
from elastic_context.sim import mesh
from elastic_context.sim.records import SceneConfig

GRAVITY = 9.81


class ClothScene:
    """A live simulation; use as a context manager so the physics client is always closed."""

    def __init__(self, k: float, cfg: SceneConfig, dt: float, with_sphere: bool, cloth_height: float = 0.0,
                 crimp: float = 0.0, substeps: int = 1):
        """`crimp`: the mesh's (sim/mesh.py); `substeps`: PyBullet substeps per step of `dt` (the
        grippers' PD force and the force sensing still act per step: an external force holds over
        a step's substeps)."""
        self.k, self.cfg, self.dt = k, cfg, dt
        self.client = pb.connect(pb.DIRECT)
        pb.resetSimulation(pb.RESET_USE_DEFORMABLE_WORLD, physicsClientId=self.client)
        pb.setGravity(0, 0, -GRAVITY, physicsClientId=self.client)
        pb.setTimeStep(dt, physicsClientId=self.client)
        if substeps > 1:
            pb.setPhysicsEngineParameter(numSubSteps=substeps, physicsClientId=self.client)
        with tempfile.TemporaryDirectory() as scratch:
            obj = mesh.write_obj(Path(scratch) / "cloth.obj", cfg.n_vertices, cfg.side_m, crimp)
            self.cloth = pb.loadSoftBody(
                str(obj), basePosition=[0, 0, cloth_height], mass=cfg.cloth_mass_kg, useMassSpring=1,
                useBendingSprings=1, springElasticStiffness=k, springDampingStiffness=cfg.damping,
                springBendingStiffness=cfg.bending, useSelfCollision=0, frictionCoeff=cfg.friction,
                useFaceContact=cfg.face_contact, collisionMargin=cfg.collision_margin_m, physicsClientId=self.client)
        self.sphere = None
        if with_sphere:
            shape = pb.createCollisionShape(pb.GEOM_SPHERE, radius=cfg.sphere_radius_m, physicsClientId=self.client)
            self.sphere = pb.createMultiBody(0, shape, -1, [0, 0, 0], physicsClientId=self.client)
        positions = self.positions()
        self.grippers = []
        for nodes in mesh.grasped_nodes(cfg.n_vertices, cfg.grasp_count):
            body = pb.createMultiBody(cfg.gripper_mass_kg, -1, -1, positions[nodes].mean(axis=0).tolist(),
                                      physicsClientId=self.client)
            pb.changeDynamics(body, -1, linearDamping=0, angularDamping=0, physicsClientId=self.client)
            for node in nodes:
                pb.createSoftBodyAnchor(self.cloth, int(node), body, -1, physicsClientId=self.client)
            self.grippers.append(body)
        self.targets = np.array([self.gripper_position(i) for i in range(2)])
        self.kd = 2.0 * np.sqrt(cfg.kp * cfg.gripper_mass_kg)
        self.last_positions = self.positions()  # after the latest checked step: what the next one is checked against

    def __enter__(self) -> "ClothScene":
        return self

    def __exit__(self, *exc) -> None:
        pb.disconnect(self.client)

    def positions(self) -> np.ndarray:
        """(n·n, 3) vertex positions [m]."""
        return np.asarray(pb.getMeshData(self.cloth, flags=pb.MESH_DATA_SIMULATION_MESH,
                                         physicsClientId=self.client)[1], dtype=float)

    def gripper_position(self, index: int) -> np.ndarray:
        return np.asarray(pb.getBasePositionAndOrientation(self.grippers[index], physicsClientId=self.client)[0])

    def _gripper_velocity(self, index: int) -> np.ndarray:
        return np.asarray(pb.getBaseVelocity(self.grippers[index], physicsClientId=self.client)[0])

    def step(self) -> np.ndarray:
        """Advance one time step toward `self.targets`; returns (2, 3) textile force on each gripper [N]."""
        m, weight = self.cfg.gripper_mass_kg, np.array([0.0, 0.0, -self.cfg.gripper_mass_kg * GRAVITY])
        commands, velocities = [], []
        for index, body in enumerate(self.grippers):
            x, v = self.gripper_position(index), self._gripper_velocity(index)
            command = self.cfg.kp * (self.targets[index] - x) - self.kd * v - weight
            pb.applyExternalForce(body, -1, command.tolist(), x.tolist(), pb.WORLD_FRAME, physicsClientId=self.client)
            pb.resetBaseVelocity(body, v.tolist(), [0, 0, 0], physicsClientId=self.client)  # grippers do not spin
            commands.append(command)
            velocities.append(v)
        pb.stepSimulation(physicsClientId=self.client)
        forces = np.empty((2, 3))
        for index in range(2):
            acceleration = (self._gripper_velocity(index) - velocities[index]) / self.dt
            forces[index] = m * acceleration - commands[index] - weight
        return forces

    def checked_step(self) -> np.ndarray:
        """`step`, then the stability guard on the new state; returns the (2, 3) gripper forces [N]."""
        forces = self.step()
        positions = self.positions()
        self._check(positions, self.last_positions, forces)
        self.last_positions = positions
        return forces

    def _check(self, positions: np.ndarray, previous: np.ndarray, forces: np.ndarray) -> None:
        """Raise SimulationError naming k when the state is unphysical."""
        if not (np.all(np.isfinite(positions)) and np.all(np.isfinite(forces))):
            raise SimulationError(f"k={self.k:g}: NaN or infinite state")
        speed = float(np.max(np.linalg.norm(positions - previous, axis=1)) / self.dt)
        if speed > self.cfg.max_node_speed:
            raise SimulationError(f"k={self.k:g}: node speed {speed:.1f} m/s above {self.cfg.max_node_speed:g} m/s")
        force = float(np.max(np.linalg.norm(forces, axis=1)))
        if force > self.cfg.max_force:
            raise SimulationError(f"k={self.k:g}: gripper force {force:.1f} N above {self.cfg.max_force:g} N")
        if self.sphere is not None:
            depth = self.cfg.sphere_radius_m - float(np.min(np.linalg.norm(positions, axis=1)))
            if depth > self.cfg.max_penetration_m:
                raise SimulationError(f"k={self.k:g}: cloth {depth * 1000:.1f} mm inside the sphere (tunnelling)")
