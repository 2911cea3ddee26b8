"""``ladybot tune grasp``: the controller's alpha, beta, descent funnel and aim smoothing, chosen on training data.

The grid runs the closed loop (each episode through ``ladybot/GraspMovingBox-v0``) on episodes
of the data folder's **training split only** (the
first ``episodes`` per target class, in file order), so no test sequence ever informs a choice,
and needs no trained model: the predictor is the ground truth (true target, true future) with
its predicted position perturbed by N(0, sigma) per axis and control step (``noise``, default
the high condition's sigma = 1 cm). With exact predictions every grid point grasps everything,
so the choice would only reward speed; a learned predictor's output jitters by about a
centimetre per step, which is what makes a narrow descent funnel or a long lead fail. Every
grid point's counts are written with the choice.

A grasp counts as a success only if every joint stayed within the UR5's 180 deg/s
(``JOINT_SPEED_LIMIT``) over the episode: a hard touch-down shows as a one-frame spike of
wrist 1's speed at contact, and such an episode is counted as ``over_speed``.

Choice rule: the most successes over all tuned episodes; ties broken by the mean successes of
the point's grid neighbours (one step in one parameter: a point inside a plateau, not on its
edge, is the one that survives a predictor a little worse than the tuning one), then by the
smallest median grasp frame, then by the grid order. (This tie-break was set after a first
8-episode grid tied three points at 16/16, one of them on the grid's corner.)

The committed defaults of :class:`~ladybot.sim.controller.ControllerConfig` equal the output of
``ladybot tune grasp --data <the default 120-episode data set> --episodes 48`` (every training
episode; ``results/tune_grasp.json``).
"""

from __future__ import annotations

import itertools
import json
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np

from ladybot.data.episodes import TARGET_CLASSES, load_split, read_meta
from ladybot.envs.grasp_env import make_grasp_env
from ladybot.envs.policy import ControllerPolicy, EnvGroundTruth, rollout
from ladybot.envs.sequences import Sequence
from ladybot.errors import LadybotError
from ladybot.io import check_output_path, write_text
from ladybot.language.instructions import load_bags
from ladybot.sim.arm import JOINT_SPEED_LIMIT, SYNCHRONISED_REFERENCE
from ladybot.sim.controller import ControllerConfig

ALPHAS = (0.25, 0.5, 1.0)
"""eq. 6 gains tried [s/m]."""
BETAS = (0.02, 0.05, 0.1)
"""eq. 7 gains tried [s]."""
FUNNELS = ((0.012, 0.06), (0.025, 0.08))
"""(descend_radius, funnel_radius) pairs tried [m]."""
SMOOTHINGS = (0.0, 0.5, 0.8, 0.9)
"""aim_smoothing values tried (the exponential filter of the prediction over control steps)."""
TUNED = ("alpha", "beta", "descend_radius", "funnel_radius", "aim_smoothing")
"""The ControllerConfig fields the grid chooses."""


class PerturbedGroundTruth:
    """The env's ground truth (:class:`~ladybot.envs.policy.EnvGroundTruth`: the true target and
    its true future position) plus N(0, sigma) [m] per axis and call."""

    def __init__(self, env: object, sigma: float, rng: np.random.Generator) -> None:
        self.gt = EnvGroundTruth(env)
        self.sigma = float(sigma)
        self.rng = rng

    def reset(self) -> None:
        """Read the episode's trajectories and target (after the env's reset)."""
        self.gt.reset()

    def set_frame(self, frame: int) -> None:
        self.gt.set_frame(frame)

    def predict(self, observed: np.ndarray, lookahead_s: float) -> tuple[np.ndarray, np.ndarray]:
        scores, future = self.gt.predict(observed, lookahead_s)
        return scores, future + self.rng.normal(0.0, self.sigma, 3)


def _training_sequences(data_dir: str | Path, episodes: int) -> list[tuple[str, Sequence]]:
    """(class, the env's sequence) of the first ``episodes`` per class."""
    from ladybot.experiments.grasp import check_episodes, sequence_of

    train = load_split(data_dir, "train")
    check_episodes(train, f"{data_dir}/train.npz")
    out = []
    for ci, cls in enumerate(TARGET_CLASSES):
        idx = np.flatnonzero(train.target_class == ci)[:episodes]
        if len(idx) < episodes:
            raise LadybotError(f"{data_dir}: the training split has {len(idx)} {cls} episodes, {episodes} asked")
        out += [(cls, sequence_of(train, int(i), ci, f"train:{int(i)}")) for i in idx]
    return out


