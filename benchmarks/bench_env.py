"""The Gymnasium environment's cost over the bare loop, and rendering/recording, on this machine.

For the same ground-truth episodes (generated sequences at seeds 0..E-1, noise high, the
paper's controller), times:

- ``run_episode``: :func:`ladybot.sim.episode.run_episode` on one reused scene (wall per
  episode, reset included, and per simulated frame);
- ``env``: :func:`ladybot.envs.policy.rollout` of :func:`ground_truth_policy` through
  ``gymnasium.make("ladybot/GraspMovingBox-v0")`` (its checker and order wrappers included),
  reset included, per episode and per simulated frame;
- real-time factor of each (simulated seconds / wall seconds), and whether every episode's
  outcome and grasp frame agree;
- ``render``: one ``rgb_array`` image at 64x48 and 320x240 [ms];
- ``mp4_10s``: a 10 s, 24 fps MP4 (a new 64x48 image every 4 video frames), wall [s];
- with ``--evaluate S``: the GT policy through the env (:func:`ladybot.envs.evaluate.evaluate_policy`)
  on generated seeds 0..S-1 (even: linear target, odd: circular) at noise none and high,
  outcome counts per class, Wilson interval and the reasons of the failures.

    python benchmarks/bench_env.py --episodes 20 --evaluate 100 --out benchmarks/results_env.json
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

import ladybot
import ladybot.envs
from ladybot.envs.policy import ground_truth_policy, rollout
from ladybot.envs.recording import record_episode
from ladybot.sim.episode import GroundTruthPredictor, run_episode
from ladybot.sim.scene import Scene
from ladybot.sim.world import FPS


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=10)
    ap.add_argument("--evaluate", type=int, default=0, help="GT-policy seeds to score through the env")
    ap.add_argument("--out", default=None)
    a = ap.parse_args()

    env = gym.make(ladybot.envs.ENV_ID, render_mode="rgb_array")
    policy = ground_truth_policy(env)
    env.reset(seed=0)  # builds the scene once (the bare loop's scene is also built untimed)
    env_wall, env_frames, env_out = [], [], []
    for s in range(a.episodes):
        t0 = time.perf_counter()
        r = rollout(env, policy, seed=s, options={"noise": "high", "noise_seed": [s, 0]})
        env_wall.append(time.perf_counter() - t0)
        env_frames.append(env.unwrapped.frame)
        env_out.append((r["outcome"], r["grasp_frame"]))
    seqs = []
    for s in range(a.episodes):  # the same sequences, for the bare loop
        env.reset(seed=s)
        u = env.unwrapped
        seqs.append((u.positions.copy(), u.target_index))
    scene = Scene(seqs[0][0])
    ep_wall, ep_frames, ep_out = [], [], []
    try:
        for s, (pos, target) in enumerate(seqs):
            t0 = time.perf_counter()
            e = run_episode(pos, target, GroundTruthPredictor(pos, target), noise_sigma=0.01,
                            rng=np.random.default_rng([s, 0]), scene=scene)
            ep_wall.append(time.perf_counter() - t0)
            ep_frames.append(e.sim_frames)
            ep_out.append((e.outcome, e.grasp_frame))
    finally:
        scene.close()

    env.reset(seed=0)
    render = {}
    for w, h in ((64, 48), (320, 240)):
        env.unwrapped.render_size = (w, h)
        ts = []
        for _ in range(10):
            t0 = time.perf_counter()
            env.render()
            ts.append(time.perf_counter() - t0)
        render[f"{w}x{h}_ms"] = float(np.median(ts) * 1e3)
    env.close()
    rec_env = gym.make(ladybot.envs.ENV_ID, render_mode="rgb_array", render_size=(64, 48))
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        rec = record_episode(rec_env, ground_truth_policy(rec_env), Path(tmp) / "ep.mp4", seed=0, duration_s=10.0,
                             fps=24, hold=4)
        rec_wall = time.perf_counter() - t0
        rec_bytes = (Path(tmp) / "ep.mp4").stat().st_size
    rec_env.close()

    def summary(wall, frames):
        wall, frames = np.array(wall), np.array(frames)
        return {"episode_median_s": float(np.median(wall)), "per_frame_median_ms": float(np.median(wall / frames) * 1e3),
                "real_time_factor": float(frames.sum() / FPS / wall.sum())}

    res = {
        "ladybot_version": ladybot.__version__, "python": platform.python_version(), "cpus": os.cpu_count(),
        "loadavg": os.getloadavg(), "episodes": a.episodes, "noise": "high",
        "run_episode": summary(ep_wall, ep_frames), "env": summary(env_wall, env_frames),
        "outcomes_agree": ep_out == env_out, "success": sum(o == "success" for o, _ in env_out),
        "render": render,
        "mp4_10s": {"wall_s": rec_wall, "bytes": rec_bytes, "video_frames": rec["video_frames"],
                    "slowdown": rec["slowdown"], "size": [64, 48], "hold": 4},
    }
    if a.evaluate:
        res["gt_policy_eval"] = _evaluate(a.evaluate)
    print(json.dumps(res, indent=2))
    if a.out:
        Path(a.out).write_text(json.dumps(res, indent=2) + "\n")


def _evaluate(seeds: int) -> dict:
    from ladybot.envs.evaluate import evaluate_policy

    env = gym.make(ladybot.envs.ENV_ID)
    out = {}
    try:
        for noise in ("none", "high"):
            r = evaluate_policy(env, ground_truth_policy(env), seeds=range(seeds), options={"noise": noise})
            by: dict[str, dict[str, int]] = {}
            for e in r["episodes"]:
                cls = "linear" if e["seed"] % 2 == 0 else "circular"
                by.setdefault(cls, {})
                by[cls][e["outcome"]] = by[cls].get(e["outcome"], 0) + 1
            out[noise] = {"n": r["n"], "counts": r["counts"], "success_ci": r["success_ci"], "by_class": by,
                          "failures": [{"seed": e["seed"], "outcome": e["outcome"], "reason": e["reason"]}
                                       for e in r["episodes"] if e["outcome"] != "success"]}
    finally:
        env.close()
    return out


if __name__ == "__main__":
    main()
