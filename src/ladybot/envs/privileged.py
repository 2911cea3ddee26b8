"""Harness side, privileged: the paper's "GT poses" mode, which reads the episode's truth.

The ground-truth predictor knows the target box and its true future; a real robot knows neither.
It is the evaluation harness's reference (:func:`ladybot.envs.policy.ground_truth_policy` drives
the paper's controller with it), not a policy under test: it reads
:meth:`ladybot.envs.grasp_env.GraspMovingBoxEnv.episode_truth`, which only the harness calls (a
user's ``--policy`` is built from the env's spaces alone, :func:`ladybot.envs.policy.make_user_policy`).
Every reader of the truth is here, so a grep for ``episode_truth`` finds the privileged code.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ladybot.errors import LadybotError
from ladybot.sim.controller import lookahead_frames


class EnvGroundTruth:
    """The paper's "GT poses" predictor read from an env: the true target, its true future.

    env: the environment (wrapped or not); each ``reset()`` (the policy calls it at the first
    step of an episode) reads the current episode's truth (trajectories (N, T, 3), target box).
    Frames past the end of the trajectory read its last position (the boxes stop there).
    """

    def __init__(self, env: Any) -> None:
        self.env = env.unwrapped
        self.positions: np.ndarray | None = None
        self.target_index = 0
        self.frame = 0

    def reset(self) -> None:
        """Read the current episode's trajectories and target from the env's truth."""
        truth = self.env.episode_truth()
        self.positions = np.asarray(truth.positions, dtype=float)
        self.target_index = int(truth.target_index)
        self.frame = 0

    def set_frame(self, frame: int) -> None:
        """Current frame k."""
        self.frame = int(frame)

    def predict(self, observed: np.ndarray, lookahead_s: float) -> tuple[np.ndarray, np.ndarray]:
        """One-hot scores (N,) on the target and its true position (3,) at k + look-ahead."""
        if self.positions is None:
            raise LadybotError("EnvGroundTruth: reset() after env.reset() first")
        n, t = self.positions.shape[:2]
        scores = np.zeros(n)
        scores[self.target_index] = 1.0
        k = min(self.frame + lookahead_frames(lookahead_s), t - 1)
        return scores, self.positions[self.target_index, k].copy()

