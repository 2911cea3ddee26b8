"""A flat ``Box`` observation of ``ladybot/GraspMovingBox-v0`` for RL libraries.

:class:`FlattenObservation` concatenates, in this order, as float64:

======== ============= =========================================
key      entries       what
======== ============= =========================================
poses    N * (W+1) * 3 the observed window, box-major, frame, xyz [m]
cup      3             cup tip [m]
q        6             joint positions [rad]
dq       6             joint speeds [rad/s]
held     N             0/1, the held box
touching N             0/1, boxes the cup touches
frame    1             frames since the reset (k)
======== ============= =========================================

(N = 3 boxes, W + 1 = 51 frames: 480 + 1 = 481 entries.) The instruction text is left out (it
stays in ``info["instruction"]``); a policy that reads words embeds them itself. Gymnasium's
own ``gymnasium.wrappers.FlattenObservation`` also works on the env, but it one-hot encodes the
frame (618 entries) and the text (255), 1353 entries in all.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

FLAT_KEYS = ("poses", "cup", "q", "dq", "held", "touching", "frame")
"""The observation's entries, in the order they are concatenated."""


class FlattenObservation(gym.ObservationWrapper):
    """``env``'s dict observation as one float64 vector (layout in the module docstring);
    ``slices[key]`` says where each entry sits."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        space = env.observation_space
        lows, highs, self.slices, start = [], [], {}, 0
        for key in FLAT_KEYS:
            sub = space[key]
            if isinstance(sub, spaces.Box):
                lo, hi = sub.low.reshape(-1), sub.high.reshape(-1)
            elif isinstance(sub, spaces.MultiBinary):
                lo, hi = np.zeros(int(np.prod(sub.shape))), np.ones(int(np.prod(sub.shape)))
            elif isinstance(sub, spaces.Discrete):
                lo, hi = np.array([float(sub.start)]), np.array([float(sub.start + sub.n - 1)])
            else:
                raise TypeError(f"cannot flatten observation entry {key!r} of space {sub}")
            lows.append(lo.astype(np.float64))
            highs.append(hi.astype(np.float64))
            self.slices[key] = slice(start, start + lo.size)
            start += lo.size
        self.observation_space = spaces.Box(np.concatenate(lows), np.concatenate(highs), dtype=np.float64)

    def observation(self, observation: dict[str, Any]) -> np.ndarray:
        """(D,) float64 vector of ``observation``'s entries (D = 481 for the default scene)."""
        return np.concatenate([np.asarray(observation[k], dtype=np.float64).reshape(-1) for k in FLAT_KEYS])
