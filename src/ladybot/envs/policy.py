"""The paper's controller with any closed-loop predictor as a Gymnasium policy (obs -> action).

At each control step :class:`ControllerPolicy` asks the predictor for box scores and the chosen
box's position at the eq. 6 look-ahead (at the first step, a pass at the longest look-ahead picks the box), take the
eq. 7 step towards the approach aim (``ladybot.sim.controller.grasp_command``), suction on while
the cup touches a box; once the observation says a box is held, lift straight up with suction
on. Call ``reset()`` after every ``env.reset()``.

Predictors: anything with ``predict(observed (N, W+1, 3), lookahead_s) -> (scores (N,),
position (3,))`` (the closed-loop predictor protocol; ``reset()`` and ``set_frame(k)`` are called
when present), or a factory ``instruction text -> predictor`` (one predictor per instruction,
cached), e.g. :func:`ladynet_policy`. The policy's actions are the env's normalised actions
(:func:`ladybot.envs.spaces.to_normalised` of the controller's cup-tip target in metres). The
paper's "GT poses" mode (:func:`ground_truth_policy`) is the harness's reference: its predictor
reads the episode's truth and lives apart (:mod:`ladybot.envs.privileged`). A user's own policy is any callable ``obs -> action``;
:func:`rollout` runs one episode of either (the grasp experiments run every sequence through
it), and :func:`load_policy_factory` reads ``ladybot grasp --policy package.module:make_policy``;
:func:`make_user_policy` builds the policy from the env's spaces only (never the env).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any, Protocol, runtime_checkable

import numpy as np

from ladybot.envs.privileged import EnvGroundTruth
from ladybot.envs.spaces import to_normalised
from ladybot.errors import LadybotError
from ladybot.predictors.base import ClosedLoopPredictor as Predictor
from ladybot.sim.controller import (
    ControllerConfig,
    Phase,
    grasp_command,
    lookahead_time,
    smooth_aim,
)

Policy = Callable[[dict], dict]
"""A Gymnasium policy for ``ladybot/GraspMovingBox-v0``: observation dict -> action dict."""


@runtime_checkable
class FrameAware(Protocol):
    """Optional: a predictor that wants the current frame index before each ``predict``."""

    def set_frame(self, frame: int) -> None: ...


class ControllerPolicy:
    """The eq. 6/7 controller driven by ``predictor`` (or a factory per instruction text).

    config: controller parameters (its lift must be the env's: same ``lift_height``).
    After each call, ``scores`` (N,), ``predicted`` (3,) and ``lookahead_s`` hold the step's
    prediction and its look-ahead [s] (None while lifting), for figures, videos and benchmarks;
    ``command`` the cup-tip target [m] it sent (normalised in the action) and ``clipped`` the
    number of steps of the episode whose target lay outside the action space's workspace (clipped
    to it: the env refuses actions outside its space).
    """

    def __init__(self, predictor: Predictor | Callable[[str], Predictor], config: ControllerConfig | None = None) -> None:
        self.config = config or ControllerConfig()
        if hasattr(predictor, "predict"):
            self._fixed: Predictor | None = predictor
            self._factory = None
        elif callable(predictor):
            self._fixed, self._factory = None, predictor
        else:
            raise LadybotError("predictor must have predict(observed, lookahead_s) or be a factory text -> predictor")
        self._cache: dict[str, Predictor] = {}
        self.predictor: Predictor | None = self._fixed
        self.reset()

    def reset(self) -> None:
        """Start a new episode (and reset the predictor if it has state)."""
        self.phase = Phase.APPROACH
        self.chosen: int | None = None
        self.prev_command: np.ndarray | None = None
        self.aim: np.ndarray | None = None  # the filtered prediction (config.aim_smoothing)
        self.lift_from: np.ndarray | None = None
        self.scores: np.ndarray | None = None
        self.predicted: np.ndarray | None = None
        self.lookahead_s: float | None = None
        self.home: np.ndarray | None = None  # the cup at the episode's first step
        self.command: np.ndarray | None = None
        self.clipped = 0
        self._reset_pending = True

    def _action(self, target: np.ndarray, suction: int) -> dict:
        """The env's action for the cup-tip ``target`` [m]: normalised, clipped to the space."""
        self.command = target
        u, clipped = to_normalised("cup", target)
        self.clipped += clipped
        return {"target": u, "suction": suction}

    def _predictor_for(self, instruction: str) -> Predictor:
        if self._fixed is not None:
            return self._fixed
        if instruction not in self._cache:
            self._cache[instruction] = self._factory(instruction)
        return self._cache[instruction]

    def __call__(self, obs: dict) -> dict:
        """One control step: observation dict -> ``{"target": (3,) in [-1, 1], "suction": 0/1}``."""
        cfg = self.config
        p_ee = np.asarray(obs["cup"], dtype=float)
        if self.phase is Phase.APPROACH and any_set(obs["held"]):
            self.phase, self.lift_from = Phase.LIFT, p_ee.copy()
            # straight up from where the seal formed: the same target at every lift step
            self._lift_target = grasp_command(Phase.LIFT, p_ee, self.lift_from, 1.0, True, self.lift_from, cfg).position
        if self.phase is Phase.LIFT:
            self.scores = self.predicted = self.lookahead_s = None
            return self._action(self._lift_target.copy(), 1)
        if self.home is None:
            self.home = p_ee.copy()
        pred = self._predictor_for(str(obs["instruction"]))
        if getattr(pred, "refused", False):  # a refused instruction (grounded run): stay at home, no suction
            self.predictor, self.scores, self.predicted, self.lookahead_s = pred, None, None, None
            return self._action(self.home.copy(), 0)
        if self._reset_pending:
            if hasattr(pred, "reset"):
                pred.reset()
            self._frame_aware = isinstance(pred, FrameAware)  # once per episode: a Protocol check is slow
            self._reset_pending = False
        self.predictor = pred
        window = np.asarray(obs["poses"], dtype=float)
        n = window.shape[0]
        if self._frame_aware:
            pred.set_frame(int(obs["frame"]))
        if self.chosen is None:
            s0, _ = _checked(pred.predict(window, cfg.max_lookahead_frames * cfg.dt), n)
            self.chosen = int(np.argmax(s0))
        t_l = lookahead_time(p_ee, window[self.chosen, -1], cfg.alpha, cfg.min_lookahead_frames,
                             cfg.max_lookahead_frames, cfg.dt)
        scores, future = _checked(pred.predict(window, t_l), n)
        best = int(np.argmax(scores))
        if best != self.chosen:
            self.aim = None  # another box: its filter starts afresh
        self.chosen = best
        self.aim = smooth_aim(self.aim, future, cfg.aim_smoothing)
        cmd = grasp_command(Phase.APPROACH, p_ee, self.aim, t_l, False, None, cfg, self.prev_command)
        self.prev_command = cmd.position
        self.scores, self.predicted, self.lookahead_s = scores, future, t_l
        return self._action(cmd.position, int(any_set(obs["touching"])))


