"""Closed-loop grasping of a moving box: predictor -> eq. 6/7 controller -> IK -> motors -> physics.

One episode (:func:`run_episode`): the arm waits at home until frame 50 (the first full window),
then each control step

1. builds the observed window, frames k-50..k of every box, from the box centres as simulated
   (never from the script) plus Gaussian noise (sigma per axis and frame, one draw per frame
   for the whole episode);
2. computes the eq. 6 look-ahead from the cup to the currently chosen box's observed position
   (the box chosen at the previous step; at the first step, a pass at the longest look-ahead
   picks it);
3. asks the predictor for box scores and the chosen box's position at that look-ahead;
4. steps the controller (approach from above, descend), with suction on while the cup touches
   a box (the scene seals only through the cup face), solves IK and commands the speed-limited
   motors, then steps the physics. Once a seal holds, the cup lifts straight up.

The box must be sealed by frame 399. The outcome, with a reason: ``success`` (the target held,
its centre above ``box_half_height + lift_height / 2`` and near the cup, for
:data:`HOLD_S` = 0.5 s without a break), ``wrong_pick`` (a distractor held so), ``knocked`` (the
target was knocked off its path by a contact before the grasp; the episode ends there),
``fail_pick`` (nothing held long enough: no seal by the deadline, the seal broke, or a scene
fault: IK out of reach, a box leaving the workspace, NaN physics).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

from ladybot.errors import LadybotError
from ladybot.sim.controller import (
    ControllerConfig,
    Phase,
    grasp_command,
    lookahead_frames,
    lookahead_time,
    smooth_aim,
)
from ladybot.sim.scene import Command as SceneCommand
from ladybot.sim.scene import Scene

WINDOW = 50
"""Frames of motion in a window; the observed window holds WINDOW + 1 positions."""
DEADLINE_FRAME = 399
"""Last frame at which the box may be grasped."""
OUTCOMES = ("success", "wrong_pick", "fail_pick", "knocked")
HELD_DISTANCE = 0.08
"""Largest cup-tip to box-centre distance of a held box [m]: the seal may sit anywhere on the
top face, up to the box's half-diagonal (0.073 m) from its centre."""
HOLD_S = 0.5
"""How long the lifted box must stay held above the lift check height for a grasp to count [s]."""


class Predictor(Protocol):
    """What the grasp loop needs from a predictor (LaDyNet or ground truth)."""

    def predict(self, observed: np.ndarray, lookahead_s: float) -> tuple[np.ndarray, np.ndarray]:
        """observed: (N, 51, 3) absolute observed positions of frames k-50..k [m];
        lookahead_s: look-ahead [s]. Returns scores (N,) (higher = more likely the target) and
        the chosen (top-scoring) box's predicted absolute position (3,) at k + look-ahead."""
        ...


@runtime_checkable
class FrameAware(Protocol):
    """Optional: a predictor that wants the current frame index before each ``predict``."""

    def set_frame(self, frame: int) -> None: ...


class GroundTruthPredictor:
    """The paper's "GT poses" mode: the true target, its true future position.

    positions: (N, T, 3) true trajectories; target_index: the target box. Frames past the end
    of the trajectory read its last position (the boxes stop there in the scene).
    """

    def __init__(self, positions: np.ndarray, target_index: int) -> None:
        positions = np.asarray(positions, dtype=float)
        if positions.ndim != 3 or positions.shape[2] != 3:
            raise LadybotError(f"positions must be (N, T, 3), got {positions.shape}")
        if not 0 <= target_index < positions.shape[0]:
            raise LadybotError(f"target index {target_index} outside 0..{positions.shape[0] - 1}")
        self.positions = positions
        self.target_index = int(target_index)
        self.frame = WINDOW

    def set_frame(self, frame: int) -> None:
        """Current frame k."""
        self.frame = int(frame)

    def predict(self, observed: np.ndarray, lookahead_s: float) -> tuple[np.ndarray, np.ndarray]:
        """One-hot scores (N,) on the target and its true position (3,) at k + L."""
        n, t = self.positions.shape[:2]
        scores = np.zeros(n)
        scores[self.target_index] = 1.0
        k = min(self.frame + lookahead_frames(lookahead_s), t - 1)
        return scores, self.positions[self.target_index, k].copy()


