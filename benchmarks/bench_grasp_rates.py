"""Grasp success rates over many unseen sequences per cell, with every failure's reason.

    python benchmarks/bench_grasp_rates.py --run runs/bag --data data/tt --sequences 100 \
        --gt --out results/grasp_rates_bag.json

One cell is (mode, noise, class) with the class's canonical instruction: GT mode (``--gt``, noise
none) and model mode at noise none / low / high (``--noises``). Each cell is
``grasp_experiment(run, data, mode=..., noise=..., sequences=N)``, the same call as
``ladybot grasp --run RUN --data DATA --sequences N --noise LEVEL --json``. The JSON holds,
per cell, n, successes, the Wilson 95 % interval, the outcome counts, the failure reasons
counted (numbers stripped so that alike reasons group), each failed sequence (episode,
seed, outcome, reason, grasp frame), and how many sequences saw a joint faster than the UR5's
180 deg/s (``over_joint_speed``; a hard touch-down shows as a one-frame spike at contact). A rate is a count: no timing here.

``--jitter N`` also measures, on the first N **training** episodes per class (so it may inform
the tuning noise of ``ladybot tune grasp``), the model's closed-loop prediction error against
the true future position, per horizontal axis: its std and its step-to-step part
(std of consecutive differences / sqrt 2, the white jitter a per-step filter can remove).
"""

from __future__ import annotations

import argparse
import os
import re
import sys
import time
from collections import Counter
from dataclasses import asdict, fields

from record import write_result

from ladybot.experiments.grasp import grasp_experiment
from ladybot.sim.arm import JOINT_SPEED_LIMIT
from ladybot.sim.controller import ControllerConfig


def reason_kind(reason: str) -> str:
    """A failure reason with its numbers replaced by '#', so that alike reasons count together."""
    return re.sub(r"-?\d+(\.\d+)?", "#", reason)


def cell(run: str | None, data: str, mode: str, noise: str, sequences: int, seed: int,
         config: ControllerConfig, workers: int = 1) -> list[dict]:
    """One (mode, noise) over the canonical instructions: a summary per class (``workers``
    processes: the same records, faster)."""
    res = grasp_experiment(run, data, mode=mode, noise=noise, sequences=sequences, seed=seed,
                           progress=False, config=config, workers=workers)
    out = []
    for row in res["rows"]:
        eps = [e for e in res["episodes"] if e["class"] == row["class"]]
        bad = [e for e in eps if e["outcome"] != "success"]
        out.append({
            "mode": mode, "noise": row["noise"], "class": row["class"], "instruction": row["instruction"],
            "n": row["sequences"], "successes": row["counts"]["success"], "success": row["success"],
            "success_ci": row["success_ci"], "counts": row["counts"],
            "over_joint_speed": sum(e["max_joint_speed"] > JOINT_SPEED_LIMIT for e in eps),
            "max_joint_speed": max((e["max_joint_speed"] for e in eps), default=0.0),
            "reasons": dict(Counter(f"{e['outcome']}: {reason_kind(e['reason'])}" for e in bad)),
            "failures": [{k: e[k] for k in ("episode", "episode_seed", "outcome", "reason", "grasp_frame")}
                         for e in bad],
        })
    return out


