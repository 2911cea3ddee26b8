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

With ``--against REV`` the env's timing runs side by side with the code of git revision REV
(``git archive REV`` into a temporary folder): ``--rounds`` rounds, each timing both trees in
fresh processes of this script (``--worker``, with ``PYTHONPATH`` at that tree's ``src``), in
alternating order (ABBA...), so both see the same machine and load; ``env`` then pools this
tree's rounds, ``baseline`` REV's, and ``vs_baseline`` gives new / old of each figure, pooled,
per round and the median of the rounds' ratios (steadier when other work loads the machine).

    python benchmarks/bench_env.py --episodes 20 --repeats 3 --evaluate 100 --out results/env_overhead.json
    python benchmarks/bench_env.py --episodes 10 --repeats 2 --rounds 4 --against 0b172e8 --out results/env_overhead.json
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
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

ROOT = Path(__file__).resolve().parents[1]
FIGURES = ("cpu_per_frame_median_ms", "per_frame_median_ms", "step_latency_median_ms", "step_latency_p99_ms",
           "real_time_factor")
"""The figures compared with the baseline (``vs_baseline``)."""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=10)
    ap.add_argument("--evaluate", type=int, default=0, help="GT-policy seeds to score through the env")
    ap.add_argument("--out", default=None, help="JSON to write, e.g. results/env_overhead.json")
    ap.add_argument("--repeats", type=int, default=1, help="runs of every episode")
    ap.add_argument("--against", default=None, metavar="REV", help="git revision to time side by side")
    ap.add_argument("--rounds", type=int, default=3, help="rounds of each tree with --against")
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)  # one tree's timing, raw, as JSON
    a = ap.parse_args()
    if a.worker:
        print(json.dumps(time_env(a.episodes, a.repeats)))
        return
    load_before = os.getloadavg()
    if a.against:
        runs, side = side_by_side(a.against, a.episodes, a.repeats, a.rounds)
    else:
        runs, side = time_env(a.episodes, a.repeats), None
    res = {
        "ladybot_version": ladybot.__version__, "python": platform.python_version(), "cpus": os.cpu_count(),
        "loadavg_before": load_before, "loadavg_after": os.getloadavg(), "episodes": a.episodes,
        "repeats": a.repeats, "noise": "high", "torch_threads": 1, "env": summary(runs),
        "repeats_agree": _agree(runs["out"], a.episodes),
        "success": sum(o == "success" for o, _ in runs["out"][: a.episodes]),
    }
    if side is not None:
        res.update(side)
    res["render"], res["mp4_10s"] = _render()
    if a.evaluate:
        res["gt_policy_eval"] = _evaluate(a.evaluate)
    print(json.dumps(res, indent=2))
    if a.out:
        write_result(a.out, res)


def time_env(episodes: int, repeats: int) -> dict:
    """The env's timing in this process: per episode (seeds 0..episodes-1, ``repeats`` times
    each) wall and CPU time [s], frames, the control steps' latencies [s] and (outcome, grasp frame)."""
    import torch

    torch.set_num_threads(1)
    env = make_grasp_env(ControllerConfig())
    policy = ground_truth_policy(env)
    seqs = []
    for s in range(episodes):  # the sequences, generated untimed
        env.reset(seed=s)
        seqs.append(env.unwrapped.sequence)
    w: dict = {"wall": [], "cpu": [], "frames": [], "lat": [], "out": [], "ladybot": ladybot.__file__}
    for _ in range(repeats):
        for s in range(episodes):
            c0, t0 = time.process_time(), time.perf_counter()
            # the sequence given as the experiments give theirs (no generator in the timed reset)
            r = rollout(env, policy, options={"sequence": seqs[s], "noise": "high", "noise_seed": [s, 0]})
            w["wall"].append(time.perf_counter() - t0)
            w["cpu"].append(time.process_time() - c0)
            w["frames"].append(env.unwrapped.frame)
            w["lat"].append(r["latency_s"].tolist())
            w["out"].append((r["outcome"], r["grasp_frame"]))
    env.close()
    return w


