"""Closed-form UR5 IK (ladybot.sim.ur5_ik): FK against PyBullet, round trips, reach, limits,
singularities.

Rotation errors are the largest entry of the difference of two rotation matrices, which for
small errors is the rotation angle [rad] (the arccos of the trace loses precision near zero).
"""

from __future__ import annotations

import math

import numpy as np
import pybullet as pb
import pytest

from ladybot.sim.arm import HOME, TOOL_DOWN, UR5Arm, robot_data_share, ur5_with_cup_urdf
from ladybot.sim.ur5_ik import (
    A2,
    A3,
    D4,
    D5,
    URDF_JOINT_LIMIT,
    UR5Kinematics,
    all_solutions,
    forward_kinematics,
    inverse_kinematics,
    nearest_solution,
    quat_to_matrix,
)

LIMIT = np.full(6, URDF_JOINT_LIMIT)


def _pose_error(Ta: np.ndarray, Tb: np.ndarray) -> tuple[float, float]:
    """(position error [m], rotation error [rad]) between poses (..., 4, 4)."""
    dp = np.linalg.norm(Ta[..., :3, 3] - Tb[..., :3, 3], axis=-1)
    dr = np.abs(Ta[..., :3, :3] - Tb[..., :3, :3]).max(axis=(-1, -2))
    return float(np.max(dp)), float(np.max(dr))


def _angle_diff(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a - b wrapped into [-pi, pi)."""
    return (np.asarray(a) - b + math.pi) % (2 * math.pi) - math.pi


@pytest.fixture(scope="module")
def share():
    return robot_data_share()


@pytest.fixture(scope="module")
def arm(share) -> UR5Kinematics:
    return UR5Kinematics.from_urdf_string(ur5_with_cup_urdf(share))


@pytest.fixture(scope="module")
def bullet(share):
    """(client, body, arm info) of the scene's UR5 + cup URDF in a private DIRECT client."""
    client = pb.connect(pb.DIRECT)
    ur5 = UR5Arm(client)  # loads the scene's URDF and reads its joints, limits and cup link
    yield client, ur5.robot, ur5
    ur5.close()
    pb.disconnect(physicsClientId=client)


def _bullet_cup_pose(bullet, q: np.ndarray) -> np.ndarray:
    client, body, info = bullet
    for j, qj in zip(info.joints, q, strict=True):
        pb.resetJointState(body, j, float(qj), physicsClientId=client)
    st = pb.getLinkState(body, info.cup_link, computeForwardKinematics=True, physicsClientId=client)
    T = np.eye(4)
    T[:3, :3] = np.array(pb.getMatrixFromQuaternion(st[5])).reshape(3, 3)  # link frame, not COM
    T[:3, 3] = st[4]
    return T


def _random_q(n: int, seed: int) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-math.pi, math.pi, (n, 6))


# ------------------------------------------------------------------------ model and FK
def test_default_is_the_scene_urdf(arm: UR5Kinematics, bullet) -> None:
    d = UR5Kinematics.default()
    np.testing.assert_allclose(d.base_T, arm.base_T, atol=1e-9)
    np.testing.assert_allclose(d.tool_T, arm.tool_T, atol=1e-9)
    np.testing.assert_array_equal(d.lower, arm.lower)
    np.testing.assert_array_equal(d.upper, arm.upper)
    # DH base = PyBullet base turned by pi about z; the cup tip 5 cm along the flange's z
    np.testing.assert_allclose(arm.base_T, np.diag([-1.0, -1.0, 1.0, 1.0]), atol=1e-12)
    np.testing.assert_allclose(arm.tool_T[:3, 3], [0, 0, 0.05], atol=1e-9)
    _, _, info = bullet
    np.testing.assert_array_equal(arm.lower, info.lower)
    np.testing.assert_array_equal(arm.upper, info.upper)


def test_fk_matches_pybullet(arm: UR5Kinematics, bullet) -> None:
    qs = np.vstack([np.zeros(6), LIMIT, -LIMIT, [0.0, -1.9, 1.9, -1.57, -1.57, 0.0], _random_q(300, 1)])
    ours = arm.fk(qs)
    theirs = np.stack([_bullet_cup_pose(bullet, q) for q in qs])
    dp, dr = _pose_error(ours, theirs)
    assert dp < 1e-6 and dr < 1e-6, (dp, dr)
    # batch FK is the stack of single FKs
    np.testing.assert_allclose(np.stack([arm.fk(q) for q in qs[:20]]), ours[:20], atol=1e-15)


