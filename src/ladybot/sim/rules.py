"""The rules of one grasp episode, shared by the environment and the experiments that score it.

The arm waits at home for the first full window (:data:`WINDOW` frames of motion); the box must
be sealed by :data:`DEADLINE_FRAME`. The outcome, with a reason (:func:`classify_outcome`):
``success`` (the target held, its centre above ``box_half_height + lift_height / 2`` and within
:data:`HELD_DISTANCE` of the cup, for :data:`HOLD_S` = 0.5 s without a break), ``wrong_pick`` (a
distractor held so), ``knocked`` (the target knocked off its path by a contact before the grasp),
``fail_pick`` (nothing held long enough: no seal by the deadline, the seal broke, or a scene
fault: IK out of reach, a box leaving the workspace, NaN physics). The closed loop that applies
them step by step is the Gymnasium environment (:mod:`ladybot.envs.grasp_env`).
"""

from __future__ import annotations

import numpy as np

from ladybot.windows.base import TABLETOP_WINDOW

WINDOW = TABLETOP_WINDOW.window
"""Frames of motion in a window (50); the observed window holds WINDOW + 1 positions."""
DEADLINE_FRAME = 399
"""Last frame at which the box may be grasped."""
OUTCOMES = ("success", "wrong_pick", "fail_pick", "knocked")
HELD_DISTANCE = 0.08
"""Largest cup-tip to box-centre distance of a held box [m]: the seal may sit anywhere on the
top face, up to the box's half-diagonal (0.073 m) from its centre."""
HOLD_S = 0.5
"""How long the lifted box must stay held above the lift check height for a grasp to count [s]."""


def classify_outcome(
    held: int | None,
    box_positions: np.ndarray,
    cup_tip: np.ndarray,
    target_index: int,
    min_height: float,
    fault: str | None = None,
    max_cup_distance: float = HELD_DISTANCE,
    held_s: float | None = None,
    knocked: str | None = None,
) -> tuple[str, str]:
    """(outcome, reason) from the state after the lift.

    held: box attached to the suction (None if none); box_positions (N, 3) centres;
    cup_tip (3,); a box counts as held only if attached, its centre above ``min_height`` and
    within ``max_cup_distance`` of the cup tip, and (when ``held_s`` is given) for at least
    :data:`HOLD_S` seconds. ``fault`` (a scene fault message) makes it a fail pick whatever is
    held; ``knocked`` (why the target was knocked off its path) makes it ``knocked``.
    """
    if knocked:
        return "knocked", knocked
    if fault:
        return "fail_pick", fault
    if held is None:
        return "fail_pick", "nothing attached to the suction"
    p = np.asarray(box_positions, dtype=float)[held]
    if p[2] < min_height:
        return "fail_pick", f"box {held} attached but at z = {p[2]:.3f} m after the lift"
    dist = float(np.linalg.norm(p - np.asarray(cup_tip, dtype=float)))
    if dist > max_cup_distance:
        return "fail_pick", f"box {held} {dist:.3f} m from the cup after the lift"
    if held_s is not None and held_s < HOLD_S - 1e-9:
        return "fail_pick", f"box {held} held above the lift height for only {held_s:.2f} s"
    if held == target_index:
        return "success", ""
    return "wrong_pick", f"held box {held}, target was {target_index}"