def ground_truth_policy(env: Any, config: ControllerConfig | None = None) -> ControllerPolicy:
    """The controller with the ground-truth predictor of ``env`` (the paper's GT mode): the
    harness's reference, privileged (it reads the episode's truth, see
    :mod:`ladybot.envs.privileged`); never a policy under test."""
    return ControllerPolicy(EnvGroundTruth(env), config)


def ladynet_policy(loaded_run: Any, config: ControllerConfig | None = None) -> ControllerPolicy:
    """The controller with LaDyNet from a loaded table-top run, one predictor per instruction
    (each embeds its instruction once)."""
    from ladybot.predictors.ladynet import LaDyNetPredictor

    return ControllerPolicy(lambda text: LaDyNetPredictor(loaded_run, text), config)


def rollout(
    env: Any, policy: Policy, *, seed: int | None = None, options: dict | None = None,
    on_step: Callable[[Any, dict, dict], None] | None = None,
) -> dict:
    """Run one episode of ``policy`` in ``env``; returns the last info plus ``steps``, ``return``,
    ``terminated``, ``truncated``, ``held`` (the box held at the end, None if none),
    ``sim_frames`` (frames simulated since the reset), ``wall_s`` (the whole episode, reset
    included, building the physics scene at an env's first reset not [s]) and ``latency_s``
    (S,): per control step before the grasp (each step whose observation holds no box), the env
    building that observation + the policy + the step's IK [s].
    ``policy.reset()`` is called after ``env.reset`` when it exists; ``on_step(env, obs, info)``
    after the reset and after every step. The harness's record adds ``sequence`` (where the
    episode came from, from the env's :meth:`~ladybot.envs.grasp_env.GraspMovingBoxEnv.episode_truth`;
    the policy never sees it)."""
    tic0 = time.perf_counter()
    base = env.unwrapped
    obs, info = env.reset(seed=seed, options=options)
    timing = getattr(base, "timing", {})  # the ladybot env's step timings (another env: none)
    build_s = timing.get("build_s") or 0.0
    if hasattr(policy, "reset"):
        policy.reset()
    if on_step is not None:
        on_step(env, obs, info)
    total, steps, latency = 0.0, 0, []
    while True:
        approaching = getattr(base, "held", None) is None  # the env's state: any observation wrapper works
        tic = time.perf_counter()
        action = policy(obs)
        spent = time.perf_counter() - tic + (timing.get("observe_s") or 0.0)
        obs, reward, terminated, truncated, info = env.step(action)
        timing = getattr(base, "timing", {})
        if approaching and timing.get("ik_s") is not None:  # a step the physics took (not an outcome settled at the reset)
            latency.append(spent + timing["ik_s"])
        total += float(reward)
        steps += 1
        if on_step is not None:
            on_step(env, obs, info)
        if terminated or truncated:
            truth = base.episode_truth() if hasattr(base, "episode_truth") else None
            return {**info, "sequence": None if truth is None else truth.source,
                    "steps": steps, "return": total, "terminated": bool(terminated),
                    "truncated": bool(truncated), "held": getattr(base, "held", None),
                    "sim_frames": int(getattr(base, "frame", steps)), "wall_s": time.perf_counter() - tic0 - build_s,
                    "latency_s": np.array(latency, dtype=float)}