@dataclass
class EpisodeResult:
    """Outcome and per-control-step record of one episode (S control steps while approaching).

    outcome: one of OUTCOMES; reason: '' on success, else why.
    held: index of the box held at the end (None if none); grasp_frame: frame suction attached.
    frames (S,) int; scores (S, N); predicted (S, 3) predicted future of the chosen box;
    chosen (S,) int; ee (S, 3) cup tip at the step; lookahead (S,) frames;
    latency_s (S,) window + predict + controller + IK time per step;
    max_joint_speed: largest |joint velocity| seen over the whole episode [rad/s].
    """

    outcome: str
    reason: str
    target_index: int
    held: int | None
    grasp_frame: int | None
    frames: np.ndarray
    scores: np.ndarray
    predicted: np.ndarray
    chosen: np.ndarray
    ee: np.ndarray
    lookahead: np.ndarray
    latency_s: np.ndarray
    max_joint_speed: float
    sim_frames: int
    wall_s: float = field(default=0.0)


@dataclass(frozen=True)
class StepInfo:
    """What an ``on_step`` callback sees after each physics step (for figures and videos).

    frame: the frame k this step acted on (the scene is now at k + 1); scores (N,) and
    predicted (3,) are this step's prediction, None while waiting at home or lifting.
    """

    frame: int
    phase: Phase
    scores: np.ndarray | None
    predicted: np.ndarray | None


