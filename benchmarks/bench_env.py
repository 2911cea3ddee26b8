"""The Gymnasium environment's speed, and rendering/recording, on this machine.

For ground-truth episodes (generated sequences at seeds 0..E-1, noise high, the paper's
controller), ``--repeats`` times each, times:

- ``env``: what the grasp experiments run (:func:`ladybot.envs.grasp_env.make_grasp_env`, the
  unwrapped env) with :func:`ladybot.envs.policy.rollout` of the controller + GT predictor,
  reset included (wall per episode and per simulated frame, and CPU time, steadier under load);
- its real-time factor (simulated seconds / wall seconds) and the control-step latency (median
  and p99 [ms], as the experiments' ``step_latency``), and whether every repeat of an episode
  gives the same outcome and grasp frame;
- ``render``: one ``rgb_array`` image at 64x48 and 320x240 [ms];
- ``mp4_10s``: a 10 s, 24 fps MP4 (a new 64x48 image every 4 video frames), wall [s];
- with ``--evaluate S``: the GT policy through the env (:func:`ladybot.envs.evaluate.evaluate_policy`)
  on generated seeds 0..S-1 (even: linear target, odd: circular) at noise none and high,
  outcome counts per class, Wilson interval and the reasons of the failures.

    python benchmarks/bench_env.py --episodes 20 --repeats 3 --evaluate 100 --out results/env_overhead.json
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
from record import write_result

import ladybot
import ladybot.envs
from ladybot.envs.grasp_env import make_grasp_env
from ladybot.envs.policy import ground_truth_policy, rollout
from ladybot.envs.recording import record_episode
from ladybot.sim.controller import ControllerConfig
from ladybot.sim.world import FPS


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=10)
    ap.add_argument("--evaluate", type=int, default=0, help="GT-policy seeds to score through the env")
    ap.add_argument("--out", default=None, help="JSON to write, e.g. results/env_overhead.json")
    ap.add_argument("--repeats", type=int, default=1, help="runs of every episode")
    a = ap.parse_args()
    import torch

    torch.set_num_threads(1)
    env = make_grasp_env(ControllerConfig())
    policy = ground_truth_policy(env)
    seqs = []
    for s in range(a.episodes):  # the sequences, generated untimed
        env.reset(seed=s)
        seqs.append(env.unwrapped.sequence)
    runs = {"env": {"wall": [], "cpu": [], "frames": [], "lat": [], "out": []}}

    def run_env(s: int) -> None:
        c0, t0 = time.process_time(), time.perf_counter()
        # the sequence given as the experiments give theirs (no generator in the timed reset)
        r = rollout(env, policy, options={"sequence": seqs[s], "noise": "high", "noise_seed": [s, 0]})
        w = runs["env"]
        w["wall"].append(time.perf_counter() - t0)
        w["cpu"].append(time.process_time() - c0)
        w["frames"].append(env.unwrapped.frame)
        w["lat"].append(r["latency_s"])
        w["out"].append((r["outcome"], r["grasp_frame"]))

    load_before = os.getloadavg()
    for _ in range(a.repeats):
        for s in range(a.episodes):
            run_env(s)
    env.close()
    env = gym.make(ladybot.envs.ENV_ID, render_mode="rgb_array")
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

    def summary(w: dict) -> dict:
        wall, frames, lat = np.array(w["wall"]), np.array(w["frames"]), np.concatenate(w["lat"])
        cpu = np.array(w["cpu"])
        return {"episode_median_s": float(np.median(wall)), "per_frame_median_ms": float(np.median(wall / frames) * 1e3),
                "cpu_per_frame_median_ms": float(np.median(cpu / frames) * 1e3),
                "real_time_factor": float(frames.sum() / FPS / wall.sum()), "control_steps": int(lat.size),
                "step_latency_median_ms": float(np.median(lat) * 1e3),
                "step_latency_p99_ms": float(np.percentile(lat, 99) * 1e3)}

    ev = runs["env"]
    res = {
        "ladybot_version": ladybot.__version__, "python": platform.python_version(), "cpus": os.cpu_count(),
        "loadavg_before": load_before, "loadavg_after": os.getloadavg(), "episodes": a.episodes,
        "repeats": a.repeats, "noise": "high", "torch_threads": 1, "env": summary(ev),
        "repeats_agree": ev["out"] == ev["out"][: a.episodes] * a.repeats,
        "success": sum(o == "success" for o, _ in ev["out"][: a.episodes]),
        "render": render,
        "mp4_10s": {"wall_s": rec_wall, "bytes": rec_bytes, "video_frames": rec["video_frames"],
                    "slowdown": rec["slowdown"], "size": [64, 48], "hold": 4},
    }
    if a.evaluate:
        res["gt_policy_eval"] = _evaluate(a.evaluate)
    print(json.dumps(res, indent=2))
    if a.out:
        write_result(a.out, res)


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
