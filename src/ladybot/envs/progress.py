"""How far one episode of ``ladybot/GraspMovingBox-v0`` got, and when it ends, by :mod:`ladybot.sim.rules`.

:class:`GraspProgress` sees the scene's state after every physics step (the wait at home
included) and says when the episode ends, with its outcome, reason and whether it ran out of
time (truncated) rather than reaching a state (terminated). The environment
(:mod:`ladybot.envs.grasp_env`) owns the scene and the observations; this owns the rules.
"""

from __future__ import annotations

import math

from ladybot.sim.rules import HELD_DISTANCE, classify_outcome
from ladybot.sim.scene import Observation
from ladybot.sim.world import DT

End = tuple[str, str, bool]
"""(outcome, reason, truncated) of an episode that ended."""


class GraspProgress:
    """One episode's progress: target_index the box the instruction names; min_height [m] the lift
    check height; deadline the last frame a seal may form; hold_frames how long a lifted box must
    stay held; lift_frames the lift's steps before the hold. After a reset: no grasp, nothing held."""

    def __init__(self, target_index: int, min_height: float, deadline: int, hold_frames: int, lift_frames: int) -> None:
        self.target_index = target_index
        self.min_height = min_height
        self.deadline = deadline
        self.hold_frames = hold_frames
        self.lift_frames = lift_frames
        self.grasp_frame: int | None = None
        """The frame the seal formed on (None before a grasp)."""
        self.lift_steps = 0
        self.held_for = 0
        """Consecutive lift steps with the held box up and near the cup."""
        self.max_speed = 0.0
        """Largest |joint velocity| after any non-faulting step [rad/s]."""
        self.knocked: dict[int, str] = {}
        """Boxes knocked off their path so far, with why (the scene's own copy, fresh each step)."""

    def classify(self, obs: Observation, fault: str | None = None, lifted: bool = False) -> tuple[str, str]:
        """(outcome, reason) of the state ``obs`` (``lifted``: the hold time counts)."""
        return classify_outcome(
            obs.held, obs.boxes, obs.cup, self.target_index, self.min_height, fault=fault,
            max_cup_distance=HELD_DISTANCE, held_s=self.held_for * DT if lifted else None,
        )

    def waiting(self, obs: Observation, terminated: bool, info: dict) -> End | None:
        """After a step of the wait at home: a fault or a knocked target settles the outcome."""
        self.knocked = info["knocked"]
        if terminated:
            return (*classify_outcome(None, obs.boxes, obs.cup, self.target_index, self.min_height,
                                      fault=info["fault"]), False)
        self.max_speed = max(self.max_speed, max(map(abs, obs.dq.tolist())))  # np.abs().max()'s value
        if self.target_index in obs.knocked and obs.held is None:
            return "knocked", info["knocked"][self.target_index], False
        return None

    def stepped(self, obs: Observation, terminated: bool, info: dict, suction: bool) -> End | None:
        """After a step of the policy's (``suction``: the action's): the end, or None to go on."""
        self.knocked = info["knocked"]
        if terminated:
            return (*self.classify(obs, fault=info["fault"]), False)
        self.max_speed = max(self.max_speed, max(map(abs, obs.dq.tolist())))
        return self._approach_end(obs, info) if self.grasp_frame is None else self._lift_end(obs, info, suction)

    def _approach_end(self, obs: Observation, info: dict) -> End | None:
        """The target knocked, or the deadline passed with nothing sealed; notes a seal's frame."""
        if self.target_index in obs.knocked and obs.held is None:
            return "knocked", info["knocked"][self.target_index], False
        if obs.held is not None:
            self.grasp_frame = obs.frame - 1
        elif obs.frame > self.deadline:
            return (*self.classify(obs, fault=f"no box grasped by frame {self.deadline}"), True)
        return None

    def _lift_end(self, obs: Observation, info: dict, suction: bool) -> End | None:
        """The seal lost, the box held up long enough, or the lift's time out."""
        self.lift_steps += 1
        if obs.held is None:
            why = info["seal_broke"] or ("the seal broke" if suction else "the suction was switched off")
            return (*self.classify(obs, fault=why, lifted=True), False)
        p = obs.boxes[obs.held]
        d = p - obs.cup
        up = p[2] >= self.min_height and math.sqrt(float(d.dot(d))) <= HELD_DISTANCE  # np.linalg.norm's value
        self.held_for = self.held_for + 1 if up else 0
        if self.held_for >= self.hold_frames:
            return (*self.classify(obs, lifted=True), False)
        if self.lift_steps >= self.lift_frames + self.hold_frames:
            return (*self.classify(obs, lifted=True), True)
        return None