def wilson_interval(successes: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """Wilson score interval (low, high) for a binomial rate; (0, 1) when n == 0."""
    if n < 0 or not 0 <= successes <= max(n, 0):
        raise LadybotError(f"need 0 <= successes <= n, got {successes} of {n}")
    if n == 0:
        return 0.0, 1.0
    p = successes / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return max(0.0, centre - half), min(1.0, centre + half)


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


def _check_prediction(
    scores: np.ndarray, future: np.ndarray, n: int
) -> tuple[np.ndarray, np.ndarray]:
    scores = np.asarray(scores, dtype=float).reshape(-1)
    future = np.asarray(future, dtype=float).reshape(-1)
    if scores.shape != (n,) or future.shape != (3,):
        raise LadybotError(
            f"predictor must return scores ({n},) and a position (3,), got {scores.shape}, "
            f"{future.shape}"
        )
    return scores, future


def run_episode(
    positions: np.ndarray,
    target_index: int,
    predictor: Predictor,
    config: ControllerConfig | None = None,
    noise_sigma: float = 0.0,
    rng: np.random.Generator | None = None,
    *,
    scene: Scene | None = None,
    gui: bool = False,
    on_step: Callable[[Scene, StepInfo], None] | None = None,
) -> EpisodeResult:
    """Simulate one grasp episode.

    positions: (N, T, 3) true box centres [m], T >= 51; target_index: the box the instruction
    names (used only to score the outcome, never to steer); predictor: see :class:`Predictor`;
    noise_sigma: observation noise std [m]; rng: for the noise; scene: reuse a scene (reset to
    these trajectories) instead of building one; on_step: called after every physics step.
    """
    config = config or ControllerConfig()
    positions = np.asarray(positions, dtype=float)
    if positions.ndim != 3 or positions.shape[2] != 3 or positions.shape[1] <= WINDOW:
        raise LadybotError(f"positions must be (N, T > {WINDOW}, 3), got {positions.shape}")
    n, t_len = positions.shape[:2]
    if not 0 <= target_index < n:
        raise LadybotError(f"target index {target_index} outside 0..{n - 1}")
    if noise_sigma < 0 or not np.isfinite(noise_sigma):
        raise LadybotError(f"noise sigma must be >= 0, got {noise_sigma}")
    if noise_sigma > 0 and rng is None:
        raise LadybotError("noise_sigma > 0 needs an rng")
    observed_all = positions.copy()
    if noise_sigma > 0:
        observed_all += rng.normal(0.0, noise_sigma, size=positions.shape)
    deadline = min(DEADLINE_FRAME, t_len - 1)

    own_scene = scene is None
    if scene is None:
        scene = Scene(positions, gui=gui)
    else:
        scene.reset(positions)
    try:
        return _simulate(
            scene, positions, observed_all, target_index, predictor, config, deadline, on_step
        )
    finally:
        if own_scene:
            scene.close()


def _simulate(
    scene: Scene,
    positions: np.ndarray,
    observed_all: np.ndarray,
    target_index: int,
    predictor: Predictor,
    config: ControllerConfig,
    deadline: int,
    on_step: Callable[[Scene, StepInfo], None] | None,
) -> EpisodeResult:
    n = positions.shape[0]
    frames, scores_log, pred_log, chosen_log, ee_log, la_log, lat_log = [], [], [], [], [], [], []
    phase = Phase.APPROACH
    chosen: int | None = None
    lift_from: np.ndarray | None = None
    lift_command: SceneCommand | None = None
    lift_steps = 0
    prev_cmd: np.ndarray | None = None
    aim: np.ndarray | None = None  # the filtered prediction (config.aim_smoothing)
    grasp_frame: int | None = None
    fault: str | None = None
    max_speed = 0.0
    t0 = time.perf_counter()
    frame_aware = isinstance(predictor, FrameAware)
    obs = scene.observe()
    history = np.zeros_like(observed_all)  # simulated box centres, frame by frame
    noise = observed_all - positions  # the condition's noise, one draw per box, frame and axis
    history[:, 0] = obs.boxes
    hold_frames = int(round(HOLD_S / config.dt))
    min_height = config.box_half_height + 0.5 * config.lift_height
    held_for = 0
    knocked: str | None = None
    broke: str | None = None
    while True:
        k = obs.frame
        scores = future = None
        command = SceneCommand()
        if k >= WINDOW and phase is Phase.APPROACH:
            if k > deadline:
                fault = f"no box grasped by frame {deadline}"
                break
            tic = time.perf_counter()
            window = history[:, k - WINDOW : k + 1] + noise[:, k - WINDOW : k + 1]
            p_ee = obs.cup
            if frame_aware:
                predictor.set_frame(k)
            if chosen is None:
                s0, _ = _check_prediction(
                    *predictor.predict(window, config.max_lookahead_frames * config.dt), n
                )
                chosen = int(np.argmax(s0))
            t_l = lookahead_time(
                p_ee, window[chosen, -1], config.alpha,
                config.min_lookahead_frames, config.max_lookahead_frames, config.dt,
            )
            scores, future = _check_prediction(*predictor.predict(window, t_l), n)
            if int(np.argmax(scores)) != chosen:
                aim = None  # another box: its filter starts afresh
            chosen = int(np.argmax(scores))
            aim = smooth_aim(aim, future, config.aim_smoothing)
            cmd = grasp_command(phase, p_ee, aim, t_l, False, None, config, prev_cmd)
            prev_cmd = cmd.position
            # suction on while the cup touches a box; the scene seals only through the face
            command = SceneCommand(cmd.position, bool(obs.touching))
            lat_log.append(time.perf_counter() - tic)
            frames.append(k)
            scores_log.append(scores)
            pred_log.append(future)
            chosen_log.append(chosen)
            ee_log.append(p_ee)
            la_log.append(lookahead_frames(t_l, config.dt))
        elif phase is Phase.LIFT:
            if held_for >= hold_frames or lift_steps >= config.lift_frames + hold_frames:
                break
            if lift_command is None:  # straight up from where the seal formed: the same every step
                lift_command = SceneCommand(grasp_command(phase, obs.cup, lift_from, 1.0, True, lift_from, config).position, True)
            command = lift_command
            lift_steps += 1
        obs, terminated, _, info = scene.step(command)
        if scores is not None:  # this step's latency includes the IK the scene solved for it
            lat_log[-1] += info["ik_s"]
        if obs.frame < history.shape[1]:
            history[:, obs.frame] = obs.boxes
        if terminated:
            fault = info["fault"]
            break
        max_speed = max(max_speed, max(map(abs, obs.dq.tolist())))  # finite here (check_state)
        if on_step is not None:
            on_step(scene, StepInfo(k, phase, scores, future))
        if phase is Phase.APPROACH:
            if target_index in obs.knocked and obs.held is None:
                knocked = info["knocked"][target_index]
                break
            if obs.held is not None:
                phase, lift_from, grasp_frame = Phase.LIFT, obs.cup, k
        else:
            if obs.held is None:
                broke = info["seal_broke"] or "the seal broke"
                break
            p = obs.boxes[obs.held]
            d = p - obs.cup
            up = p[2] >= min_height and math.sqrt(float(d.dot(d))) <= HELD_DISTANCE  # np.linalg.norm's value
            held_for = held_for + 1 if up else 0
    held = obs.held
    outcome, reason = classify_outcome(
        held, obs.boxes, obs.cup, target_index, min_height=min_height,
        fault=fault or broke, held_s=held_for * config.dt if phase is Phase.LIFT else None,
        knocked=knocked,
    )
    sim_frames = obs.frame
    return EpisodeResult(
        outcome=outcome,
        reason=reason,
        target_index=int(target_index),
        held=held,
        grasp_frame=grasp_frame,
        frames=np.array(frames, dtype=int),
        scores=np.array(scores_log, dtype=float).reshape(-1, n),
        predicted=np.array(pred_log, dtype=float).reshape(-1, 3),
        chosen=np.array(chosen_log, dtype=int),
        ee=np.array(ee_log, dtype=float).reshape(-1, 3),
        lookahead=np.array(la_log, dtype=int),
        latency_s=np.array(lat_log, dtype=float),
        max_joint_speed=max_speed,
        sim_frames=sim_frames,
        wall_s=time.perf_counter() - t0,
    )
