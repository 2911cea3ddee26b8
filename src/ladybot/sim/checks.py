"""Safety checks of the simulated state; a failed check ends an episode as a fail pick."""

from __future__ import annotations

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
    if not (np.all(np.isfinite(q)) and np.all(np.isfinite(dq)) and np.all(np.isfinite(boxes))):
        raise SceneFault(f"physics: NaN state at frame {frame}")
    for i, p in enumerate(boxes):
        out_x = not WORKSPACE_X[0] - margin <= p[0] <= WORKSPACE_X[1] + margin
        out_y = not WORKSPACE_Y[0] - margin <= p[1] <= WORKSPACE_Y[1] + margin
        if out_x or out_y or p[2] < -0.05:
            raise SceneFault(
                f"box {i} left the workspace at frame {frame}: ({p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f})"
            )
