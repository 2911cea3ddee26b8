"""Moving-object trajectories: pure, seeded numpy functions (SI units, frames at 240 Hz).

Shapes: a trajectory is ``(T, 3)`` box-centre positions in metres; frame ``t`` is at time
``t * dt``. Boxes keep their orientation, so a pose is a position only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Workspace:
    """Axis-aligned table-top region (metres) that box centres must stay inside."""

    x_min: float = 0.30
    x_max: float = 0.70
    y_min: float = -0.40
    y_max: float = 0.40
    z: float = 0.0175  # box centre height: a 0.035 m tall box lying on the belt at z = 0

    def contains(self, xy: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """``xy: (..., 2)`` -> bool ``(...)``: inside the region shrunk by ``margin``."""
        return (
            (xy[..., 0] >= self.x_min + margin)
            & (xy[..., 0] <= self.x_max - margin)
            & (xy[..., 1] >= self.y_min + margin)
            & (xy[..., 1] <= self.y_max - margin)
        )


def stratified_uniform(
    rng: np.random.Generator, low: float, high: float, n: int, n_strata: int = 10
) -> np.ndarray:
    """``n`` draws from U(low, high), stratified over ``n_strata`` equal sub-ranges.

    Strata are dealt out in turn (so every stratum gets ``n // n_strata`` or one more draws),
    shuffled, and each draw is uniform inside its stratum: a balanced sample, as the paper
    asks for, rather than one that only balances on average.
    """
    if n_strata < 1 or high <= low:
        raise ValueError("need n_strata >= 1 and high > low")
    strata = rng.permutation(np.arange(n) % n_strata)
    width = (high - low) / n_strata
    return low + (strata + rng.random(n)) * width


def linear_trajectory(
    start: np.ndarray, heading: float, speed: float, n_frames: int, dt: float
) -> np.ndarray:
    """Constant-velocity straight line on the table: ``(n_frames, 3)``.

    ``start: (3,)`` metres, ``heading`` radians in the table plane, ``speed`` m/s.
    """
    t = np.arange(n_frames) * dt
    direction = np.array([np.cos(heading), np.sin(heading), 0.0])
    return start[None, :] + speed * t[:, None] * direction[None, :]


def circular_trajectory(
    centre: np.ndarray, radius: float, omega: float, phase: float, n_frames: int, dt: float
) -> np.ndarray:
    """Uniform circular motion on the table: ``(n_frames, 3)``.

    ``omega`` rad/s is signed: positive is counter-clockwise seen from above.
    """
    angle = phase + omega * np.arange(n_frames) * dt
    out = np.repeat(centre[None, :].astype(float), n_frames, axis=0)
    out[:, 0] += radius * np.cos(angle)
    out[:, 1] += radius * np.sin(angle)
    return out


def static_trajectory(position: np.ndarray, n_frames: int) -> np.ndarray:
    """A box at rest: ``(n_frames, 3)``."""
    return np.repeat(position[None, :].astype(float), n_frames, axis=0)


def sample_linear(
    rng: np.random.Generator,
    speed: float,
    n_frames: int,
    dt: float,
    ws: Workspace,
    margin: float,
    max_tries: int = 1000,
) -> np.ndarray:
    """A straight path at ``speed`` whose every frame stays inside the workspace.

    The heading is drawn uniformly; the start is drawn uniformly from the region that keeps
    the whole path inside (a heading with no such region is redrawn).
    """
    length = speed * (n_frames - 1) * dt
    for _ in range(max_tries):
        heading = rng.uniform(-np.pi, np.pi)
        dx, dy = length * np.cos(heading), length * np.sin(heading)
        lo_x, hi_x = ws.x_min + margin - min(0.0, dx), ws.x_max - margin - max(0.0, dx)
        lo_y, hi_y = ws.y_min + margin - min(0.0, dy), ws.y_max - margin - max(0.0, dy)
        if lo_x <= hi_x and lo_y <= hi_y:
            start = np.array([rng.uniform(lo_x, hi_x), rng.uniform(lo_y, hi_y), ws.z])
            return linear_trajectory(start, heading, speed, n_frames, dt)
    raise ValueError(f"no straight path of {length:.3f} m fits the workspace")


def sample_circular(
    rng: np.random.Generator,
    omega_abs: float,
    radius: float,
    n_frames: int,
    dt: float,
    ws: Workspace,
    margin: float,
) -> tuple[np.ndarray, float]:
    """A circle of ``radius`` inside the workspace, clockwise or counter-clockwise (p = 1/2).

    Returns the trajectory and the signed angular speed (rad/s, + = counter-clockwise).
    """
    edge = margin + radius
    centre = np.array(
        [rng.uniform(ws.x_min + edge, ws.x_max - edge), rng.uniform(ws.y_min + edge, ws.y_max - edge), ws.z]
    )
    omega = omega_abs if rng.random() < 0.5 else -omega_abs
    return circular_trajectory(centre, radius, omega, rng.uniform(0, 2 * np.pi), n_frames, dt), omega


def sample_static(rng: np.random.Generator, n_frames: int, ws: Workspace, margin: float) -> np.ndarray:
    """A box at rest somewhere in the workspace."""
    pos = np.array(
        [rng.uniform(ws.x_min + margin, ws.x_max - margin), rng.uniform(ws.y_min + margin, ws.y_max - margin), ws.z]
    )
    return static_trajectory(pos, n_frames)


def boxes_overlap(positions: np.ndarray, footprint: tuple[float, float]) -> bool:
    """Whether any two boxes' axis-aligned footprints intersect at any frame.

    ``positions: (N, T, 3)``; ``footprint`` is the box size along x and y in metres.
    """
    n = positions.shape[0]
    for i in range(n):
        for j in range(i + 1, n):
            d = np.abs(positions[i, :, :2] - positions[j, :, :2])
            if np.any((d[:, 0] < footprint[0]) & (d[:, 1] < footprint[1])):
                return True
    return False