def test_urdf_that_is_not_this_ur5_is_refused(share) -> None:
    text = ur5_with_cup_urdf(share).replace('xyz="0.0 -0.1197 0.425"', 'xyz="0.0 -0.1197 0.5"')
    with pytest.raises(ValueError, match="does not match"):
        UR5Kinematics.from_urdf_string(text)
    with pytest.raises(ValueError, match="no joint chain"):
        UR5Kinematics.from_urdf_string(ur5_with_cup_urdf(share), "no_such_link")


def test_from_urdf_file(tmp_path, share, arm: UR5Kinematics) -> None:
    path = tmp_path / "ur5.urdf"
    path.write_text(ur5_with_cup_urdf(share))
    np.testing.assert_array_equal(UR5Kinematics.from_urdf(path).tool_T, arm.tool_T)


# ------------------------------------------------------------------------ round trips
def test_round_trip_every_branch() -> None:
    q = _random_q(2000, 2)
    T = forward_kinematics(q)
    sols, valid = all_solutions(T)
    assert sols.shape == (2000, 8, 6) and valid.shape == (2000, 8)
    assert np.isfinite(sols).all() and valid.any(axis=1).all()
    assert np.all(np.abs(sols) <= math.pi)
    dp, dr = _pose_error(forward_kinematics(sols[valid]), np.repeat(T, valid.sum(axis=1), axis=0))
    assert dp < 1e-9 and dr < 1e-9, (dp, dr)
    # the original configuration is one of the branches
    nearest = np.abs(_angle_diff(sols, q[:, None])).max(axis=2)
    assert np.where(valid, nearest, np.inf).min(axis=1).max() < 1e-9
    # a single pose gives the same as its row of the batch
    for i in range(5):
        s1, v1 = all_solutions(T[i])
        np.testing.assert_array_equal(v1, valid[i])
        np.testing.assert_allclose(s1, sols[i], atol=1e-12)


def test_nearest_branch_returns_the_original() -> None:
    q = _random_q(1500, 3)
    T = forward_kinematics(q)
    worst = 0.0
    for qi, Ti in zip(q, T, strict=True):
        sol = inverse_kinematics(Ti, qi, -LIMIT, LIMIT)
        assert sol is not None
        worst = max(worst, float(np.abs(sol - qi).max()))
    assert worst < 1e-9, worst


def test_world_frame_ik_round_trip_through_pybullet(arm: UR5Kinematics, bullet) -> None:
    """Target read from PyBullet (position, quaternion) -> our IK -> PyBullet pose matches."""
    for q in _random_q(200, 4):
        T = _bullet_cup_pose(bullet, q)
        _, _, info = bullet
        st = pb.getLinkState(bullet[1], info.cup_link, computeForwardKinematics=True, physicsClientId=bullet[0])
        sol = arm.ik(np.array(st[4]), np.array(st[5]), q)
        assert sol is not None
        assert np.all(sol >= arm.lower) and np.all(sol <= arm.upper)
        dp, dr = _pose_error(_bullet_cup_pose(bullet, sol), T)
        assert dp < 1e-6 and dr < 1e-6, (dp, dr)
        # the same target as a rotation matrix gives the same answer
        np.testing.assert_allclose(arm.ik(T[:3, 3], T[:3, :3], q), sol, atol=1e-12)


def test_scalar_path_equals_vectorised_selection() -> None:
    """inverse_kinematics (scalar hot path) == nearest_solution(all_solutions) for random q_ref."""
    rng = np.random.default_rng(5)
    q = _random_q(800, 5)
    T = forward_kinematics(q)
    q_ref = rng.uniform(-4.0, 4.0, (800, 6))  # some outside the limits on purpose
    lower = -rng.uniform(1.0, 2 * math.pi, (800, 6))
    upper = rng.uniform(1.0, 2 * math.pi, (800, 6))
    found = 0
    for i in range(800):
        a = inverse_kinematics(T[i], q_ref[i], lower[i], upper[i])
        b = nearest_solution(*all_solutions(T[i], q_ref[i, 5]), q_ref[i], lower[i], upper[i])
        assert (a is None) == (b is None)
        if a is not None:
            found += 1
            np.testing.assert_allclose(a, b, atol=1e-12)
    assert found > 400


