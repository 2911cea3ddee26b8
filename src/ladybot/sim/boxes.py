"""The boxes: dynamic bodies and their drive along (N, T, 3) trajectories.

Boxes are dynamic bodies reset to their trajectory (position and velocity) every step until one
is grasped; the grasped box is then left to the physics, held by the suction constraint alone.
"""

from __future__ import annotations

import numpy as np
import pybullet as pb

from ladybot.errors import LadybotError
from ladybot.sim.world import BOX_MASS, BOX_SIZE, DT

BOX_FRICTION = 0.8
"""Lateral friction coefficient of the boxes."""
BOX_COLOURS = ((0.85, 0.2, 0.2, 1.0), (0.2, 0.45, 0.85, 1.0), (0.2, 0.7, 0.3, 1.0))


def check_trajectories(positions: np.ndarray, n_boxes: int | None = None) -> np.ndarray:
    """``positions`` as float (N, T, 3), T >= 2, finite; with ``n_boxes``, N must equal it."""
    positions = np.asarray(positions, dtype=float)
    if n_boxes is not None and (
        positions.ndim != 3 or positions.shape[0] != n_boxes or positions.shape[2] != 3
    ):
        raise LadybotError(
            f"scene has {n_boxes} boxes; trajectories must be ({n_boxes}, T, 3), got {positions.shape}"
        )
    if positions.ndim != 3 or positions.shape[2] != 3 or positions.shape[1] < 2:
        raise LadybotError(f"positions must be (N, T, 3) with T >= 2, got {positions.shape}")
    if positions.shape[0] < 1 or not np.all(np.isfinite(positions)):
        raise LadybotError("positions must hold at least one box and only finite numbers")
    return positions


class Boxes:
    """The scene's boxes in ``client``, one body per trajectory of ``positions`` (N, T, 3) [m]."""

    def __init__(self, client: int, positions: np.ndarray) -> None:
        self.client = client
        self.set_trajectories(check_trajectories(positions))
        self.n = self.positions.shape[0]
        half = tuple(s / 2 for s in BOX_SIZE)
        col = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=half, physicsClientId=client)
        self.bodies: list[int] = []
        for i in range(self.n):
            vis = pb.createVisualShape(
                pb.GEOM_BOX, halfExtents=half, rgbaColor=BOX_COLOURS[i % 3], physicsClientId=client
            )
            body = pb.createMultiBody(BOX_MASS, col, vis, self.positions[i, 0], physicsClientId=client)
            pb.changeDynamics(body, -1, lateralFriction=BOX_FRICTION, physicsClientId=client)
            self.bodies.append(body)

    def set_trajectories(self, positions: np.ndarray) -> None:
        """New trajectories (N, T, 3) [m] (checked by the caller) and their velocities."""
        self.positions = positions
        self.velocities = np.gradient(positions, DT, axis=1)

    def drive(self, frame: int, held: int | None) -> None:
        """Every box but ``held`` to its trajectory's frame ``frame`` (the last one, at rest,
        once the trajectory has ended), with the trajectory's velocity."""
        k = min(frame, self.positions.shape[1] - 1)
        moving = frame < self.positions.shape[1]
        for i, body in enumerate(self.bodies):
            if i == held:
                continue
            v = self.velocities[i, k] if moving else np.zeros(3)
            pb.resetBasePositionAndOrientation(
                body, self.positions[i, k].tolist(), (0, 0, 0, 1), physicsClientId=self.client
            )
            pb.resetBaseVelocity(body, v.tolist(), (0, 0, 0), physicsClientId=self.client)

    def centres(self) -> np.ndarray:
        """Simulated box centres (N, 3) [m]."""
        c = self.client
        return np.array([pb.getBasePositionAndOrientation(b, physicsClientId=c)[0] for b in self.bodies])
