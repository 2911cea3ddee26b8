"""Grasp-loop speed: one control step's latency and the headless real-time factor.

    python benchmarks/bench_grasp.py --out bench_grasp.json [--episodes 6]
    python benchmarks/bench_grasp.py --tune --out tune.json     # the alpha/beta grid

    # + model mode for each run (bag = the paper's mlp, grounded = the recommended fitres),
    # each also through the torch module (--torch) as the baseline of the folded numpy path
    python benchmarks/bench_grasp.py --run runs/bag --run runs/grounded --torch --noise 0 --noise 0.01 \
        --repeat 3 --out results/grasp_speed.json

Latency is one control step of the loop (observation + prediction + eq. 6/7 controller + IK),
measured by ``rollout`` through the environment (``make_grasp_env``, the experiments' one,
reused) with the ground-truth predictor and, with ``--run``, LaDyNet
(mode ``model:<variant>/<arch>``, the adapter's folded numpy path; ``...:torch`` the same
network through the torch module), so the predictor's share is the difference; the parts are
also timed on their own. Every mode runs the same episodes, one after the other, in each of
``--repeat`` rounds (the machine is shared: the load average is recorded beside each round).
``--noise`` sets the observation noise of the episodes (one draw per episode, seeded): the
paper's "none" and the training noise 1 cm, at which the grounded fitres run also grasps (at
noise none it fails and each of its episodes runs to the deadline, all frames approaching).
The real-time factor is simulated time over wall time for whole episodes, each with its scene
reset, control and physics, headless (DIRECT); ``real_time_factor_cpu`` divides by this
process's CPU time instead (less sensitive to other processes on a shared machine).
``--tune`` runs the old alpha/beta grid with the ground-truth predictor on the generator's seeds
1000.. (superseded by ``ladybot tune grasp``, which uses a data folder's training split).
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np
from record import write_result

from ladybot.envs.grasp_env import make_grasp_env
from ladybot.envs.policy import ControllerPolicy, rollout
from ladybot.envs.sequences import Sequence
from ladybot.sim.controller import (
    ControllerConfig,
    Phase,
    grasp_command,
    lookahead_frames,
    lookahead_time,
)
from ladybot.sim.rules import WINDOW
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


class _TrueFuture:
    """The ground truth of box ``target`` of ``pos`` (N, T, 3): one-hot scores, its true future."""

    def __init__(self, pos: np.ndarray, target: int) -> None:
        self.pos, self.target, self.frame = pos, target, WINDOW

    def set_frame(self, frame: int) -> None:
        self.frame = int(frame)

    def predict(self, observed: np.ndarray, lookahead_s: float) -> tuple[np.ndarray, np.ndarray]:
        scores = np.zeros(len(self.pos))
        scores[self.target] = 1.0
        return scores, self.pos[self.target, min(self.frame + lookahead_frames(lookahead_s), self.pos.shape[1] - 1)].copy()


def _episode_through_env(env, pos: np.ndarray, target: int, pred, cfg: ControllerConfig, noise_sigma: float = 0.0,
                         seed: int = 0) -> dict:
    """One episode of the controller with ``pred`` through ``env`` (box i of ``pos`` moves in class i)."""
    seq = Sequence(pos, np.array([0, 1, 2]), target, f"bench:{seed}", seed)
    return rollout(env, ControllerPolicy(pred, cfg),
                   options={"sequence": seq, "instruction": "pick the box", "noise": noise_sigma, "noise_seed": seed})


def _predictors(runs: list[str], with_torch: bool = False) -> dict:
    """mode -> (positions, target) -> predictor: always ``gt``; per run ``model:<variant>/<arch>``
    (LaDyNet, canonical instructions: box 0 here is the linear box, box 1 the circular one) and,
    with ``with_torch``, ``model:<variant>/<arch>:torch`` (the torch module, no folded path)."""
    out = {"gt": lambda pos, target: _TrueFuture(pos, target)}
    if not runs:
        return out
    import torch

    from ladybot.experiments.grasp import default_instructions
    from ladybot.predictors.ladynet import LaDyNetPredictor
    from ladybot.predictors.network import open_run

    torch.set_num_threads(1)
    ins = default_instructions()
    for run in runs:
        lr = open_run(run, "tabletop", "cpu")
        variant = lr.config["train"].get("language", {}).get("variant", "?")
        name = f"model:{variant}/{lr.run.spec.arch}"
        for fast in (True, False) if with_torch else (True,):
            models = [LaDyNetPredictor(lr, ins[0], fast=fast), LaDyNetPredictor(lr, ins[1], fast=fast)]
            if fast and models[0].fast is None:
                continue  # no folded path for this architecture: the torch row only
            out[name if fast else f"{name}:torch"] = lambda pos, target, m=models: m[target]
    return out


def _closed_loop(env, make, episodes: int, cfg: ControllerConfig, noise_sigma: float = 0.0) -> dict:
    """``episodes`` x 2 targets through the reused env: control-step latency (observation +
    predictor + controller + IK, as ``rollout`` times it) and the real-time factor (simulated
    time / wall time, each episode's reset included)."""
    lat, sim_s, wall_s, cpu_s, outcomes, steps = [], 0.0, 0.0, 0.0, [], 0
    for seed in range(episodes):
        pos = _episode(500 + seed)
        for target in (0, 1):
            pred = make(pos, target)
            tic, cpu = time.perf_counter(), time.process_time()
            r = _episode_through_env(env, pos, target, pred, cfg, noise_sigma, seed)
            wall_s += time.perf_counter() - tic  # reset + episode
            cpu_s += time.process_time() - cpu
            lat.append(r["latency_s"])
            sim_s += r["sim_frames"] * DT
            outcomes.append(r["outcome"])
            steps += r["latency_s"].size
    return {"noise_sigma_m": noise_sigma, "control_steps_per_episode": steps / len(outcomes),
            "control_step": _stats(np.concatenate(lat)), "real_time_factor": sim_s / wall_s,
            "real_time_factor_cpu": sim_s / cpu_s, "us_per_frame": wall_s / (sim_s / DT) * 1e6,
            "sim_s": sim_s, "wall_s": wall_s, "cpu_s": cpu_s, "episodes": len(outcomes),
            "success": outcomes.count("success") / len(outcomes)}


def _parts(scene: Scene, makers: dict, cfg: ControllerConfig) -> dict:
    """The control step's parts on their own, on the states of one GT episode: the window
    slice, each predictor's ``predict``, the eq. 6/7 controller, the IK command; and the
    physics ``Scene.step`` (no command), the reset, a render."""
    pos = _episode(500)
    rng = np.random.default_rng(0)
    noise = rng.normal(0.0, 0.001, pos.shape)
    k_all = np.arange(WINDOW, 250)
    out = {}
    win = []
    for k in k_all:
        tic = time.perf_counter()
        w = pos[:, k - WINDOW : k + 1] + noise[:, k - WINDOW : k + 1]
        win.append(time.perf_counter() - tic)
    out["window"] = _stats(np.array(win))
    for mode, make in makers.items():
        pred = make(pos, 0)
        ts = []
        for k in k_all:
            w = pos[:, k - WINDOW : k + 1] + noise[:, k - WINDOW : k + 1]
            if hasattr(pred, "set_frame"):
                pred.set_frame(int(k))
            tic = time.perf_counter()
            pred.predict(w, 0.2)
            ts.append(time.perf_counter() - tic)
        out[f"predict_{mode}"] = _stats(np.array(ts))
    ee = rng.uniform([0.3, -0.4, 0.05], [0.7, 0.4, 0.3], size=(2000, 3))
    box = rng.uniform([0.3, -0.4, Z], [0.7, 0.4, Z], size=(2000, 3))
    ctrl = []
    for a, b in zip(ee, box, strict=True):
        tic = time.perf_counter()
        t_l = lookahead_time(a, b, cfg.alpha, cfg.min_lookahead_frames, cfg.max_lookahead_frames, cfg.dt)
        grasp_command(Phase.APPROACH, a, b, t_l, False, None, cfg, a)
        ctrl.append(time.perf_counter() - tic)
    out["controller"] = _stats(np.array(ctrl))
    scene.reset(pos)
    ik = []
    for _ in range(300):  # the cup tip moved 2 mm per command, from the measured joints
        obs = scene.observe()
        target = obs.cup + np.array([0.002, 0.001, -0.0005])
        tic = time.perf_counter()
        scene.arm.command_position(target)
        ik.append(time.perf_counter() - tic)
        scene.step()
    out["ik_command"] = _stats(np.array(ik))
    phys, resets = [], []
    for _ in range(5):
        tic = time.perf_counter()
        scene.reset(pos)
        resets.append(time.perf_counter() - tic)
        for _ in range(100):
            tic = time.perf_counter()
            scene.step()
            phys.append(time.perf_counter() - tic)
    out["scene_step"] = _stats(np.array(phys))
    out["reset"] = _stats(np.array(resets))
    render = []
    for _ in range(5):
        tic = time.perf_counter()
        scene.render(320, 240)
        render.append(time.perf_counter() - tic)
    out["render_320x240"] = _stats(np.array(render))
    return out


def bench(episodes: int, runs: list[str] | None = None, with_torch: bool = False,
          noises: tuple[float, ...] = (0.0,)) -> dict:
    """Closed-loop latency and real-time factor in GT mode and, for each of ``runs`` (table-top
    run directories), model mode (LaDyNet; with ``with_torch`` also through the torch module),
    over ``episodes`` episodes x 2 targets each at each observation noise of ``noises`` [m]
    (modes at a noise > 0 are keyed ``mode@sigma``), plus the parts on their own. The load
    average (1 min) is recorded before and after."""
    load_before = os.getloadavg()[0]
    cfg = ControllerConfig()
    env = make_grasp_env(cfg)
    makers = _predictors(runs or [], with_torch)
    warm = _episode(499)  # one untimed episode per mode first: the first timed mode is not the cold one
    for make in makers.values():
        _episode_through_env(env, warm, 0, make(warm, 0), cfg)
    res = {mode + (f"@{sigma:g}" if sigma else ""): _closed_loop(env, make, episodes, cfg, sigma)
           for sigma in noises for mode, make in makers.items()}
    env.close()
    scene = Scene(_episode(0))
    res["parts"] = _parts(scene, makers, cfg)
    scene.close()
    res.update({
        "load_average_1min": [load_before, os.getloadavg()[0]],
        "cpus": os.cpu_count(),
        "budget_ms": DT * 1e3,
        "real_time_factor_includes": "scene reset + episode (control, physics), headless DIRECT",
        "control_step_includes": "observation + predictor + controller + IK (rollout's latency_s)",
        "machine": f"{platform.processor() or platform.machine()} {platform.python_version()}",
        "config": {"alpha": cfg.alpha, "beta": cfg.beta},
    })
    return res


def tune(seeds: range, alphas: list[float], betas: list[float]) -> dict:
    """GT-mode grid over alpha x beta on training seeds."""
    env = make_grasp_env(ControllerConfig())
    eps = [_episode(s) for s in seeds]
    rows = []
    for a in alphas:
        for b in betas:
            cfg = ControllerConfig(alpha=a, beta=b)
            ok = {0: 0, 1: 0}
            frames, vmax = [], 0.0
            for pos in eps:
                for target in (0, 1):
                    r = _episode_through_env(env, pos, target, _TrueFuture(pos, target), cfg)
                    ok[target] += r["outcome"] == "success"
                    vmax = max(vmax, r["max_joint_speed"])
                    if r["grasp_frame"] is not None:
                        frames.append(r["grasp_frame"])
            rows.append({
                "alpha": a, "beta": b, "linear": ok[0] / len(eps), "circular": ok[1] / len(eps),
                "grasp_frame_median": float(np.median(frames)) if frames else None,
                "grasp_frame_max": int(max(frames)) if frames else None,
                "max_joint_speed": vmax,
            })
            print(rows[-1], flush=True)
    env.close()
    return {"seeds": [seeds[0], seeds[-1]], "rows": rows}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, required=True, help="JSON file to write")
    ap.add_argument("--episodes", type=int, default=6, help="episodes (x2 targets) to time")
    ap.add_argument("--run", action="append", default=[],
                    help="a table-top run: also time model mode (LaDyNet); repeat for several runs")
    ap.add_argument("--torch", action="store_true", help="also time each run through the torch module")
    ap.add_argument("--noise", action="append", type=float, default=None,
                    help="observation noise sigma [m] of the closed-loop episodes (repeat for several; default 0)")
    ap.add_argument("--tune", action="store_true", help="run the alpha/beta grid instead")
    ap.add_argument("--repeat", type=int, default=2, help="times to repeat the whole measurement")
    ap.add_argument("--tune-seeds", type=int, default=30, help="training seeds for --tune")
    args = ap.parse_args()
    if args.tune:
        res = tune(range(1000, 1000 + args.tune_seeds), [0.25, 0.5, 1.0, 1.5],
                   [1 / 240, 0.02, 0.05, 0.1])
    else:
        runs = []
        for i in range(args.repeat):
            res = bench(args.episodes, args.run, args.torch, tuple(args.noise or [0.0]))
            runs.append(res)
            print(f"run {i + 1}: load average {res['load_average_1min'][0]:.2f} -> {res['load_average_1min'][1]:.2f}")
            for mode, m in res.items():
                if isinstance(m, dict) and "control_step" in m:
                    print(f"  {mode:<33} control step median {m['control_step']['median_ms']:.3f} ms, p99 "
                          f"{m['control_step']['p99_ms']:.3f} ms; real-time factor {m['real_time_factor']:.1f}x "
                          f"(CPU time {m['real_time_factor_cpu']:.1f}x); success {m['success']:.2f} over "
                          f"{m['episodes']} episodes")
            for key, v in res["parts"].items():
                print(f"  {key:<16}{v['median_ms']:>10.4f} ms median{v['p99_ms']:>10.4f} ms p99")
        best = min(runs, key=lambda r: r["load_average_1min"][0])
        modes = [m for m, v in best.items() if isinstance(v, dict) and "control_step" in v]
        summary = {m: {"control_step_median_ms": [r[m]["control_step"]["median_ms"] for r in runs],
                       "real_time_factor": [r[m]["real_time_factor"] for r in runs],
                       "real_time_factor_cpu": [r[m]["real_time_factor_cpu"] for r in runs]} for m in modes}
        res = {"command": "python benchmarks/bench_grasp.py " + " ".join(sys.argv[1:]),
               "headline_from": "the run of lowest starting load average", **best,
               "per_round": {"load_average_1min": [r["load_average_1min"] for r in runs], **summary}, "runs": runs}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    write_result(args.out, res)


if __name__ == "__main__":
    main()