# ------------------------------------------------------------------------ reach and limits
def test_unreachable_targets_give_none(arm: UR5Kinematics) -> None:
    for p in ([2.0, 0.0, 0.3], [0.0, 0.0, 1.5], [1.2, 1.2, 0.0], [-2.0, 0.5, -0.5]):
        assert arm.ik(np.array(p), TOOL_DOWN, np.zeros(6)) is None
        assert not arm.all_solutions(np.array(p), TOOL_DOWN)[1].any()
    # wrist centre on joint 1's axis (nearer than d4): no joint 1 solves it
    T = np.eye(4)
    T[:3, 3] = [0.0, 0.0, 0.5 + 0.0823]
    sols, valid = all_solutions(T)
    assert not valid.any() and np.isfinite(sols).all()
    assert inverse_kinematics(T, np.zeros(6)) is None
    # not finite: no solution, no exception, no NaN
    for bad in (np.nan, np.inf):
        Tb = forward_kinematics(np.full(6, 0.3))
        Tb[0, 3] = bad
        assert inverse_kinematics(Tb, np.zeros(6)) is None
        sols, valid = all_solutions(Tb)
        assert not valid.any() and np.isfinite(sols).all()
        assert arm.ik(np.array([0.4, 0.0, bad]), TOOL_DOWN, np.zeros(6)) is None


def test_limits_respected_and_nearest_by_brute_force() -> None:
    """Random (narrow and wide, up to the real arm's +-2 pi) limits and references: the result
    lies within the limits, reaches the target, and is the nearest of all branches x all
    2 pi copies (enumerated); None exactly when no copy of any branch fits."""
    rng = np.random.default_rng(6)
    q = _random_q(400, 6)
    T = forward_kinematics(q)
    shifts = 2 * math.pi * np.arange(-3, 4)
    nones = 0
    for i in range(400):
        lower = rng.uniform(-2 * math.pi, 0.5, 6)
        upper = np.minimum(lower + rng.uniform(0.5, 4 * math.pi, 6), 2 * math.pi)
        q_ref = rng.uniform(lower, upper)
        sol = inverse_kinematics(T[i], q_ref, lower, upper)
        branches, valid = all_solutions(T[i], q_ref[5])
        cand = branches[valid][:, :, None] + shifts  # (n, 6, 7)
        inside = (cand >= lower[:, None]) & (cand <= upper[:, None])
        d2 = np.where(inside, (cand - q_ref[:, None]) ** 2, np.inf).min(axis=2).sum(axis=1)
        if sol is None:
            nones += 1
            assert not np.isfinite(d2).any()
            continue
        assert np.all(sol >= lower) and np.all(sol <= upper)
        dp, dr = _pose_error(forward_kinematics(sol), T[i])
        assert dp < 1e-9 and dr < 1e-9
        assert abs(np.sum((sol - q_ref) ** 2) - d2.min()) < 1e-9
    assert 0 < nones < 300


# ------------------------------------------------------------------------ singularities
def _check_solves(q: np.ndarray, joint_tol: float) -> None:
    T = forward_kinematics(q)
    sols, valid = all_solutions(T, q[5])
    assert valid.any() and np.isfinite(sols).all()
    dp, dr = _pose_error(forward_kinematics(sols[valid]), T)
    assert dp < 1e-9 and dr < 1e-9, (dp, dr)
    sol = inverse_kinematics(T, q, -LIMIT, LIMIT)
    assert sol is not None and np.isfinite(sol).all()
    dp, dr = _pose_error(forward_kinematics(sol), T)
    assert dp < 1e-9 and dr < 1e-9, (dp, dr)
    assert np.abs(sol - q).max() < joint_tol


