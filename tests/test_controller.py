"""Pure controller math: eq. 6/7, approach funnel, descent floor, joint reference limiter."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ladybot.errors import LadybotError
from ladybot.sim.controller import (
    DT,
    ControllerConfig,
    Phase,
    approach_aim,
    controller_step,
    descent_floor,
    grasp_command,
    joint_reference_step,
    joint_reference_step_floats,
    lookahead_frames,
    lookahead_time,
    smooth_aim,
)


def test_lookahead_time_is_eq6_and_clamped() -> None:
    ee = np.array([0.5, 0.0, 0.3])
    box = np.array([0.5, 0.0, 0.0])
    assert lookahead_time(ee, box, alpha=0.5) == pytest.approx(0.15)
    # clamp to 150 frames far away, to 1 frame on top of the target
    assert lookahead_time(ee, box + [10.0, 0, 0], alpha=0.5) == pytest.approx(150 * DT)
    assert lookahead_time(box, box, alpha=0.5) == pytest.approx(DT)
    assert lookahead_frames(0.15) == 36
    assert lookahead_frames(1e-6) == 1


def test_controller_step_moves_eq7_fraction() -> None:
    ee = np.zeros(3)
    goal = np.array([1.0, 0.0, 0.0])
    np.testing.assert_allclose(controller_step(ee, goal, t_l=0.5, beta=0.05), [0.1, 0, 0])
    np.testing.assert_allclose(controller_step(ee, goal, t_l=0.01, beta=0.05), goal)
    with pytest.raises(LadybotError):
        controller_step(ee, goal, t_l=0.0, beta=0.05)


def _run_point_controller(target_at, alpha: float, beta: float, steps: int) -> np.ndarray:
    """A point end effector following eq. 6/7 with perfect prediction; returns (steps,) dist."""
    ee = np.array([0.45, 0.0, 0.30])
    dist = []
    for k in range(steps):
        t_l = lookahead_time(ee, target_at(k), alpha)
        future = target_at(k + lookahead_frames(t_l))
        ee = controller_step(ee, future, t_l, beta)
        dist.append(np.linalg.norm(ee - target_at(k + 1)))
    return np.array(dist)


@pytest.mark.parametrize("alpha,beta", [(0.5, 0.05), (1.0, 0.02)])
def test_converges_on_linear_target(alpha: float, beta: float) -> None:
    start, vel = np.array([0.35, -0.3, 0.0175]), np.array([0.2, 0.3, 0.0])  # 0.36 m/s

    def target(k: int) -> np.ndarray:
        return start + vel * k * DT

    dist = _run_point_controller(target, alpha, beta, 300)
    assert dist[0] > 0.2
    assert np.all(dist[150:] < 1e-3)


def test_converges_on_circular_target() -> None:
    centre, r, w = np.array([0.5, 0.1, 0.0175]), 0.05, -10.5

    def target(k: int) -> np.ndarray:
        a = w * k * DT
        return centre + r * np.array([np.cos(a), np.sin(a), 0.0])

    dist = _run_point_controller(target, 0.5, 0.05, 300)
    assert np.all(dist[150:] < 1e-3)


def test_approach_aim_hovers_far_and_descends_close() -> None:
    cfg = ControllerConfig()
    box = np.array([0.5, 0.1, 0.0175])
    top = box[2] + cfg.box_half_height
    far = approach_aim(np.array([0.3, -0.2, 0.3]), box, cfg)
    np.testing.assert_allclose(far, [0.5, 0.1, top + cfg.approach_height])
    close = approach_aim(np.array([0.505, 0.1, 0.06]), box, cfg)
    np.testing.assert_allclose(close, [0.5, 0.1, top - cfg.press_depth])
    mid = approach_aim(np.array([0.5 + 0.5 * (cfg.descend_radius + cfg.funnel_radius), 0.1, 0.1]),
                       box, cfg)
    assert top < mid[2] < top + cfg.approach_height


def test_descent_floor_limits_speed_in_slow_zone() -> None:
    cfg = ControllerConfig()
    top = 0.0175 + cfg.box_half_height
    assert descent_floor(0.3, 0.0175, cfg) == pytest.approx(top + cfg.slow_zone)
    z = top + 0.01
    assert descent_floor(z, 0.0175, cfg) == pytest.approx(z - cfg.descent_speed * cfg.dt)
    assert descent_floor(top - 0.01, 0.0175, cfg) == pytest.approx(top - cfg.press_depth)


def test_grasp_command_phases() -> None:
    cfg = ControllerConfig()
    ee = np.array([0.5, 0.0, 0.036])
    box = np.array([0.5, 0.0, 0.0175])
    cmd = grasp_command(Phase.APPROACH, ee, box, 0.01, False, None, cfg)
    assert cmd.phase is Phase.APPROACH and not cmd.suction
    assert cmd.position[2] < ee[2]
    cmd = grasp_command(Phase.APPROACH, ee, box, 0.01, True, None, cfg)
    assert cmd.phase is Phase.LIFT and cmd.suction
    cmd = grasp_command(Phase.LIFT, ee, box, 0.01, True, ee, cfg)
    np.testing.assert_allclose(cmd.position, ee + [0, 0, cfg.lift_height])
    with pytest.raises(LadybotError):
        grasp_command(Phase.LIFT, ee, box, 0.01, True, None, cfg)


def test_joint_reference_respects_speed_and_acceleration() -> None:
    q = np.zeros(3)
    v = np.zeros(3)
    goal = np.array([2.0, -1.0, 0.001])
    vmax, amax = math.pi, 40.0
    vs = []
    for _ in range(600):
        q_new, v_new = joint_reference_step(q, v, goal, vmax, amax)
        assert np.all(np.abs(v_new) <= vmax + 1e-12)
        np.testing.assert_allclose((q_new - q) / DT, v_new)
        vs.append(v_new)
        q, v = q_new, v_new
    np.testing.assert_allclose(q, goal, atol=1e-9)
    acc = np.abs(np.diff(np.array(vs)[:, :2], axis=0)) / DT
    assert acc.max() <= amax + 1e-6
    assert np.max(np.abs(np.array(vs))) == pytest.approx(vmax)


def test_synchronised_joint_reference_moves_the_joints_in_step() -> None:
    """All joints start and stop together, within the speed and acceleration limits, and a sum
    the goal keeps constant (the UR5 cup's pitch q2 + q3 + q4) stays (nearly) constant on the way."""
    q = np.array([0.0, -1.9, 1.9, -1.57, -1.57, 0.0])
    v = np.zeros(6)
    goal = q + np.array([-0.5, 0.4, 0.3, -0.7, 0.0, -0.5])  # pitch change 0.4 + 0.3 - 0.7 = 0
    vmax, amax = math.pi, 40.0
    vs, arrived, sync_drift = [], [], 0.0
    for _ in range(400):
        q_new, v_new = joint_reference_step(q, v, goal, vmax, amax, synchronised=True)
        assert np.all(np.abs(v_new) <= vmax + 1e-12)
        sync_drift = max(sync_drift, abs(q_new[1:4].sum() - goal[1:4].sum()))
        vs.append(v_new)
        arrived.append(np.abs(goal - q_new) < 1e-9)
        q, v = q_new, v_new
    np.testing.assert_allclose(q, goal, atol=1e-12)
    assert sync_drift < 1e-3  # exact while in step; braking may leave step for a few steps
    acc = np.abs(np.diff(np.array(vs)[:-1], axis=0)) / DT  # the last step may snap onto the goal
    assert acc.max() <= amax + 1e-6
    first = [int(np.argmax(np.array(arrived)[:, j])) for j in (0, 1, 2, 3, 5)]
    assert max(first) - min(first) <= 1  # every moving joint arrives within one step of the others
    # the same move joint by joint: joints arrive at different steps and the pitch drifts
    q, v, drift = goal - [-0.5, 0.4, 0.3, -0.7, 0.0, -0.5], np.zeros(6), 0.0
    for _ in range(40):
        q, v = joint_reference_step(q, v, goal, vmax, amax)
        drift = max(drift, abs(q[1:4].sum() - goal[1:4].sum()))
    assert drift > 0.1


def test_synchronised_float_and_array_paths_agree() -> None:
    from ladybot.sim.controller import _synchronise, joint_reference_step_sync_floats

    rng = np.random.default_rng(1)
    a_dt = 40.0 * DT
    for _ in range(50):
        q, v, g = rng.normal(size=6), rng.uniform(-3, 3, 6), rng.normal(size=6)
        g[rng.integers(6)] = q[0]
        q[0] = g[0] if rng.random() < 0.3 else q[0]
        err = g - q
        n = np.maximum(np.floor(0.5 * (np.sqrt(1.0 + 8.0 * np.abs(err) / (a_dt * DT)) - 1.0)), 1.0)
        v_opt = np.sign(err) * np.minimum(n * a_dt, math.pi)
        qa, va = _synchronise(q, v, err, v_opt, math.pi, a_dt, DT)
        qf, vf = joint_reference_step_sync_floats(q.tolist(), v.tolist(), g.tolist(), math.pi, 40.0, DT)
        np.testing.assert_array_equal(qa, np.array(qf))
        np.testing.assert_array_equal(va, np.array(vf))


def test_smooth_aim_filters_prediction_noise() -> None:
    rng = np.random.default_rng(0)
    p = np.array([0.5, 0.1, 0.0175])
    np.testing.assert_array_equal(smooth_aim(None, p, 0.8), p)
    np.testing.assert_array_equal(smooth_aim(p + 1.0, p, 0.0), p)
    np.testing.assert_allclose(smooth_aim(np.zeros(3), p, 0.8), 0.2 * p)
    aim, aims = None, []
    for _ in range(4000):
        aim = smooth_aim(aim, p + rng.normal(0.0, 0.01, 3), 0.8)
        aims.append(aim)
    std = np.array(aims[100:]).std(axis=0)
    np.testing.assert_allclose(std, 0.01 * math.sqrt(0.2 / 1.8), rtol=0.15)


@pytest.mark.parametrize(
    "kwargs",
    [dict(aim_smoothing=1.0), dict(aim_smoothing=-0.1), dict(aim_smoothing=float("nan")),
     dict(alpha=0.0), dict(beta=-1.0), dict(alpha=float("nan")), dict(min_lookahead_frames=0),
     dict(descend_radius=0.1, funnel_radius=0.05), dict(lift_frames=0)],
)
def test_bad_config_is_rejected(kwargs: dict) -> None:
    with pytest.raises(LadybotError):
        ControllerConfig(**kwargs)


def test_float_paths_give_the_numpy_bits() -> None:
    """The per-step float rewrites (joint reference, look-ahead) are the numpy forms, bit for bit."""
    rng = np.random.default_rng(0)
    for _ in range(3000):
        q = rng.normal(size=6) * rng.choice([1e-9, 1e-3, 1.0, 3.0], size=6)
        v = rng.normal(size=6) * rng.choice([0.0, 1e-3, 1.0, 3.0], size=6)
        g = q + rng.normal(size=6) * rng.choice([0.0, 1e-9, 1e-4, 1e-2, 1.0, 3.0], size=6)
        q_new, v_new = joint_reference_step_floats(q.tolist(), v.tolist(), g.tolist(), 0.95 * math.pi, 40.0, DT)
        # 17 joints take the vectorised numpy path; the first 6 are the same problem
        pad = np.zeros(11)
        q_np, v_np = joint_reference_step(*(np.r_[x, pad] for x in (q, v, g)), 0.95 * math.pi, 40.0)
        assert np.array_equal(q_new, q_np[:6]) and np.array_equal(v_new, v_np[:6])
        a, b = rng.uniform(-1, 1, 3), rng.uniform(-1, 1, 3)
        want = float(np.clip(0.5 * np.linalg.norm(a - b), DT, 150 * DT))
        assert lookahead_time(a, b, 0.5) == want