def neighbour_mean(grid: list[dict], row: dict) -> float:
    """Mean successes of the rows one grid step from ``row`` in one parameter (by ``index``)."""
    near = [r["successes"] for r in grid
            if sum(abs(a - b) for a, b in zip(r["index"], row["index"], strict=True)) == 1]
    return float(np.mean(near)) if near else float(row["successes"])


def choose(grid: list[dict]) -> dict:
    """The grid row the module's choice rule picks (rows need successes, index, order and
    grasp_frame_median)."""
    if not grid:
        raise LadybotError("empty tuning grid")
    big = float("inf")

    def key(r: dict) -> tuple:
        frame = r["grasp_frame_median"] if r["grasp_frame_median"] is not None else big
        return -r["successes"], -neighbour_mean(grid, r), frame, r["order"]

    return min(grid, key=key)


def tune_grasp(
    data_dir: str | Path,
    out: str | Path | None = None,
    *,
    episodes: int = 16,
    alphas: tuple[float, ...] = ALPHAS,
    betas: tuple[float, ...] = BETAS,
    funnels: tuple[tuple[float, float], ...] = FUNNELS,
    smoothings: tuple[float, ...] = SMOOTHINGS,
    noise: float = 0.01,
    seed: int = 0,
    progress: bool = False,
) -> dict:
    """Run the grid on ``episodes`` training episodes per class; write and return
    ``{"grid": [...], "choice": {...}, "config": {...}}`` (``out``: JSON path, optional)."""
    if noise < 0 or not np.isfinite(noise):
        raise LadybotError(f"tuning noise must be >= 0 m, got {noise}")
    if episodes < 1:
        raise LadybotError(f"need at least 1 tuning episode per class, got {episodes}")
    if out is not None:  # a folder or an unwritable place is refused before the grid runs
        out = check_output_path(out, "tuning result")
    meta = read_meta(data_dir)
    seqs = _training_sequences(data_dir, episodes)
    base = ControllerConfig()
    grid = []
    canonical = load_bags("tabletop").canonical
    env = make_grasp_env(base)  # the tuned parameters leave the lift (the env's success check) alone
    try:
        points = itertools.product(enumerate(alphas), enumerate(betas), enumerate(funnels), enumerate(smoothings))
        for order, ((ia, a), (ib, b), (jf, (dr, fr)), (js, sm)) in enumerate(points):
            cfg = replace(base, alpha=a, beta=b, descend_radius=dr, funnel_radius=fr, aim_smoothing=sm)
            counts: dict[str, dict[str, int]] = {c: {} for c in TARGET_CLASSES}
            frames = []
            for j, (cls, seq) in enumerate(seqs):
                pred = PerturbedGroundTruth(env, noise, np.random.default_rng([seed, j]))
                r = rollout(env, ControllerPolicy(pred, cfg), options={"sequence": seq, "instruction": canonical[cls]})
                outcome = r["outcome"]
                if outcome == "success" and r["max_joint_speed"] > JOINT_SPEED_LIMIT:
                    outcome = "over_speed"  # grasped, but some joint went past 180 deg/s
                counts[cls][outcome] = counts[cls].get(outcome, 0) + 1
                if r["grasp_frame"] is not None:
                    frames.append(r["grasp_frame"])
            successes = sum(c.get("success", 0) for c in counts.values())
            grid.append({"order": order, "index": [ia, ib, jf, js], "alpha": a, "beta": b, "descend_radius": dr,
                         "funnel_radius": fr, "aim_smoothing": sm,
                         "successes": successes, "episodes": len(seqs), "counts": counts,
                         "grasp_frame_median": float(np.median(frames)) if frames else None})
            if progress:
                print(f"alpha {a} beta {b} funnel ({dr}, {fr}) smoothing {sm}: {successes}/{len(seqs)}", flush=True)
    finally:
        env.close()
    for r in grid:
        r["neighbour_mean"] = neighbour_mean(grid, r)
    best = choose(grid)
    res = {
        "grid": grid,
        "choice": {k: best[k] for k in TUNED},
        "config": {"data": str(data_dir), "data_hash": meta["hash"], "split": "train",
                   "episodes_per_class": episodes, "mode": "gt+prediction noise", "prediction_noise_m": noise,
                   "seed": seed, "base_controller": asdict(base),
                   "arm_reference": "synchronised" if SYNCHRONISED_REFERENCE else "per joint",
                   "success": "target held after the lift with every joint within JOINT_SPEED_LIMIT "
                              f"({JOINT_SPEED_LIMIT:.4f} rad/s) over the episode (else over_speed)",
                   "rule": "most successes, then mean successes of the grid neighbours, then smallest "
                           "median grasp frame, then grid order"},
    }
    if out is not None:
        write_text(out, json.dumps(res, indent=2) + "\n")
    return res
