"""UR5 inverse kinematics on this machine: closed form (ladybot.sim.ur5_ik) vs PyBullet.

Per-call latency (median and p99, microseconds) of one IK call for one cup-tip target with the
tool pointing down (scene.TOOL_DOWN), seeded from the previous solution, along a smooth path
through the workspace (steps of ~2 mm, as the closed loop's per-frame targets):

- ``closed_form_ik``: ``UR5Kinematics.ik(position, TOOL_DOWN, q_ref)`` (world frame, nearest
  in-limit branch; the call the scene would make),
- ``closed_form_dh``: ``inverse_kinematics(T_flange, q_ref, lower, upper)`` (DH frame, no
  base/tool transforms),
- ``closed_form_vectorised``: ``nearest_solution(*all_solutions(T_flange))`` (numpy over the 8
  branches, for comparison with the scalar hot path),
- ``closed_form_batch_per_target``: ``all_solutions`` over 1000 targets at once, per target,
- ``scene_arm_solve_ik``: ``UR5Arm.solve_ik`` as ``command_position`` uses it (the closed form on
  its fixed-orientation float path, with the joint-jump guard),
- ``pybullet_solve_ik``: the arm's former PyBullet IK (a kinematic twin in a private client reset to
  the seed, then up to 6 passes of 10 damped-least-squares iterations with FK checks),
- ``pybullet_one_call``: one ``calculateInverseKinematics`` call (10 iterations) on the twin.

Also records the solutions' errors and how often PyBullet ends in the same configuration, and
the load average (p99 figures on a shared machine include other processes' preemptions).
Writes JSON (--out) and prints a table.

    python benchmarks/bench_ik.py --out results/ik_speed.json
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

import numpy as np
import pybullet as pb
from record import write_result

import ladybot
from ladybot.sim.arm import HOME, TOOL_DOWN, UR5Arm
from ladybot.sim.scene import Scene
from ladybot.sim.ur5_ik import UR5Kinematics, all_solutions, inverse_kinematics, nearest_solution
from ladybot.sim.world import WORKSPACE_X, WORKSPACE_Y, connect


def path_targets(n: int, seed: int = 0) -> np.ndarray:
    """(n, 3) cup-tip targets [m]: a smooth random walk (~2 mm steps) over the workspace."""
    rng = np.random.default_rng(seed)
    lo = np.array([WORKSPACE_X[0], WORKSPACE_Y[0], 0.02])
    hi = np.array([WORKSPACE_X[1], WORKSPACE_Y[1], 0.35])
    p, v, out = HOME.copy(), np.zeros(3), []
    for _ in range(n):
        v = 0.9 * v + 0.0006 * rng.standard_normal(3)
        v = np.clip(v, -0.002, 0.002)
        p = p + v
        bounce = (p < lo) | (p > hi)
        v[bounce] *= -1
        p = np.clip(p, lo, hi)
        out.append(p.copy())
    return np.array(out)


def latency(fn, args: list[tuple]) -> np.ndarray:
    """Per-call wall times [us] of fn(*a) for each a in args."""
    t = np.empty(len(args))
    for i, a in enumerate(args):
        t0 = time.perf_counter_ns()
        fn(*a)
        t[i] = (time.perf_counter_ns() - t0) / 1000.0
    return t


def stats(t: np.ndarray) -> dict:
    return {"median_us": float(np.median(t)), "p99_us": float(np.percentile(t, 99)), "calls": int(t.size)}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default="results/ik_speed.json")
    ap.add_argument("--n", type=int, default=2000)
    a = ap.parse_args()
    arm = UR5Kinematics.default()
    targets = path_targets(a.n)
    res: dict = {"machine": {"python": platform.python_version(), "numpy": np.__version__,
                             "pybullet_api": pb.getAPIVersion(), "cpu": platform.processor() or platform.machine(),
                             "ladybot": ladybot.__version__, "cores": os.cpu_count(),
                             "load_average_1m_at_start": os.getloadavg()[0]},
                 "targets": f"{a.n} cup-tip points on a smooth path over the workspace, TOOL_DOWN, seeded from the last solution"}

    # closed form: the solution chain (each call seeded from the previous solution)
    rest = np.array([0.0, -1.9, 1.9, -1.57, -1.57, 0.0])
    q = arm.ik(HOME, TOOL_DOWN, rest)
    ours, seeds = [], []
    for p in targets:
        seeds.append(q)
        q = arm.ik(p, TOOL_DOWN, q)
        if q is None:
            raise SystemExit(f"closed form: no solution at {p}")
        ours.append(q)
    ours = np.array(ours)
    flange = [arm._flange_target(p, TOOL_DOWN) for p in targets]
    T06 = np.tile(np.eye(4), (a.n, 1, 1))
    for i, (R, p) in enumerate(flange):
        T06[i, :3, :3], T06[i, :3, 3] = R, p
    lo, hi = arm.lower, arm.upper
    for _ in range(2):  # warm-up, then the measured pass
        t_ik = latency(arm.ik, [(p, TOOL_DOWN, s) for p, s in zip(targets, seeds, strict=True)])
        t_dh = latency(inverse_kinematics, [(T, s, lo, hi) for T, s in zip(T06, seeds, strict=True)])
        t_vec = latency(lambda T, s: nearest_solution(*all_solutions(T, s[5]), s, lo, hi),
                        [(T, s) for T, s in zip(T06, seeds, strict=True)])
    t0 = time.perf_counter()
    for _ in range(5):
        all_solutions(T06[:1000])
    t_batch = (time.perf_counter() - t0) / 5 / 1000 * 1e6
    res["closed_form_ik"] = stats(t_ik)
    res["closed_form_dh"] = stats(t_dh)
    res["closed_form_vectorised"] = stats(t_vec)
    res["closed_form_batch_per_target"] = {"mean_us": t_batch, "batch": 1000}
    fk = arm.fk(ours)
    res["closed_form_error"] = {"position_max_m": float(np.abs(fk[:, :3, 3] - targets).max()),
                                "tool_z_max": float(np.abs(fk[:, :3, 2] - [0, 0, -1]).max()),
                                "max_joint_step_rad": float(np.abs(np.diff(np.vstack([seeds[0], ours]), axis=0)).max())}

    # PyBullet's damped least squares on a kinematic twin, as the scene ran it before the closed form
    boxes = np.stack([np.tile([x, y, 0.0175], (10, 1)) for x, y in ((0.4, 0.0), (0.6, 0.25), (0.6, -0.25))])
    with Scene(boxes) as scene:
        q_arm = scene.home_q.copy()
        t_arm = []
        for _ in range(2):
            t_arm = latency(scene.arm.solve_ik, list(zip(targets, seeds, strict=True)))
        res["scene_arm_solve_ik"] = stats(t_arm)
        twin_client = connect(False)
        try:
            twin = UR5Arm(twin_client)

            def set_twin(q):
                for j, qj in zip(twin.joints, q, strict=True):
                    pb.resetJointState(twin.robot, j, float(qj), physicsClientId=twin_client)

            def one_call(p, s):
                set_twin(s)
                return pb.calculateInverseKinematics(twin.robot, twin.cup_link, p.tolist(), TOOL_DOWN,
                                                     maxNumIterations=10, residualThreshold=1e-5,
                                                     physicsClientId=twin_client)

            def solve(p, s):
                """The old ``solve_ik``: up to 6 passes, clipped, re-seeded, FK-checked to 0.5 mm."""
                q = s
                for _ in range(6):
                    q = np.clip(np.array(one_call(p, q)[:6]), twin.lower, twin.upper)
                    set_twin(q)
                    tip = pb.getLinkState(twin.robot, twin.cup_link, computeForwardKinematics=True,
                                          physicsClientId=twin_client)[4]
                    if np.linalg.norm(np.array(tip) - p) < 5e-4:
                        break
                return q

            theirs, pb_seeds, q_pb = [], [], q_arm
            for p in targets:
                pb_seeds.append(q_pb)
                q_pb = solve(p, q_pb)
                theirs.append(q_pb)
            theirs = np.array(theirs)
            args = list(zip(targets, pb_seeds, strict=True))
            for _ in range(2):
                t_pb = latency(solve, args)
                t_one = latency(one_call, args)
        finally:
            pb.disconnect(physicsClientId=twin_client)
        res["pybullet_solve_ik"] = stats(t_pb)
        res["pybullet_one_call"] = stats(t_one)
        fk_pb = arm.fk(theirs)  # the arm's FK matches PyBullet's to 1e-6 (tests/test_ur5_ik.py)
        res["pybullet_error"] = {"position_max_m": float(np.abs(fk_pb[:, :3, 3] - targets).max()),
                                 "position_median_m": float(np.median(np.linalg.norm(fk_pb[:, :3, 3] - targets, axis=1))),
                                 "tool_z_max": float(np.abs(fk_pb[:, :3, 2] - [0, 0, -1]).max())}
        # same start (the scene's home), same path: do both end in the same branch?
        res["home_q"] = q_arm.tolist()
        ours_from_home, q = [], q_arm
        for p in targets:
            q = arm.ik(p, TOOL_DOWN, q)
            ours_from_home.append(q)
        diff = np.abs(np.array(ours_from_home) - theirs).max(axis=1)
        res["same_configuration_as_pybullet"] = {"fraction_within_1e-2_rad": float(np.mean(diff < 1e-2)),
                                                 "max_joint_diff_rad": float(diff.max()),
                                                 "median_joint_diff_rad": float(np.median(diff))}
    res["machine"]["load_average_1m_at_end"] = os.getloadavg()[0]
    res["speedup_median_vs_solve_ik"] = res["pybullet_solve_ik"]["median_us"] / res["closed_form_ik"]["median_us"]
    write_result(a.out, res)
    for k in ("closed_form_ik", "closed_form_dh", "closed_form_vectorised", "scene_arm_solve_ik", "pybullet_solve_ik",
              "pybullet_one_call"):
        print(f"{k:26s} median {res[k]['median_us']:8.1f} us   p99 {res[k]['p99_us']:8.1f} us")
    print(f"{'closed_form_batch':26s} {t_batch:8.2f} us per target (B = 1000)")
    print(json.dumps({k: res[k] for k in ("closed_form_error", "pybullet_error", "same_configuration_as_pybullet")}, indent=1))


if __name__ == "__main__":
    main()
