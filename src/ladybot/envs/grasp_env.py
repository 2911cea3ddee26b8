"""``ladybot/GraspMovingBox-v0``: grasp the moving box an instruction names, as a Gymnasium env.

The physics is :class:`ladybot.sim.scene.Scene` (belt, force-limited drives, suction seal); the
rules are the closed-loop experiment's (:mod:`ladybot.sim.episode`), so the paper's controller
run through this environment (:class:`ladybot.envs.policy.ControllerPolicy`) gives the same
outcome as :func:`ladybot.sim.episode.run_episode` on the same sequence, step for step, as
long as no target leaves the action bounds (the env clips it there, run_episode does not;
``info["action_clipped"]`` says when; tested in GT and model mode).

Episode. ``reset`` places the boxes at frame 0, the arm at home, and simulates the first
:data:`WINDOW` = 50 frames with the arm holding home and the suction off (the paper's wait for
the first full window), so the first observation already holds a full pose window. Each
``step`` applies one action and advances one physics step of 1/240 s.

Observation (``Dict``):

- ``poses`` (N, W+1, 3) float64 [m]: the observed window, box centres as simulated at frames
  k-W..k plus the condition's Gaussian noise (one draw per box, frame and axis per episode);
- ``cup`` (3,) [m]: suction-cup tip; ``q`` (6,) [rad], ``dq`` (6,) [rad/s]: joint state
  (positions bounded by +-:data:`POSITION_BOUND`, speeds by +-:data:`SPEED_BOUND`);
- ``held`` (N,) 0/1: the box the suction holds (one-hot, all 0 if none); ``touching`` (N,) 0/1:
  boxes the cup touches now;
- ``frame``: frames simulated since the reset (k);
- ``instruction``: the instruction as raw text (a :class:`gymnasium.spaces.Text` of printable
  Latin characters and punctuation (:data:`INSTRUCTION_CHARSET`), at most 256 characters; no
  embedding: a policy embeds it with the encoder it wants).

Action (``Dict``), by ``action_mode``:

- ``cup`` (default): ``target`` (3,) float64 cup-tip position [m], within :data:`TARGET_LOW` ..
  :data:`TARGET_HIGH` (the workspace + 0.15 m in x and y, -0.05..0.6 m in z; outside it is
  clipped and ``info["action_clipped"]`` says so), reached through IK (tool pointing down) and
  the speed- and acceleration-limited joint reference; an unreachable target ends the episode
  as a scene fault;
- ``joints``: ``q`` (6,) float64 joint goal [rad] in [-pi, pi] (the URDF's limits), tracked by
  the same limited reference (no IK);

and in both ``suction`` 0/1: off (release) or on (seal a box the cup face touches, or keep
holding).

Outcome (``info["outcome"]``, with ``info["reason"]``, at the last step), as in the experiments:

- ``terminated``: ``success`` (+1 reward: the target held above the lift check height
  ``box_half_height + lift_height / 2`` and within 8 cm of the cup (``HELD_DISTANCE``) for :data:`HOLD_S` = 0.5 s),
  ``wrong_pick`` (a distractor so held), ``knocked`` (the target knocked off its path by a
  contact before any grasp), ``fail_pick`` (the seal broke or the suction let go after a grasp,
  or a scene fault: IK out of reach, a box leaving the workspace, NaN physics);
- ``truncated``: the time limits, both ``fail_pick``: no box sealed by frame
  :data:`DEADLINE_FRAME` = 399 (the deadline), or a sealed box not held up for 0.5 s within
  ``lift_frames + 0.5 s`` steps of the grasp (the lift).

Reward: 1.0 on the success step, else 0. ``reset(seed, options)`` options: ``episode`` (index in
``data_dir``'s ``split``; without it a fresh sequence is generated from the seed, see
:mod:`ladybot.envs.sequences`), ``sequence`` (a :class:`ladybot.envs.sequences.Sequence` run
as given, e.g. the experiments' fresh or training-split sequences; its ``target_class`` may be 2,
the box at rest, with an ``instruction``), ``target_class`` (``linear``/``circular``; default the
episode's), ``instruction`` (text; default the target class's canonical instruction),
``noise`` (``none``/``low``/``high`` or sigma [m]; default the constructor's) and
``noise_seed`` (seed of the noise draw; default the env's seeded generator).
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ladybot.data.episodes import TARGET_CLASSES
from ladybot.envs.sequences import Sequence, from_data, generated, parse_target_class
from ladybot.errors import LadybotError
from ladybot.language.instructions import load_bags
from ladybot.sim.controller import ControllerConfig
from ladybot.sim.episode import DEADLINE_FRAME, HELD_DISTANCE, HOLD_S, WINDOW, classify_outcome
from ladybot.sim.scene import Command, Observation, Scene
from ladybot.sim.world import BOX_HALF_HEIGHT, DT, FPS, WORKSPACE_X, WORKSPACE_Y
from ladybot.windows.base import parse_noise

N_BOXES = 3
"""Boxes in the scene (one linear, one circular, one at rest)."""
TARGET_LOW = np.array([WORKSPACE_X[0] - 0.15, WORKSPACE_Y[0] - 0.15, -0.05])
TARGET_HIGH = np.array([WORKSPACE_X[1] + 0.15, WORKSPACE_Y[1] + 0.15, 0.6])
"""Bounds of the action's cup-tip target [m]."""
INSTRUCTION_CHARSET = "".join(
    c for c in map(chr, (*range(0x20, 0x250), *range(0x2010, 0x2070))) if c.isprintable() or c == " "
)
"""Characters an instruction may hold: printable Latin (ASCII, accents, Latin-1 and Extended-A/B)
and general punctuation (curly quotes, dashes), so a typed or pasted sentence is accepted; the
gymnasium ``Text`` space needs a finite character set."""
MAX_INSTRUCTION = 256
"""Longest instruction text (characters)."""
CAMERA = {"eye": (0.5, -1.0, 0.75), "target": (0.42, 0.0, 0.05), "fov": 45.0}
"""Default render view: Figure 3's, from the side of the belt, the arm on the left."""
POSITION_BOUND = 5.0
"""Bound of observed positions [m]: a box leaves the workspace (a scene fault) long before."""
SPEED_BOUND = 100.0
"""Bound of observed joint speeds [rad/s] (the motors are capped at pi)."""
ACTION_MODES = ("cup", "joints")
CUP_MAX_DISTANCE = HELD_DISTANCE
"""A held box counts as lifted only within this distance of the cup tip [m] (the experiments' rule,
:data:`ladybot.sim.episode.HELD_DISTANCE`: the seal may sit anywhere on the top face)."""
CLASS_NAMES = ("linear", "circular", "rest")
"""Motion class names of a sequence's boxes (a ``sequence`` option may target the box at rest)."""


