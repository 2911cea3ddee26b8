"""Gymnasium environments. ``import ladybot.envs`` registers ``ladybot/GraspMovingBox-v0``::

    import gymnasium as gym
    import ladybot.envs  # noqa: F401

    env = gym.make("ladybot/GraspMovingBox-v0", render_mode="rgb_array", noise="low")
    obs, info = env.reset(seed=0)

See :mod:`ladybot.envs.grasp_env` (spaces, rules), :mod:`ladybot.envs.policy` (the paper's
controller as a policy, ``rollout``), :mod:`ladybot.envs.evaluate` (outcome rates of any
policy), :mod:`ladybot.envs.recording` (MP4/GIF through the env) and
:class:`FlattenObservation` (:mod:`ladybot.envs.flatten`: one float64 ``Box`` for RL libraries).
"""

from __future__ import annotations

import gymnasium as gym

from ladybot.envs.flatten import FlattenObservation

ENV_ID = "ladybot/GraspMovingBox-v0"

if ENV_ID not in gym.registry:
    gym.register(id=ENV_ID, entry_point="ladybot.envs.grasp_env:GraspMovingBoxEnv")

__all__ = ["ENV_ID", "FlattenObservation"]
