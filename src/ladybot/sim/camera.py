"""Rendering: headless camera images and visual-only markers."""

from __future__ import annotations

import numpy as np
import pybullet as pb

from ladybot.errors import LadybotError


class Markers:
    """Visual-only white spheres (no collision) in ``client``, created as needed."""

    def __init__(self, client: int) -> None:
        self.client = client
        self.bodies: list[int] = []

    def show(self, points: np.ndarray, radius: float = 0.012) -> None:
        """Show spheres of ``radius`` [m] at ``points`` (M, 3) [m]; M may vary, unused ones hide."""
        points = np.asarray(points, dtype=float).reshape(-1, 3)
        while len(self.bodies) < len(points):
            vis = pb.createVisualShape(
                pb.GEOM_SPHERE, radius=radius, rgbaColor=(1, 1, 1, 1), physicsClientId=self.client
            )
            self.bodies.append(pb.createMultiBody(0.0, -1, vis, (0, 0, -5.0), physicsClientId=self.client))
        for m, body in enumerate(self.bodies):
            pos = points[m] if m < len(points) else (0.0, 0.0, -5.0)
            pb.resetBasePositionAndOrientation(
                body, [float(x) for x in pos], (0, 0, 0, 1), physicsClientId=self.client
            )


def render(
    client: int,
    width: int = 320,
    height: int = 240,
    eye: tuple[float, float, float] = (1.25, 0.0, 0.75),
    target: tuple[float, float, float] = (0.45, 0.0, 0.0),
    fov: float = 50.0,
) -> np.ndarray:
    """Camera image (height, width, 3) uint8 from PyBullet's TinyRenderer (headless)."""
    if width < 1 or height < 1:
        raise LadybotError(f"image size must be positive, got {width}x{height}")
    view = pb.computeViewMatrix(eye, target, (0, 0, 1), physicsClientId=client)
    proj = pb.computeProjectionMatrixFOV(fov, width / height, 0.02, 5.0, physicsClientId=client)
    img = pb.getCameraImage(width, height, view, proj, renderer=pb.ER_TINY_RENDERER, physicsClientId=client)
    rgba = np.asarray(img[2], dtype=np.uint8).reshape(height, width, 4)
    return np.ascontiguousarray(rgba[:, :, :3])
