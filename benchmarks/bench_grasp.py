"""Grasp-loop speed: one control step's latency and the headless real-time factor.

    python benchmarks/bench_grasp.py --out bench_grasp.json [--episodes 6]
    python benchmarks/bench_grasp.py --tune --out tune.json     # the alpha/beta grid

    python benchmarks/bench_grasp.py --run runs/bag --out bench_grasp_model.json  # model mode

Latency is one control step of the loop (window build + prediction + eq. 6/7 controller + IK),
measured inside ``run_episode`` with the ground-truth predictor or, with ``--run``, LaDyNet;
the parts are also timed on their own. The real-time factor is simulated time over wall time
for whole episodes, each with its scene reset, control and physics, headless (DIRECT).
``--tune`` runs the old alpha/beta grid with the ground-truth predictor on the generator's seeds
1000.. (superseded by ``ladybot tune grasp``, which uses a data folder's training split).
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import numpy as np

from ladybot.sim.controller import (
    ControllerConfig,
    Phase,
    controller_step,
    grasp_command,
    lookahead_time,
)
from ladybot.sim.episode import GroundTruthPredictor, run_episode
from ladybot.sim.scene import Scene
from ladybot.sim.world import BOX_HALF_HEIGHT, DT

T = 400
Z = BOX_HALF_HEIGHT


def _episode(seed: int) -> np.ndarray:
    """(3, 400, 3) linear, circular, at-rest boxes (the tests' generator, compacted)."""
    rng = np.random.default_rng(seed)
    t = np.arange(T) * DT
    while True:
        v = rng.uniform(0.3, 0.4)
        while True:
            h = rng.uniform(0, 2 * np.pi)
            d = np.array([np.cos(h), np.sin(h)])
            s = np.array([rng.uniform(0.3, 0.7), rng.uniform(-0.4, 0.4)])
            e = s + v * t[-1] * d
            if 0.3 <= e[0] <= 0.7 and -0.4 <= e[1] <= 0.4:
                break
        lin = np.column_stack([s + np.outer(v * t, d), np.full(T, Z)])
        r, w = rng.uniform(0.01, 0.05), rng.uniform(10, 11) * rng.choice([-1.0, 1.0])
        c = np.array([rng.uniform(0.3, 0.7), rng.uniform(-0.4, 0.4)])
        a = rng.uniform(0, 2 * np.pi) + w * t
        circ = np.column_stack([c[0] + r * np.cos(a), c[1] + r * np.sin(a), np.full(T, Z)])
        rest = np.tile([rng.uniform(0.3, 0.7), rng.uniform(-0.4, 0.4), Z], (T, 1))
        pos = np.stack([lin, circ, rest])
        ok = True
        for i in range(3):
            for j in range(i + 1, 3):
                dd = np.abs(pos[i, :, :2] - pos[j, :, :2])
                ok &= not np.any((dd[:, 0] < 0.099) & (dd[:, 1] < 0.120))
        if ok:
            return pos


def _stats(x: np.ndarray) -> dict[str, float]:
    return {"median_ms": float(np.median(x) * 1e3), "p99_ms": float(np.percentile(x, 99) * 1e3),
            "mean_ms": float(np.mean(x) * 1e3), "n": int(x.size)}


def _predictors(run: str | None):
    """target -> predictor factory: LaDyNet from ``run`` (canonical instructions) or GT."""
    if run is None:
        return lambda pos, target: GroundTruthPredictor(pos, target)
    import torch

    from ladybot.experiments.grasp import default_instructions
    from ladybot.predictors.ladynet import LaDyNetPredictor
    from ladybot.predictors.network import open_run

    torch.set_num_threads(1)
    lr = open_run(run, "tabletop", "cpu")
    ins = default_instructions()  # linear (box 0 here), circular (box 1)
    models = [LaDyNetPredictor(lr, ins[0]), LaDyNetPredictor(lr, ins[1])]
    return lambda pos, target: models[target]


def bench(episodes: int, run: str | None = None) -> dict:
    """Latency and real-time factor over ``episodes`` episodes x 2 targets; model mode with
    ``run`` (a table-top run directory), else GT. The real-time factor's wall time includes
    each episode's scene reset."""
    scene = Scene(_episode(0))
    cfg = ControllerConfig()
    make = _predictors(run)
    lat, sim_s, wall_s, outcomes = [], 0.0, 0.0, []
    for seed in range(episodes):
        pos = _episode(500 + seed)
        for target in (0, 1):
            tic = time.perf_counter()
            r = run_episode(pos, target, make(pos, target), cfg, scene=scene)
            wall_s += time.perf_counter() - tic  # reset + episode
            lat.append(r.latency_s)
            sim_s += r.sim_frames * DT
            outcomes.append(r.outcome)
    # parts on their own
    rng = np.random.default_rng(0)
    ee = rng.uniform([0.3, -0.4, 0.05], [0.7, 0.4, 0.3], size=(2000, 3))
    box = rng.uniform([0.3, -0.4, Z], [0.7, 0.4, Z], size=(2000, 3))
    ctrl = []
    for a, b in zip(ee, box, strict=True):
        tic = time.perf_counter()
        t_l = lookahead_time(a, b, cfg.alpha)
        grasp_command(Phase.APPROACH, a, b, t_l, False, None, cfg, None)
        controller_step(a, b, t_l, cfg.beta)
        ctrl.append(time.perf_counter() - tic)
    scene.reset(_episode(1))
    ik = []
    for a in ee[:500]:
        tic = time.perf_counter()
        scene.arm.command_position(a)
        ik.append(time.perf_counter() - tic)
    scene.reset()
    phys = []
    for _ in range(300):
        tic = time.perf_counter()
        scene.step()
        phys.append(time.perf_counter() - tic)
    render = []
    for _ in range(10):
        tic = time.perf_counter()
        scene.render(320, 240)
        render.append(time.perf_counter() - tic)
    scene.close()
    return {
        "render_320x240": _stats(np.array(render)),
        "control_step": _stats(np.concatenate(lat)),
        "controller_only": _stats(np.array(ctrl)),
        "ik_and_command": _stats(np.array(ik)),
        "physics_step": _stats(np.array(phys)),
        "real_time_factor": sim_s / wall_s,
        "budget_ms": DT * 1e3,
        "episodes": len(outcomes),
        "mode": "gt" if run is None else "model",
        "success": outcomes.count("success") / len(outcomes),
        "real_time_factor_includes": "scene reset + episode (control, physics)",
        "machine": f"{platform.processor() or platform.machine()} {platform.python_version()}",
        "config": {"alpha": cfg.alpha, "beta": cfg.beta},
    }


def tune(seeds: range, alphas: list[float], betas: list[float]) -> dict:
    """GT-mode grid over alpha x beta on training seeds."""
    scene = Scene(_episode(seeds[0]))
    eps = [_episode(s) for s in seeds]
    rows = []
    for a in alphas:
        for b in betas:
            cfg = ControllerConfig(alpha=a, beta=b)
            ok = {0: 0, 1: 0}
            frames, vmax = [], 0.0
            for pos in eps:
                for target in (0, 1):
                    gt = GroundTruthPredictor(pos, target)
                    r = run_episode(pos, target, gt, cfg, scene=scene)
                    ok[target] += r.outcome == "success"
                    vmax = max(vmax, r.max_joint_speed)
                    if r.grasp_frame is not None:
                        frames.append(r.grasp_frame)
            rows.append({
                "alpha": a, "beta": b, "linear": ok[0] / len(eps), "circular": ok[1] / len(eps),
                "grasp_frame_median": float(np.median(frames)) if frames else None,
                "grasp_frame_max": int(max(frames)) if frames else None,
                "max_joint_speed": vmax,
            })
            print(rows[-1], flush=True)
    scene.close()
    return {"seeds": [seeds[0], seeds[-1]], "rows": rows}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, required=True, help="JSON file to write")
    ap.add_argument("--episodes", type=int, default=6, help="episodes (x2 targets) to time")
    ap.add_argument("--run", help="a table-top run: time model mode (LaDyNet) instead of GT")
    ap.add_argument("--tune", action="store_true", help="run the alpha/beta grid instead")
    ap.add_argument("--tune-seeds", type=int, default=30, help="training seeds for --tune")
    args = ap.parse_args()
    if args.tune:
        res = tune(range(1000, 1000 + args.tune_seeds), [0.25, 0.5, 1.0, 1.5],
                   [1 / 240, 0.02, 0.05, 0.1])
    else:
        res = bench(args.episodes, args.run)
        print(f"{'measure':<18}{'median ms':>10}{'p99 ms':>10}")
        keys = ("control_step", "controller_only", "ik_and_command", "physics_step",
                "render_320x240")
        for key in keys:
            print(f"{key:<18}{res[key]['median_ms']:>10.3f}{res[key]['p99_ms']:>10.3f}")
        print(f"real-time factor (headless, control included): {res['real_time_factor']:.1f}x;"
              f" budget {res['budget_ms']:.2f} ms/step; {res['mode']} success {res['success']:.2f}"
              f" over {res['episodes']} episodes")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(res, indent=2))


if __name__ == "__main__":
    main()