def load_policy_factory(spec: str) -> Callable[[Any], Policy]:
    """``package.module:callable`` -> the callable, a policy factory ``make_policy(observation_space,
    action_space) -> policy`` (a policy: observation dict -> action dict, optionally with ``reset()``). A spec that names no
    importable module or no callable is a :class:`~ladybot.errors.LadybotError`."""
    import importlib

    module_name, sep, attr = str(spec).partition(":")
    if not sep or not module_name or not attr:
        raise LadybotError(f"--policy must be package.module:callable, got {spec!r}")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise LadybotError(f"policy module {module_name!r} cannot be imported ({exc})") from None
    obj: Any = module
    for part in attr.split("."):
        if not hasattr(obj, part):
            raise LadybotError(f"policy {spec!r}: {module_name} has no {attr!r}")
        obj = getattr(obj, part)
    if not callable(obj):
        raise LadybotError(f"policy {spec!r} is not callable (need make_policy(observation_space, action_space) -> policy)")
    return obj


def make_user_policy(factory: Callable[[Any, Any], Policy], env: Any, spec: str = "policy") -> Policy:
    """``factory(observation_space, action_space)`` with ``env``'s spaces (never the env itself),
    checked to be a callable policy (obs -> action)."""
    policy = factory(env.observation_space, env.action_space)
    if not callable(policy):
        raise LadybotError(f"{spec}: make_policy(observation_space, action_space) must return a callable obs -> "
                           f"action, got {type(policy).__name__}")
    return policy


def any_set(flags: Any) -> bool:
    """Whether any entry of a 0/1 vector (the observation's ``held``, ``touching``) is set; for
    3 entries a Python check is several times cheaper than ``ndarray.any()``."""
    return any(np.asarray(flags).tolist())


def _checked(pred: tuple[np.ndarray, np.ndarray], n: int) -> tuple[np.ndarray, np.ndarray]:
    scores = np.asarray(pred[0], dtype=float).reshape(-1)
    future = np.asarray(pred[1], dtype=float).reshape(-1)
    if scores.shape != (n,) or future.shape != (3,):
        raise LadybotError(f"predictor must return scores ({n},) and a position (3,), got {scores.shape}, {future.shape}")
    return scores, future

