"""Safety checks of the simulated state; a failed check ends an episode as a fail pick."""

from __future__ import annotations

import math

import numpy as np

from ladybot.sim.world import WORKSPACE_X, WORKSPACE_Y


class SceneFault(Exception):
    """A condition that ends an episode as a fail pick: unreachable IK, box out, NaN state."""


def check_state(
    frame: int, q: np.ndarray, dq: np.ndarray, boxes: np.ndarray, margin: float = 0.08
) -> None:
    """SceneFault if any state is NaN or a box centre is outside the workspace (+ margin [m]).

    q, dq: (6,) joint positions [rad] and velocities [rad/s]; boxes: (N, 3) box centres [m].
    """
    centres = np.asarray(boxes, dtype=float).tolist()
    # a sum is finite only if every term is (NaN and +-inf propagate): one test, on plain floats
    # (numpy's per-call overhead on 21 numbers is most of this check's cost)
    if not math.isfinite(sum(np.asarray(q, dtype=float).tolist()) + sum(np.asarray(dq, dtype=float).tolist())
                         + sum(sum(c) for c in centres)):
        raise SceneFault(f"physics: NaN state at frame {frame}")
    lo_x, hi_x = WORKSPACE_X[0] - margin, WORKSPACE_X[1] + margin
    lo_y, hi_y = WORKSPACE_Y[0] - margin, WORKSPACE_Y[1] + margin
    for i, (x, y, z) in enumerate(centres):
        if not (lo_x <= x <= hi_x and lo_y <= y <= hi_y) or z < -0.05:
            raise SceneFault(f"box {i} left the workspace at frame {frame}: ({x:.3f}, {y:.3f}, {z:.3f})")