def jitter(run: str, data: str, episodes: int, noises: list[str], seed: int) -> list[dict]:
    """Closed-loop prediction error of ``run`` on training episodes (see the module docstring)."""
    import numpy as np

    from ladybot.data.episodes import TARGET_CLASSES, load_split
    from ladybot.envs.grasp_env import make_grasp_env
    from ladybot.envs.policy import ControllerPolicy, rollout
    from ladybot.experiments.grasp import default_instructions, sequence_of
    from ladybot.predictors.ladynet import LaDyNetPredictor
    from ladybot.predictors.network import open_run
    from ladybot.sim.controller import lookahead_frames
    from ladybot.windows.base import parse_noise

    lr = open_run(run, "tabletop", "cpu")
    train = load_split(data, "train")
    out, env = [], make_grasp_env()
    try:
        for noise in noises:
            sigma = parse_noise(noise, 0.0)
            for ins in default_instructions():
                ci = TARGET_CLASSES.index(ins.cls)
                policy = ControllerPolicy(LaDyNetPredictor(lr, ins))
                errs, steps = [], []
                for j, i in enumerate(np.flatnonzero(train.target_class == ci)[:episodes]):
                    pos, tgt = train.positions[i], int(train.box_of_class(ci)[i])
                    log = []  # (frame, look-ahead frames, prediction) of every control step

                    def step(e, obs, info, log=log, policy=policy):
                        if policy.predicted is not None:
                            log.append((e.frame - 1, lookahead_frames(policy.lookahead_s), policy.predicted[:2]))

                    options = {"sequence": sequence_of(train, int(i), ci, f"train:{int(i)}"), "instruction": ins.text,
                               "noise": sigma, "noise_seed": [seed, j]}
                    rollout(env, policy, options=options, on_step=step)
                    frames = np.array([k + la for k, la, _ in log])
                    e = np.array([p for *_, p in log]) - pos[tgt, np.minimum(frames, pos.shape[1] - 1), :2]
                    errs.append(e)
                    steps.append(np.diff(e, axis=0))
                e, d = np.concatenate(errs), np.concatenate(steps)
                out.append({"noise": noise, "class": ins.cls, "episodes": len(errs), "steps": int(e.shape[0]),
                            "error_std_m": e.std(axis=0).tolist(),
                            "step_jitter_m": (d.std(axis=0) / np.sqrt(2)).tolist()})
    finally:
        env.close()
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--run", help="trained run (model-mode cells)")
    ap.add_argument("--data", required=True)
    ap.add_argument("--sequences", type=int, default=100)
    ap.add_argument("--noises", default="none,low,high")
    ap.add_argument("--gt", action="store_true", help="also GT mode (noise none)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                    help="override a ControllerConfig field (for diagnosis; defaults otherwise)")
    ap.add_argument("--jitter", type=int, default=0, metavar="N",
                    help="also measure the model's prediction jitter on N training episodes per class")
    ap.add_argument("--workers", type=int, default=1, help="processes per cell (ladybot grasp --workers; same records)")
    ap.add_argument("--out", required=True)
    a = ap.parse_args(argv)
    import torch

    torch.set_num_threads(1)
    kinds = {f.name: f.type for f in fields(ControllerConfig)}
    over = {}
    for s in a.set:
        k, v = s.split("=", 1)
        over[k] = (int if kinds[k] in (int, "int") else float)(v)
    config = ControllerConfig(**over)
    t0 = time.perf_counter()
    cells = []
    if a.gt:
        cells += cell(None, a.data, "gt", "none", a.sequences, a.seed, config, a.workers)
    if a.run:
        for noise in [n for n in a.noises.split(",") if n]:
            cells += cell(a.run, a.data, "model", noise, a.sequences, a.seed, config, a.workers)
            c = cells[-2:]
            print(" | ".join(f"{x['class']} {x['noise']} {x['successes']}/{x['n']}" for x in c), flush=True)
    jit = jitter(a.run, a.data, a.jitter, [n for n in a.noises.split(",") if n], a.seed) if a.jitter and a.run else None
    cmd = "python benchmarks/bench_grasp_rates.py " + " ".join(sys.argv[1:] if argv is None else argv)
    out = {"what": "grasp success per cell (canonical instructions) with failure reasons",
           "command": cmd, "run": a.run, "data": a.data, "sequences": a.sequences, "seed": a.seed,
           "controller": asdict(config), "overrides": over, "cells": cells, "training_jitter": jit,
           "wall_s": time.perf_counter() - t0, "load_avg": list(os.getloadavg())}
    write_result(a.out, out)
    for x in cells:
        lo, hi = x["success_ci"]
        print(f"{x['mode']:<5} {x['noise']:<5} {x['class']:<8} {x['successes']}/{x['n']} [{lo:.3f}, {hi:.3f}] "
              f"over speed {x['over_joint_speed']} {x['reasons']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