@pytest.mark.parametrize("q5", [0.0, math.pi, -math.pi, 1e-13, 1e-7])
def test_wrist_singularity(q5: float) -> None:
    """sin q5 = 0: joints 2, 3, 4, 6 parallel, q6 free; q6 = q_ref[5] reproduces q."""
    _check_solves(np.array([0.4, -1.1, 1.3, -0.7, q5, 0.9]), 1e-6)
    # q6_free is q6 of the singular branches (the mirror joint-1 solutions are not singular)
    sols, valid = all_solutions(forward_kinematics(np.array([0.4, -1.1, 1.3, -0.7, 0.0, 0.9])), 2.5)
    singular = valid & (np.abs(np.sin(sols[:, 4])) < 1e-12)
    assert singular.sum() == 4
    np.testing.assert_allclose(sols[singular, 5], 2.5)


def test_shoulder_singularity() -> None:
    """Wrist centre exactly d4 from joint 1's axis (the two joint-1 branches merge)."""
    q2, q3 = -math.pi / 2, 0.1
    s234 = -(A2 * math.cos(q2) + A3 * math.cos(q2 + q3)) / D5  # wrist centre's arm-plane x = 0
    q = np.array([0.7, q2, q3, math.asin(s234) - q2 - q3, 1.1, -0.4])
    p5 = forward_kinematics(q) @ np.array([0, 0, -0.0823, 1.0])
    assert abs(math.hypot(p5[0], p5[1]) - D4) < 1e-12
    _check_solves(q, 1e-6)


@pytest.mark.parametrize("q3", [0.0, math.pi, -math.pi])
def test_elbow_singularity(q3: float) -> None:
    """Arm stretched or folded (|cos q3| = 1): the two elbow branches merge."""
    _check_solves(np.array([-0.3, -0.9, q3, 0.5, -1.2, 0.3]), 1e-6)


# ------------------------------------------------------------------------ scene use
def test_tool_down_over_the_workspace(arm: UR5Kinematics, bullet) -> None:
    """The scene's use: cup tip at workspace points, tool pointing down (TOOL_DOWN), seeded
    from the scene's rest pose; PyBullet puts the cup exactly there."""
    np.testing.assert_allclose(quat_to_matrix(TOOL_DOWN), np.diag([1.0, -1.0, -1.0]), atol=1e-15)
    rest = np.array([0.0, -1.9, 1.9, -1.57, -1.57, 0.0])
    q_ref = arm.ik(HOME, TOOL_DOWN, rest)
    assert q_ref is not None
    for x in np.linspace(0.30, 0.70, 5):
        for y in np.linspace(-0.40, 0.40, 5):
            for z in (0.0175, 0.1, 0.3):
                target = np.array([x, y, z])
                sol = arm.ik(target, TOOL_DOWN, q_ref)
                assert sol is not None
                T = _bullet_cup_pose(bullet, sol)
                np.testing.assert_allclose(T[:3, 3], target, atol=1e-6)
                np.testing.assert_allclose(T[:3, 2], [0, 0, -1], atol=1e-6)
                # the nearest branch stays on the seed's side: no joint jumps by more than pi/2
                assert np.abs(sol - q_ref).max() < math.pi / 2


def test_bad_shapes_raise(arm: UR5Kinematics) -> None:
    with pytest.raises(ValueError):
        forward_kinematics(np.zeros(5))
    with pytest.raises(ValueError):
        all_solutions(np.eye(3))
    with pytest.raises(ValueError):
        arm.ik(np.zeros(3), np.zeros(5), np.zeros(6))
    with pytest.raises(ValueError):
        UR5Kinematics(np.eye(4), np.eye(4), np.ones(6), -np.ones(6))


def test_position_solver_equals_ik(arm: UR5Kinematics) -> None:
    """The fixed-orientation fast path gives ik's answer (and its None out of reach)."""
    solve = arm.position_solver(TOOL_DOWN)
    rng = np.random.default_rng(7)
    q_ref = np.array([0.0, -1.9, 1.9, -1.57, -1.57, 0.0])
    for p in rng.uniform([-0.9, -0.9, -0.3], [0.9, 0.9, 0.9], size=(300, 3)):
        a, b = arm.ik(p, TOOL_DOWN, q_ref), solve(p, q_ref)
        assert (a is None) == (b is None)
        if a is not None:
            assert np.abs(a - b).max() < 1e-12
            assert np.linalg.norm(arm.fk(b)[:3, 3] - p) < 1e-9
    assert solve([np.nan, 0.0, 0.2], q_ref) is None