class GraspMovingBoxEnv(gym.Env):
    """The grasp cell as a Gymnasium environment (see the module docstring).

    render_mode: None or ``rgb_array`` (``render()`` -> (H, W, 3) uint8 from the scene's camera);
    data_dir: a written table-top data set for ``options={"episode": i}`` (and the training-seed
    check of generated sequences); split: its split (default ``test``); noise: the default noise
    condition; render_size: (W, H) pixels; camera: view kwargs of
    :func:`ladybot.sim.camera.render`; lift_height [m] and lift_frames: the lift the success
    check expects (the paper controller's defaults); action_mode: ``cup`` (cup-tip targets) or
    ``joints`` (joint goals); clip_actions: clip cup targets to the action bounds (default; False
    passes them to the IK unchanged, as the paper's loop does; ``info["action_clipped"]`` then
    says a target was outside); gui: show the PyBullet GUI.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": int(FPS)}

    def __init__(
        self,
        render_mode: str | None = None,
        data_dir: str | Path | None = None,
        split: str = "test",
        noise: str | float | None = "none",
        render_size: tuple[int, int] = (160, 120),
        camera: dict | None = None,
        lift_height: float = ControllerConfig.lift_height,
        lift_frames: int = ControllerConfig.lift_frames,
        action_mode: str = "cup",
        clip_actions: bool = True,
        gui: bool = False,
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise LadybotError(f"render_mode must be None or rgb_array, got {render_mode!r}")
        if action_mode not in ACTION_MODES:
            raise LadybotError(f"action_mode must be one of {', '.join(ACTION_MODES)}, got {action_mode!r}")
        self.action_mode = action_mode
        self.clip_actions = bool(clip_actions)
        self.gui = bool(gui)
        if lift_height <= 0 or lift_frames < 1:
            raise LadybotError("lift_height > 0 and lift_frames >= 1 needed")
        self.render_mode = render_mode
        self.data_dir = None if data_dir is None else Path(data_dir)
        self.split = split
        self.noise_sigma = parse_noise(noise, 0.0)
        self.render_size = (int(render_size[0]), int(render_size[1]))
        self.camera = dict(CAMERA if camera is None else camera)
        self.lift_height = float(lift_height)
        self.lift_frames = int(lift_frames)
        self.hold_frames = int(round(HOLD_S / DT))
        self.min_height = BOX_HALF_HEIGHT + 0.5 * self.lift_height
        self.max_frames = DEADLINE_FRAME + 1 + self.lift_frames + self.hold_frames
        self._canonical = load_bags("tabletop").canonical
        n, w = N_BOXES, WINDOW + 1
        self.observation_space = spaces.Dict({
            "poses": spaces.Box(-POSITION_BOUND, POSITION_BOUND, (n, w, 3), np.float64),
            "cup": spaces.Box(-POSITION_BOUND, POSITION_BOUND, (3,), np.float64),
            "q": spaces.Box(-2 * np.pi, 2 * np.pi, (6,), np.float64),
            "dq": spaces.Box(-SPEED_BOUND, SPEED_BOUND, (6,), np.float64),
            "held": spaces.MultiBinary(n),
            "touching": spaces.MultiBinary(n),
            "frame": spaces.Discrete(self.max_frames + 1),
            "instruction": spaces.Text(MAX_INSTRUCTION, min_length=1, charset=INSTRUCTION_CHARSET),
        })
        if action_mode == "cup":
            command = {"target": spaces.Box(TARGET_LOW, TARGET_HIGH, (3,), np.float64)}
        else:
            command = {"q": spaces.Box(-np.pi, np.pi, (6,), np.float64)}
        self.action_space = spaces.Dict({**command, "suction": spaces.Discrete(2)})
        self.scene: Scene | None = None
        self.sequence: Sequence | None = None
        self.timing: dict[str, float | None] = {"ik_s": None, "observe_s": 0.0}
        """Wall times of the last reset or step [s] (kept out of ``info``, which is deterministic):
        ``ik_s`` the step's IK (None: no physics step was taken), ``observe_s`` building the
        observation, ``build_s`` (after a reset) building the physics scene (the first reset only)."""
        self._done = True

    # ----------------------------------------------------------------- episode
    @property
    def positions(self) -> np.ndarray:
        """(N, T, 3) true trajectories of the current episode [m] (for ground-truth policies)."""
        if self.sequence is None:
            raise LadybotError("call reset() first")
        return self.sequence.positions

    @property
    def frame(self) -> int:
        """Frames simulated since the reset (k)."""
        if self.scene is None:
            raise LadybotError("call reset() first")
        return int(self._obs.frame)

    @property
    def held(self) -> int | None:
        """The box the suction holds now (None if none, or before a reset)."""
        return None if self.scene is None or self.sequence is None else self._obs.held

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """New episode (see the module docstring for ``options``); returns (observation, info)."""
        super().reset(seed=seed)
        opts = dict(options or {})
        unknown = set(opts) - {"episode", "sequence", "target_class", "instruction", "noise", "noise_seed"}
        if unknown:
            raise LadybotError(f"unknown reset options: {', '.join(sorted(unknown))}")
        tc = parse_target_class(opts.get("target_class"))
        if opts.get("sequence") is not None:
            if opts.get("episode") is not None or tc is not None:
                raise LadybotError("options['sequence'] goes without 'episode' and 'target_class'")
            seq = opts["sequence"]
            if not isinstance(seq, Sequence):
                raise LadybotError(f"options['sequence'] must be a ladybot.envs.sequences.Sequence, got {type(seq).__name__}")
        elif opts.get("episode") is not None:
            if self.data_dir is None:
                raise LadybotError("options['episode'] needs the env's data_dir")
            seq = from_data(self.data_dir, int(opts["episode"]), self.split)
        else:
            s = int(seed) if seed is not None else int(self.np_random.integers(0, 2**31 - 1))
            seq = generated(s, tc, self.data_dir)
        if seq.positions.shape[0] != N_BOXES or seq.positions.shape[1] <= WINDOW:
            raise LadybotError(f"sequence {seq.source}: need ({N_BOXES}, T > {WINDOW}, 3) positions, "
                               f"got {seq.positions.shape}")
        self.sequence = seq
        self.target_class = seq.target_class if tc is None else tc
        self.target_index = seq.target_index(self.target_class)
        if not opts.get("instruction") and self.target_class >= len(TARGET_CLASSES):
            raise LadybotError(f"a {CLASS_NAMES[self.target_class]} target needs options['instruction']")
        text = opts.get("instruction") or self._canonical[TARGET_CLASSES[self.target_class]]
        self.instruction = _check_instruction(text)
        sigma = parse_noise(opts.get("noise"), self.noise_sigma)
        self.episode_noise_sigma = sigma
        rng = self.np_random if opts.get("noise_seed") is None else np.random.default_rng(opts["noise_seed"])
        pos = seq.positions
        n, t_len = pos.shape[:2]
        # one draw for the trajectory's frames (as run_episode), then the frames past its end
        noise = np.zeros((n, self.max_frames + 1, 3))
        if sigma > 0:
            # (pos + draw) - pos, not the draw itself: run_episode's rounding, so that a
            # policy sees bit for bit the window run_episode's predictor sees
            draw = (pos + rng.normal(0.0, sigma, size=pos.shape)) - pos
            noise[:, :t_len] = draw[:, : self.max_frames + 1]
            if self.max_frames + 1 > t_len:
                noise[:, t_len:] = rng.normal(0.0, sigma, size=(n, self.max_frames + 1 - t_len, 3))
        self._noise = noise
        self.deadline = min(DEADLINE_FRAME, t_len - 1)
        build_s = 0.0
        if self.scene is None:
            tic = time.perf_counter()
            self.scene = Scene(pos, gui=self.gui)  # the constructor resets to frame 0
            build_s = time.perf_counter() - tic
        else:
            self.scene.reset(pos)
        self._history = np.zeros_like(noise)
        self._grasp_frame: int | None = None
        self._lift_steps = 0
        self._held_for = 0
        self._pending: tuple[str, str, bool] | None = None
        self._done = False
        self._knocked: dict[int, str] = {}
        self._max_speed = 0.0  # largest |joint velocity| after any non-faulting step [rad/s]
        obs = self.scene.observe()
        self._history[:, 0] = obs.boxes
        for _ in range(WINDOW):  # the paper's wait at home for the first full window
            obs, terminated, _, info = self.scene.step(Command())
            self._history[:, obs.frame] = obs.boxes
            self._knocked = info["knocked"]  # the scene's own copy, fresh each step
            if terminated:
                self._pending = (*classify_outcome(None, obs.boxes, obs.cup, self.target_index,
                                                   self.min_height, fault=info["fault"]), False)
                break
            self._max_speed = max(self._max_speed, max(map(abs, obs.dq.tolist())))  # np.abs().max()'s value
            if self.target_index in obs.knocked and obs.held is None:
                self._pending = ("knocked", info["knocked"][self.target_index], False)
                break
        self._obs = obs
        tic = time.perf_counter()
        observation = self._observation(obs)
        self.timing = {"ik_s": None, "observe_s": time.perf_counter() - tic, "build_s": build_s}
        return observation, self._info(None, "", {})

    def step(self, action: dict):
        """Apply ``action`` for one physics step; returns (obs, reward, terminated, truncated, info)."""
        if self._done or self.scene is None:
            raise LadybotError("the episode is over (or never began): call reset()")
        timing = self.timing = {"ik_s": None, "observe_s": 0.0}
        if self._pending is not None:
            outcome, reason, trunc = self._pending
            return self._finish(self._obs, outcome, reason, trunc, {})
        if self.action_mode == "cup":
            target, suction, clipped = _parse_action(action, "target", TARGET_LOW, TARGET_HIGH, self.clip_actions)
        else:
            q, suction, clipped = _parse_action(action, "q", np.full(6, -np.pi), np.full(6, np.pi))
            self.scene.arm.command_joints(q)  # the joint goal; target None below keeps it
            target = None
        obs, terminated, _, info = self.scene.step(Command(target, suction))
        if obs.frame < self._history.shape[1]:
            self._history[:, obs.frame] = obs.boxes
        self._obs = obs
        self._knocked = info["knocked"]  # the scene's own copy, fresh each step
        timing["ik_s"] = info["ik_s"]
        extra = {"action_clipped": clipped, "seal_broke": info["seal_broke"], "fault": info["fault"]}
        if terminated:
            return self._finish(obs, *self._classify(obs, fault=info["fault"]), False, extra)
        self._max_speed = max(self._max_speed, max(map(abs, obs.dq.tolist())))  # np.abs().max()'s value
        if self._grasp_frame is None:
            if self.target_index in obs.knocked and obs.held is None:
                return self._finish(obs, "knocked", info["knocked"][self.target_index], False, extra)
            if obs.held is not None:
                self._grasp_frame = obs.frame - 1
            elif obs.frame > self.deadline:
                return self._finish(obs, *self._classify(obs, fault=f"no box grasped by frame {self.deadline}"),
                                    True, extra)
        else:
            self._lift_steps += 1
            if obs.held is None:
                why = info["seal_broke"] or ("the seal broke" if suction else "the suction was switched off")
                return self._finish(obs, *self._classify(obs, fault=why, lifted=True), False, extra)
            p = obs.boxes[obs.held]
            d = p - obs.cup
            up = p[2] >= self.min_height and math.sqrt(float(d.dot(d))) <= CUP_MAX_DISTANCE  # np.linalg.norm's value
            self._held_for = self._held_for + 1 if up else 0
            if self._held_for >= self.hold_frames:
                return self._finish(obs, *self._classify(obs, lifted=True), False, extra)
            if self._lift_steps >= self.lift_frames + self.hold_frames:
                return self._finish(obs, *self._classify(obs, lifted=True), True, extra)
        tic = time.perf_counter()
        observation = self._observation(obs)
        timing["observe_s"] = time.perf_counter() - tic
        return observation, 0.0, False, False, self._info(None, "", extra)

    def _classify(self, obs: Observation, fault: str | None = None, lifted: bool = False) -> tuple[str, str]:
        return classify_outcome(
            obs.held, obs.boxes, obs.cup, self.target_index, self.min_height, fault=fault,
            max_cup_distance=CUP_MAX_DISTANCE, held_s=self._held_for * DT if lifted else None,
        )

    def _finish(self, obs: Observation, outcome: str, reason: str, truncated: bool, extra: dict):
        self._done = True
        reward = 1.0 if outcome == "success" else 0.0
        return self._observation(obs), reward, not truncated, truncated, self._info(outcome, reason, extra)

    def _observation(self, obs: Observation) -> dict:
        k = obs.frame
        if k >= WINDOW:
            poses = self._history[:, k - WINDOW : k + 1] + self._noise[:, k - WINDOW : k + 1]
        else:  # only after a fault in the warm-up: frame 0 repeated before the start
            idx = np.clip(np.arange(k - WINDOW, k + 1), 0, None)
            poses = self._history[:, idx] + self._noise[:, idx]
        held = np.zeros(N_BOXES, np.int8)
        if obs.held is not None:
            held[obs.held] = 1
        touching = np.zeros(N_BOXES, np.int8)
        for i in obs.touching:
            touching[i] = 1
        return {
            "poses": poses, "cup": np.asarray(obs.cup, np.float64), "q": np.asarray(obs.q, np.float64),
            "dq": np.asarray(obs.dq, np.float64), "held": held, "touching": touching,
            "frame": int(min(k, self.max_frames)), "instruction": self.instruction,
        }

    def _info(self, outcome: str | None, reason: str, extra: dict) -> dict:
        seq = self.sequence
        return {
            "outcome": outcome, "reason": reason, "instruction": self.instruction,
            "target_index": self.target_index, "target_class": CLASS_NAMES[self.target_class],
            "sequence": seq.source, "episode_seed": seq.episode_seed, "noise_sigma_m": self.episode_noise_sigma,
            "grasp_frame": self._grasp_frame, "knocked": dict(self._knocked), "max_joint_speed": self._max_speed,
            **extra,
        }

    # ----------------------------------------------------------------- rendering, lifetime
    def render(self) -> np.ndarray | None:
        """(H, W, 3) uint8 camera image in ``rgb_array`` mode (None without a render mode)."""
        if self.render_mode is None:
            return None
        if self.scene is None:
            raise LadybotError("call reset() before render()")
        return self.scene.render(*self.render_size, **self.camera)

    def close(self) -> None:
        """Disconnect the physics (idempotent)."""
        if self.scene is not None:
            self.scene.close()
            self.scene = None
        self._done = True


def _check_instruction(text: Any) -> str:
    if not isinstance(text, str):
        raise LadybotError(f"instruction must be text, got {type(text).__name__}")
    text = " ".join(text.split())
    if not text or len(text) > MAX_INSTRUCTION or any(c not in INSTRUCTION_CHARSET for c in text):
        raise LadybotError(f"instruction must be 1..{MAX_INSTRUCTION} printable Latin characters or punctuation, got {text!r}")
    return text


def _parse_action(action: Any, key: str, low: np.ndarray, high: np.ndarray,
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
