"""What ``ladybot/GraspMovingBox-v0`` observes and accepts: its spaces, bounds and checks.

:func:`observation_space` and :func:`action_space` build the Gymnasium spaces (described in
:mod:`ladybot.envs.grasp_env`); :func:`observation` turns the scene's state into an observation
dict; :func:`parse_action` and :func:`check_instruction` check what a user hands the env.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces

from ladybot.errors import LadybotError
from ladybot.sim.rules import WINDOW
from ladybot.sim.scene import Observation
from ladybot.sim.world import WORKSPACE_X, WORKSPACE_Y

N_BOXES = 3
"""Boxes in the scene (one linear, one circular, one at rest)."""
TARGET_LOW = np.array([WORKSPACE_X[0] - 0.15, WORKSPACE_Y[0] - 0.15, -0.05])
TARGET_HIGH = np.array([WORKSPACE_X[1] + 0.15, WORKSPACE_Y[1] + 0.15, 0.6])
"""Bounds of the action's cup-tip target [m]."""
JOINT_LOW = np.full(6, -np.pi)
JOINT_HIGH = np.full(6, np.pi)
"""Bounds of the action's joint goal [rad] (the URDF's limits)."""
INSTRUCTION_CHARSET = "".join(
    c for c in map(chr, (*range(0x20, 0x250), *range(0x2010, 0x2070))) if c.isprintable() or c == " "
)
"""Characters an instruction may hold: printable Latin (ASCII, accents, Latin-1 and Extended-A/B)
and general punctuation (curly quotes, dashes), so a typed or pasted sentence is accepted; the
gymnasium ``Text`` space needs a finite character set."""
MAX_INSTRUCTION = 256
"""Longest instruction text (characters)."""
POSITION_BOUND = 5.0
"""Bound of observed positions [m]: a box leaves the workspace (a scene fault) long before."""
SPEED_BOUND = 100.0
"""Bound of observed joint speeds [rad/s] (the motors are capped at pi)."""
ACTION_MODES = ("cup", "joints")


def observation_space(max_frames: int) -> spaces.Dict:
    """The observation ``Dict`` of an env whose episodes last at most ``max_frames`` frames."""
    n, w = N_BOXES, WINDOW + 1
    return spaces.Dict({
        "poses": spaces.Box(-POSITION_BOUND, POSITION_BOUND, (n, w, 3), np.float64),
        "cup": spaces.Box(-POSITION_BOUND, POSITION_BOUND, (3,), np.float64),
        "q": spaces.Box(-2 * np.pi, 2 * np.pi, (6,), np.float64),
        "dq": spaces.Box(-SPEED_BOUND, SPEED_BOUND, (6,), np.float64),
        "held": spaces.MultiBinary(n),
        "touching": spaces.MultiBinary(n),
        "frame": spaces.Discrete(max_frames + 1),
        "instruction": spaces.Text(MAX_INSTRUCTION, min_length=1, charset=INSTRUCTION_CHARSET),
    })


def action_space(action_mode: str) -> spaces.Dict:
    """The action ``Dict``: a cup-tip ``target`` (``cup``) or a joint goal ``q`` (``joints``), and ``suction``."""
    if action_mode not in ACTION_MODES:
        raise LadybotError(f"action_mode must be one of {', '.join(ACTION_MODES)}, got {action_mode!r}")
    if action_mode == "cup":
        command = {"target": spaces.Box(TARGET_LOW, TARGET_HIGH, (3,), np.float64)}
    else:
        command = {"q": spaces.Box(JOINT_LOW, JOINT_HIGH, (6,), np.float64)}
    return spaces.Dict({**command, "suction": spaces.Discrete(2)})


def observation(obs: Observation, history: np.ndarray, noise: np.ndarray, instruction: str, max_frames: int) -> dict:
    """The observation dict at the scene state ``obs``: the window of simulated box centres
    ``history`` (N, F, 3) plus the episode's ``noise`` (N, F, 3) at frames k-W..k, the arm's state,
    the held and touching boxes, the frame and the instruction."""
    k = obs.frame
    if k >= WINDOW:
        poses = history[:, k - WINDOW : k + 1] + noise[:, k - WINDOW : k + 1]
    else:  # only after a fault in the warm-up: frame 0 repeated before the start
        idx = np.clip(np.arange(k - WINDOW, k + 1), 0, None)
        poses = history[:, idx] + noise[:, idx]
    held = np.zeros(N_BOXES, np.int8)
    if obs.held is not None:
        held[obs.held] = 1
    touching = np.zeros(N_BOXES, np.int8)
    for i in obs.touching:
        touching[i] = 1
    return {
        "poses": poses, "cup": np.asarray(obs.cup, np.float64), "q": np.asarray(obs.q, np.float64),
        "dq": np.asarray(obs.dq, np.float64), "held": held, "touching": touching,
        "frame": int(min(k, max_frames)), "instruction": instruction,
    }


def check_instruction(text: Any) -> str:
    """``text`` with its white space collapsed, refused unless 1..MAX_INSTRUCTION characters of the charset."""
    if not isinstance(text, str):
        raise LadybotError(f"instruction must be text, got {type(text).__name__}")
    text = " ".join(text.split())
    if not text or len(text) > MAX_INSTRUCTION or any(c not in INSTRUCTION_CHARSET for c in text):
        raise LadybotError(f"instruction must be 1..{MAX_INSTRUCTION} printable Latin characters or punctuation, got {text!r}")
    return text


def parse_action(action: Any, key: str, low: np.ndarray, high: np.ndarray,
                 clip: bool = True) -> tuple[np.ndarray, bool, bool]:
    """(action[key] clipped to [low, high] (unless not ``clip``), suction, whether it was outside)."""
    try:
        value = np.asarray(action[key], dtype=np.float64).reshape(len(low))
        s = action["suction"]
        suction = bool(s) if type(s) is int else bool(int(np.asarray(s).reshape(())))
    except (KeyError, TypeError, ValueError, IndexError) as exc:
        raise LadybotError(f"action must be a dict with {key!r} ({len(low)},) and 'suction' 0/1 ({exc})") from None
    if all(lo <= x <= hi for lo, x, hi in zip(low.tolist(), value.tolist(), high.tolist())):  # NaN fails it
        return value, suction, False  # the usual case: a Python check is cheaper than numpy's for 3 to 6 numbers
    if not np.isfinite(value).all():
        raise LadybotError(f"action {key} must be finite, got {value}")
    return (np.clip(value, low, high) if clip else value), suction, True