def summary(w: dict) -> dict:
    """The figures of one or more :func:`time_env` runs (their lists concatenated)."""
    wall, frames, cpu = np.array(w["wall"]), np.array(w["frames"]), np.array(w["cpu"])
    lat = np.concatenate([np.asarray(x, dtype=float) for x in w["lat"]])
    return {"episode_median_s": float(np.median(wall)), "per_frame_median_ms": float(np.median(wall / frames) * 1e3),
            "cpu_per_frame_median_ms": float(np.median(cpu / frames) * 1e3),
            "real_time_factor": float(frames.sum() / FPS / wall.sum()), "control_steps": int(lat.size),
            "step_latency_median_ms": float(np.median(lat) * 1e3),
            "step_latency_p99_ms": float(np.percentile(lat, 99) * 1e3)}


def _agree(out: list, episodes: int) -> bool:
    out = [tuple(o) for o in out]
    return out == out[:episodes] * (len(out) // episodes)


def side_by_side(rev: str, episodes: int, repeats: int, rounds: int) -> tuple[dict, dict]:
    """This tree's and revision ``rev``'s :func:`time_env` in alternating worker processes: this
    tree's pooled runs, and the ``baseline`` / ``vs_baseline`` entries of the result."""
    commit = subprocess.run(["git", "rev-parse", "--short", rev], cwd=ROOT, check=True, capture_output=True,
                            text=True).stdout.strip()
    pooled: dict[str, dict] = {"new": {}, "old": {}}
    per_round = []
    with tempfile.TemporaryDirectory() as tmp:
        archive = subprocess.run(["git", "archive", commit], cwd=ROOT, check=True, capture_output=True).stdout
        subprocess.run(["tar", "-x", "-C", tmp], input=archive, check=True)
        trees = {"new": ROOT / "src", "old": Path(tmp) / "src"}
        for r in range(rounds):
            got = {}
            for name in (("old", "new") if r % 2 == 0 else ("new", "old")):
                cmd = [sys.executable, __file__, "--worker", "--episodes", str(episodes), "--repeats", str(repeats)]
                env = {**os.environ, "PYTHONPATH": str(trees[name])}
                w = json.loads(subprocess.run(cmd, env=env, check=True, capture_output=True, text=True).stdout)
                if not w.pop("ladybot").startswith(str(trees[name])):
                    raise RuntimeError(f"the {name} worker did not import ladybot from {trees[name]}")
                got[name] = w
                for k, v in w.items():
                    pooled[name].setdefault(k, []).extend(v)
            old, new = summary(got["old"]), summary(got["new"])
            per_round.append({k: new[k] / old[k] for k in FIGURES})
    new, old = summary(pooled["new"]), summary(pooled["old"])
    side = {
        "baseline": {"commit": commit, "env": old, "repeats_agree": _agree(pooled["old"]["out"], episodes),
                     "success": sum(o == "success" for o, _ in pooled["old"]["out"][:episodes]),
                     "grasp_frames": [f for _, f in pooled["old"]["out"][:episodes]]},
        "grasp_frames": [f for _, f in pooled["new"]["out"][:episodes]],
        "vs_baseline": {"rounds": rounds, "order": "old first in even rounds, new first in odd ones",
                        "pooled": {k: new[k] / old[k] for k in FIGURES},
                        "round_median": {k: float(np.median([r[k] for r in per_round])) for k in FIGURES},
                        "per_round": per_round},
    }
    return pooled["new"], side


def _render() -> tuple[dict, dict]:
    """One rgb_array image's time [ms] at two sizes, and a 10 s MP4's."""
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
    return render, {"wall_s": rec_wall, "bytes": rec_bytes, "video_frames": rec["video_frames"],
                    "slowdown": rec["slowdown"], "size": [64, 48], "hold": 4}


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
