"""Closed-form inverse kinematics of the UR5 (numpy and the standard library only).

The arm is described by Universal Robots' published DH parameters: frame 0 at the base with
z0 up along joint 1, frame 6 at the tool flange with z6 along joint 6. The module-level
functions work in these DH frames; :class:`UR5Kinematics` adds the fixed transforms from the
simulator's world frame to DH frame 0 (``base_T``) and from DH frame 6 to the tool point, the
suction-cup tip (``tool_T``), and the joint limits.

Units: metres, radians. Poses are (4, 4) homogeneous matrices; quaternions are (x, y, z, w)
as in PyBullet. The 8 analytic branches are indexed ``4 * shoulder + 2 * wrist + elbow``.

:func:`all_solutions` is numpy-vectorised over targets and branches (batches);
:func:`inverse_kinematics` and :meth:`UR5Kinematics.ik` (one target, nearest in-limit branch)
run the same equations on plain floats, which for a single target is several times faster
than numpy's per-call overhead (see benchmarks/bench_ik.py); the tests check both agree.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

D1, A2, A3, D4, D5, D6 = 0.089159, -0.425, -0.39225, 0.10915, 0.09465, 0.0823
"""UR5 DH parameters [m] (d1, a2, a3, d4, d5, d6; every other a and d is 0)."""
_A = (0.0, A2, A3, 0.0, 0.0, 0.0)
_D = (D1, 0.0, 0.0, D4, D5, D6)
_COS_ALPHA = (0.0, 1.0, 1.0, 0.0, 0.0, 1.0)
_SIN_ALPHA = (1.0, 0.0, 0.0, 1.0, -1.0, 0.0)
"""alpha = (pi/2, 0, 0, pi/2, -pi/2, 0), as exact cosines and sines."""
URDF_JOINT_LIMIT = 3.14159265359
"""|q| bound of every joint in ``ur5_joint_limited_robot.urdf`` (pi as the URDF writes it) [rad]."""
CUP_LENGTH = 0.05
"""Suction cup length: tool0 to the cup tip along tool0's z [m] (as scene.py builds it)."""

_TWO_PI = 2.0 * math.pi
_EDGE = 1e-10
"""Slack of the reach tests (|cos q3| <= 1, wrist centre >= d4 off joint 1's axis, in m^2):
a target this close to the edge of the workspace is still solved, on the edge."""
_WRIST_SINGULAR = 1e-12
"""|sin q5| below which joints 2, 3, 4 and 6 are parallel and q6 is free (taken from q_ref)."""
_S1 = np.array([1.0, 1.0, 1.0, 1.0, -1.0, -1.0, -1.0, -1.0])
_S5 = np.array([1.0, 1.0, -1.0, -1.0, 1.0, 1.0, -1.0, -1.0])
_S3 = np.array([1.0, -1.0, 1.0, -1.0, 1.0, -1.0, 1.0, -1.0])
"""Branch signs (8,): shoulder (joint 1), wrist (sin q5), elbow (sin q3)."""
_NS1, _NS5 = -_S1, -_S5
_PHASE1 = np.array([[0.5 * math.pi], [0.0], [0.0], [-0.5 * math.pi]])
_PHASE6 = np.array([[math.pi], [1.5 * math.pi]])
"""sin(t + phase) gives (c1, s1, s1, -c1) and (-s6, -c6) in one call each."""
_REACH = A2 * A2 + A3 * A3
_INV_2A2A3 = 0.5 / (A2 * A3)


# --------------------------------------------------------------------------- DH frames
def forward_kinematics(q: np.ndarray) -> np.ndarray:
    """Pose of DH frame 6 (flange) in DH frame 0: q (6,) or (B, 6) [rad] -> (4, 4) or (B, 4, 4)."""
    q = np.asarray(q, dtype=float)
    if q.shape[-1] != 6 or q.ndim not in (1, 2):
        raise ValueError(f"q must be (6,) or (B, 6), got {q.shape}")
    qb = q.reshape(-1, 6)
    c, s = np.cos(qb), np.sin(qb)
    T = np.zeros((qb.shape[0], 4, 4))
    T[:, 0, 0] = T[:, 1, 1] = T[:, 2, 2] = T[:, 3, 3] = 1.0
    A = np.zeros_like(T)
    A[:, 3, 3] = 1.0
    for i in range(6):
        ca, sa = _COS_ALPHA[i], _SIN_ALPHA[i]
        ci, si = c[:, i], s[:, i]
        A[:, 0, 0], A[:, 0, 1], A[:, 0, 2], A[:, 0, 3] = ci, -si * ca, si * sa, _A[i] * ci
        A[:, 1, 0], A[:, 1, 1], A[:, 1, 2], A[:, 1, 3] = si, ci * ca, -ci * sa, _A[i] * si
        A[:, 2, 1], A[:, 2, 2], A[:, 2, 3] = sa, ca, _D[i]
        T = T @ A
    return T[0] if q.ndim == 1 else T


def _arm_branches(
    R: np.ndarray, t1: np.ndarray, h: float | np.ndarray, z5: float | np.ndarray, q6_free: float | np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Joints 2 to 6 of the 8 branches, given joint 1.

    R: (..., 3, 3) flange rotation in frame 0; t1: (..., 8) joint 1 [rad]; h: float or (..., 1),
    distance [m] of the wrist centre p5 to joint 1's axis within the arm plane; z5: float or
    (..., 1), p5's height above frame 1 (p5_z - d1) [m]. Returns angles (6, ..., 8) [rad], not
    wrapped (within +-3 pi), and reach (..., 8): False where |cos q3| > 1 or a number is not
    finite (so every angle of a reachable branch is finite).
    """
    trig1 = np.sin(t1[..., None, :] + _PHASE1)  # rows c1, s1, s1, -c1
    # joint 5: with z1 = (s1, -c1, 0), cos q5 = a . z1 and |sin q5| = |(n . z1, o . z1)|
    noa = np.swapaxes(R[..., :2, :], -1, -2) @ trig1[..., 2:, :]  # (..., 3, 8): n.z1, o.z1, a.z1
    nw, ow = noa[..., 0, :], noa[..., 1, :]
    s5 = np.hypot(nw, ow)
    t5 = np.arctan2(s5 * _S5, noa[..., 2, :])
    # joint 6, free at the wrist singularity
    t6 = np.arctan2(ow * _NS5, nw * _S5)
    singular = s5 < _WRIST_SINGULAR
    if singular.any():
        t6 = np.where(singular, np.asarray(q6_free, dtype=float)[..., None], t6)
    z4 = R[..., :, :2] @ np.sin(t6[..., None, :] + _PHASE6)  # (..., 3, 8): joint 4's axis -s6 n - c6 o
    # planar 2R arm (joints 2, 3) reaching frame 4's origin p5 - d5 z4 in the arm plane (x1, y1)
    z4x1 = z4[..., 0, :] * trig1[..., 0, :] + z4[..., 1, :] * trig1[..., 1, :]  # x1 = (c1, s1, 0)
    z4z = z4[..., 2, :]
    t234 = np.arctan2(z4x1, -z4z)
    x = h * _NS1 - D5 * z4x1  # p5 . x1 = -+h
    y = z5 - D5 * z4z
    c3 = (x * x + y * y - _REACH) * _INV_2A2A3
    reach = np.abs(c3) <= 1.0 + _EDGE
    c3 = np.minimum(np.maximum(c3, -1.0), 1.0)
    s3 = np.sqrt(1.0 - c3 * c3) * _S3
    t3 = np.arctan2(s3, c3)
    t2 = np.arctan2(y, x) - np.arctan2(A3 * s3, A2 + A3 * c3)
    return np.array((t1, t2, t3, t234 - t2 - t3, t5, t6)), reach


def _branches_batch(T: np.ndarray, q6_free: float | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The 8 branches for flange poses T (B, 4, 4): angles (6, B, 8) [rad] and ok (B, 8).

    Joint 1: the wrist centre p5 lies d4 off the arm plane, which gives two mirror solutions.
    """
    p5 = T[:, :3, 3] - D6 * T[:, :3, 2]
    p5x, p5y = p5[:, 0:1], p5[:, 1:2]
    h2 = p5x * p5x + p5y * p5y - D4 * D4  # squared distance of p5 to joint 1's axis in the arm plane
    h = np.sqrt(np.maximum(h2, 0.0))
    t1 = (np.arctan2(p5y, p5x) + 0.5 * math.pi) + np.arctan2(h, D4) * _S1
    q, reach = _arm_branches(T[:, :3, :3], t1, h, p5[:, 2:3] - D1, q6_free)
    return q, reach & (h2 >= -_EDGE)


def all_solutions(T: np.ndarray, q6_free: float | np.ndarray = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """All 8 analytic IK branches for flange poses in DH frame 0 (joint limits ignored).

    Vectorised over targets and branches. T: (4, 4) or (B, 4, 4). q6_free: q6 [rad] (scalar or
    (B,)) used where the wrist is singular (sin q5 = 0: q6 is then free and joint 4 takes up
    the rest). Returns q (8, 6) or (B, 8, 6) [rad], every angle in [-pi, pi], and valid (8,) or
    (B, 8) bool: False for a branch with no solution (out of reach), whose q row is zeros.
    Branch index: 4 * shoulder + 2 * wrist + elbow.
    """
    T = np.asarray(T, dtype=float)
    if T.shape[-2:] != (4, 4) or T.ndim not in (2, 3):
        raise ValueError(f"T must be (4, 4) or (B, 4, 4), got {T.shape}")
    q, ok = _branches_batch(T.reshape(-1, 4, 4), np.asarray(q6_free, dtype=float).reshape(-1))
    for j in (0, 1, 3, 5):  # joints 3 and 5 come from arctan2, already in [-pi, pi]
        q[j] -= _TWO_PI * np.rint(q[j] * (1.0 / _TWO_PI))
    q = np.ascontiguousarray(np.where(ok[..., None], np.moveaxis(q, 0, -1), 0.0))  # zeros where no solution
    return (q[0], ok[0]) if T.ndim == 2 else (q, ok)


def nearest_solution(
    q: np.ndarray, valid: np.ndarray, q_ref: np.ndarray, lower: np.ndarray, upper: np.ndarray
) -> np.ndarray | None:
    """The branch of ``q`` (8, 6) nearest to ``q_ref`` (6,) within [lower, upper] (6,) [rad].

    Each joint is shifted by the multiple of 2 pi that brings it nearest q_ref; a copy outside
    the limits is moved 2 pi back towards them (the nearest copy inside, if any). Distance is
    Euclidean over the 6 joints. Returns q (6,), or None when no valid branch fits the limits.
    (Vectorised twin of the selection inside :func:`inverse_kinematics`.)
    """
    q, valid = np.asarray(q, dtype=float), np.asarray(valid, dtype=bool)
    q_ref, lower, upper = (np.asarray(v, dtype=float) for v in (q_ref, lower, upper))
    c = q_ref + ((q - q_ref + math.pi) % _TWO_PI - math.pi)  # each joint's copy nearest q_ref
    c = np.where(c < lower, c + _TWO_PI, c)
    c = np.where(c > upper, c - _TWO_PI, c)
    d = c - q_ref
    cost = np.where(valid & ((c >= lower) & (c <= upper)).all(axis=1), (d * d).sum(axis=1), np.inf)
    i = int(cost.argmin())
    return c[i] if cost[i] < np.inf else None


def _near(q: float, ref: float, lower: float, upper: float) -> float | None:
    """Angle q [rad] moved by 2 pi k next to ref inside [lower, upper], as in
    :func:`nearest_solution`; None when no copy fits (or q is not finite)."""
    c = ref + ((q - ref + math.pi) % _TWO_PI - math.pi)
    if c < lower:
        c += _TWO_PI
    elif c > upper:
        c -= _TWO_PI
    return c if lower <= c <= upper else None


def _solve_nearest(
    R: list[list[float]], p: list[float], q_ref: list[float], lower: list[float], upper: list[float]
) -> np.ndarray | None:
    """Scalar hot path of :func:`inverse_kinematics`: the same equations as
    :func:`_arm_branches` for one flange pose (R 3 rows, p 3 floats, in DH frame 0), walking
    the branch tree (shoulder, wrist, elbow) nearest-first and pruning a subtree once its
    partial squared distance to q_ref reaches the best so far. For one target plain floats
    beat numpy, whose per-call overhead (~0.4 us per ufunc on 8 numbers) outweighs the work.
    """
    (nx, ox, ax), (ny, oy, ay), (nz, oz, az) = R
    p5x, p5y, z5 = p[0] - D6 * ax, p[1] - D6 * ay, p[2] - D6 * az - D1
    h2 = p5x * p5x + p5y * p5y - D4 * D4
    if not h2 >= -_EDGE:  # wrist centre closer than d4 to joint 1's axis, or not finite
        return None
    h = math.sqrt(h2) if h2 > 0.0 else 0.0
    phi, psi = math.atan2(p5y, p5x) + 0.5 * math.pi, math.atan2(h, D4)
    r1, r2, r3, r4, r5, r6 = q_ref
    l1, l2, l3, l4, l5, l6 = lower
    u1, u2, u3, u4, u5, u6 = upper
    best, bound = None, math.inf
    shoulders = []
    for shoulder in (1.0, -1.0):
        t1 = phi + shoulder * psi
        q1 = _near(t1, r1, l1, u1)
        if q1 is not None:
            shoulders.append(((q1 - r1) ** 2, shoulder, t1, q1))
    shoulders.sort()
    for k1, shoulder, t1, q1 in shoulders:
        if k1 >= bound:
            break
        c1, s1 = math.cos(t1), math.sin(t1)
        # joint 5: with z1 = (s1, -c1, 0), cos q5 = a . z1 and |sin q5| = |(n . z1, o . z1)|
        nw, ow, aw = nx * s1 - ny * c1, ox * s1 - oy * c1, ax * s1 - ay * c1
        s5 = math.hypot(nw, ow)
        wrists = []
        for wrist in (1.0, -1.0):
            t6 = math.atan2(-wrist * ow, wrist * nw) if s5 >= _WRIST_SINGULAR else r6
            q5, q6 = _near(math.atan2(wrist * s5, aw), r5, l5, u5), _near(t6, r6, l6, u6)
            if q5 is not None and q6 is not None:
                wrists.append((k1 + (q5 - r5) ** 2 + (q6 - r6) ** 2, wrist, t6, q5, q6))
        wrists.sort()
        for k56, _, t6, q5, q6 in wrists:
            if k56 >= bound:
                break
            # joint 4's axis z4 = -s6 n - c6 o; planar 2R arm to frame 4's origin p5 - d5 z4
            s6, c6 = math.sin(t6), math.cos(t6)
            z4x1 = -(s6 * (nx * c1 + ny * s1) + c6 * (ox * c1 + oy * s1))  # z4 . x1, x1 = (c1, s1, 0)
            z4z = -(s6 * nz + c6 * oz)
            t234 = math.atan2(z4x1, -z4z)
            x, y = -shoulder * h - D5 * z4x1, z5 - D5 * z4z
            c3 = (x * x + y * y - _REACH) * _INV_2A2A3
            if not abs(c3) <= 1.0 + _EDGE:
                continue
            c3 = min(max(c3, -1.0), 1.0)
            s3_abs, t2_base = math.sqrt(1.0 - c3 * c3), math.atan2(y, x)
            for elbow in (1.0, -1.0):
                s3 = elbow * s3_abs
                t3 = math.atan2(s3, c3)
                t2 = t2_base - math.atan2(A3 * s3, A2 + A3 * c3)
                q2, q3, q4 = _near(t2, r2, l2, u2), _near(t3, r3, l3, u3), _near(t234 - t2 - t3, r4, l4, u4)
                if q2 is None or q3 is None or q4 is None:
                    continue
                k = k56 + (q2 - r2) ** 2 + (q3 - r3) ** 2 + (q4 - r4) ** 2
                if k < bound:
                    bound, best = k, (q1, q2, q3, q4, q5, q6)
    return None if best is None else np.array(best)


def inverse_kinematics(
    T_target: np.ndarray, q_ref: np.ndarray, lower: np.ndarray | None = None, upper: np.ndarray | None = None
) -> np.ndarray | None:
    """Joint positions (6,) [rad] putting DH frame 6 at ``T_target`` (4, 4) (in DH frame 0).

    Among the (up to 8) analytic branches within [lower, upper] (6,) (default: the URDF's
    +-pi), returns the one nearest ``q_ref`` (6,) (see :func:`nearest_solution`); None when the
    target is out of reach or no branch fits the limits. At the wrist singularity q6 = q_ref[5].
    """
    T = np.asarray(T_target, dtype=float)
    lo = [-URDF_JOINT_LIMIT] * 6 if lower is None else np.asarray(lower, dtype=float).tolist()
    hi = [URDF_JOINT_LIMIT] * 6 if upper is None else np.asarray(upper, dtype=float).tolist()
    return _solve_nearest(T[:3, :3].tolist(), T[:3, 3].tolist(), np.asarray(q_ref, dtype=float).tolist(), lo, hi)


# --------------------------------------------------------------------------- rotations
def quat_to_matrix(quat: np.ndarray) -> np.ndarray:
    """Rotation (3, 3) of a quaternion (4,) (x, y, z, w); it is normalised first."""
    x, y, z, w = np.asarray(quat, dtype=float).tolist()
    s = 2.0 / (x * x + y * y + z * z + w * w)
    return np.array(
        [
            [1.0 - s * (y * y + z * z), s * (x * y - z * w), s * (x * z + y * w)],
            [s * (x * y + z * w), 1.0 - s * (x * x + z * z), s * (y * z - x * w)],
            [s * (x * z - y * w), s * (y * z + x * w), 1.0 - s * (x * x + y * y)],
        ]
    )


def _rpy(r: float, p: float, y: float) -> np.ndarray:
    """URDF roll-pitch-yaw (fixed axes x, y, z) as a rotation (3, 3)."""
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def _axis_angle(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rotation (3, 3) by ``angle`` [rad] about the unit ``axis`` (3,)."""
    x, y, z = axis
    c, s = math.cos(angle), math.sin(angle)
    C = 1.0 - c
    return np.array(
        [
            [c + x * x * C, x * y * C - z * s, x * z * C + y * s],
            [y * x * C + z * s, c + y * y * C, y * z * C - x * s],
            [z * x * C - y * s, z * y * C + x * s, c + z * z * C],
        ]
    )


def _pose(R: np.ndarray, p) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = p
    return T


def _inv(T: np.ndarray) -> np.ndarray:
    """Inverse of a rigid transform (4, 4)."""
    R = T[:3, :3]
    return _pose(R.T, -R.T @ T[:3, 3])


# --------------------------------------------------------------------------- URDF
@dataclass(frozen=True)
class _Chain:
    """Kinematic chain from a URDF's root link to a tip link."""

    steps: tuple[tuple[np.ndarray, np.ndarray | None], ...]
    """(origin (4, 4), unit axis (3,) or None for a fixed joint), root to tip."""
    lower: np.ndarray
    upper: np.ndarray

    def poses(self, q: np.ndarray) -> tuple[np.ndarray, list[np.ndarray]]:
        """Tip pose (4, 4) in the root frame for q (6,), and each revolute joint's frame (4, 4)."""
        T, frames, k = np.eye(4), [], 0
        for origin, axis in self.steps:
            T = T @ origin
            if axis is not None:
                frames.append(T)
                T = T @ _pose(_axis_angle(axis, float(q[k])), np.zeros(3))
                k += 1
        return T, frames


def _parse_chain(text: str, tip_link: str) -> _Chain:
    root = ET.fromstring(text)
    by_child = {j.find("child").get("link"): j for j in root.iter("joint") if j.find("child") is not None}
    joints, link = [], tip_link
    while link in by_child:
        j = by_child[link]
        joints.append(j)
        link = j.find("parent").get("link")
    if not joints:
        raise ValueError(f"URDF has no joint chain ending at link {tip_link!r}")
    steps, lower, upper = [], [], []
    for j in reversed(joints):
        org = j.find("origin")
        xyz = [float(v) for v in (org.get("xyz", "0 0 0") if org is not None else "0 0 0").split()]
        rpy = [float(v) for v in (org.get("rpy", "0 0 0") if org is not None else "0 0 0").split()]
        kind = j.get("type")
        if kind == "fixed":
            steps.append((_pose(_rpy(*rpy), xyz), None))
        elif kind in ("revolute", "continuous"):
            ax = j.find("axis")
            axis = np.array([float(v) for v in (ax.get("xyz") if ax is not None else "1 0 0").split()])
            lim = j.find("limit")
            lo = float(lim.get("lower", -math.inf)) if kind == "revolute" and lim is not None else -math.inf
            hi = float(lim.get("upper", math.inf)) if kind == "revolute" and lim is not None else math.inf
            steps.append((_pose(_rpy(*rpy), xyz), axis / np.linalg.norm(axis)))
            lower.append(lo)
            upper.append(hi)
        else:
            raise ValueError(f"joint {j.get('name')!r} of type {kind!r} is not supported")
    if len(lower) != 6:
        raise ValueError(f"chain to {tip_link!r} has {len(lower)} revolute joints, not 6")
    return _Chain(tuple(steps), np.array(lower), np.array(upper))


def _dh_base_in_root(chain: _Chain) -> np.ndarray:
    """DH frame 0 (4, 4) in the URDF root frame, from joint 1 and 2's axes at q = 0.

    z0 is joint 1's axis; joint 2's axis is -y0 (alpha1 = pi/2); frame 1's origin, where the
    two axes meet, lies d1 above frame 0's origin.
    """
    _, (f1, f2, *_) = chain.poses(np.zeros(6))
    ax = [s[1] for s in chain.steps if s[1] is not None]
    u1, u2 = f1[:3, :3] @ ax[0], f2[:3, :3] @ ax[1]
    p1, p2 = f1[:3, 3], f2[:3, 3]
    y0 = -(u2 - (u2 @ u1) * u1)
    y0 /= np.linalg.norm(y0)
    # point of joint 1's axis nearest joint 2's axis
    b, w = u1 @ u2, p1 - p2
    t = (b * (u2 @ w) - (u1 @ w)) / (1.0 - b * b)
    origin = p1 + t * u1 - D1 * u1
    return _pose(np.column_stack([np.cross(y0, u1), y0, u1]), origin)


# --------------------------------------------------------------------------- arm
@dataclass(frozen=True)
class UR5Kinematics:
    """The UR5 as simulated: DH kinematics between fixed base and tool transforms.

    base_T: (4, 4) DH frame 0 in the world (simulator base) frame. tool_T: (4, 4) the tool
    point (cup tip) in DH frame 6. lower, upper: (6,) joint limits [rad].
    """

    base_T: np.ndarray
    tool_T: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    _base_rt: np.ndarray = field(init=False, repr=False)
    _tool_rt: np.ndarray = field(init=False, repr=False)
    _limits: tuple[list[float], list[float]] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        for name, shape in (("base_T", (4, 4)), ("tool_T", (4, 4)), ("lower", (6,)), ("upper", (6,))):
            v = np.array(getattr(self, name), dtype=float)
            if v.shape != shape:
                raise ValueError(f"{name} must be {shape}, got {v.shape}")
            v.setflags(write=False)
            object.__setattr__(self, name, v)
        if np.any(self.lower > self.upper):
            raise ValueError("lower joint limits must not exceed the upper ones")
        for name, T in (("base_T", self.base_T), ("tool_T", self.tool_T)):
            if np.abs(T[:3, :3] @ T[:3, :3].T - np.eye(3)).max() > 1e-9 or np.any(T[3] != (0.0, 0.0, 0.0, 1.0)):
                raise ValueError(f"{name} must be a rigid transform")
        object.__setattr__(self, "_base_rt", self.base_T[:3, :3].T.copy())
        object.__setattr__(self, "_tool_rt", self.tool_T[:3, :3].T.copy())
        object.__setattr__(self, "_limits", (self.lower.tolist(), self.upper.tolist()))

    @classmethod
    def default(cls, cup_length: float = CUP_LENGTH) -> UR5Kinematics:
        """The arm of scene.py: example-robot-data's ``ur5_joint_limited_robot.urdf`` (base at the
        world origin) with the suction cup at ``tool0``.

        Its DH frame 0 is ``base_link`` (= PyBullet's base frame) turned by pi about z (the
        URDF's ``base`` link), and ``tool0`` is DH frame 6 itself (to 1e-11: the URDF writes
        pi/2 as 1.57079632679), so the cup tip is ``cup_length`` [m] along z6.
        :meth:`from_urdf` derives the same from the file; the tests check they agree.
        """
        base = _pose(np.diag([-1.0, -1.0, 1.0]), np.zeros(3))
        tool = _pose(np.eye(3), (0.0, 0.0, cup_length))
        limit = np.full(6, URDF_JOINT_LIMIT)
        return cls(base, tool, -limit, limit)

    @classmethod
    def from_urdf(cls, path: str | Path, tip_link: str = "suction_cup") -> UR5Kinematics:
        """The arm of a UR5 URDF file, with the tool point at ``tip_link``'s origin."""
        return cls.from_urdf_string(Path(path).read_text(), tip_link)

    @classmethod
    def from_urdf_string(cls, text: str, tip_link: str = "suction_cup") -> UR5Kinematics:
        """The arm of a UR5 URDF (its text), tool point at ``tip_link``; limits from the URDF.

        Raises ValueError unless the URDF's chain equals the DH model between fixed transforms
        (to 1e-9 m / rad at random configurations), i.e. it is a UR5 whose joint zeros and
        directions are the DH ones.
        """
        chain = _parse_chain(text, tip_link)
        base = _dh_base_in_root(chain)
        tip0, _ = chain.poses(np.zeros(6))
        tool = _inv(base @ forward_kinematics(np.zeros(6))) @ tip0
        arm = cls(base, tool, chain.lower, chain.upper)
        rng = np.random.default_rng(0)
        for q in rng.uniform(-math.pi, math.pi, (8, 6)):
            err = np.abs(chain.poses(q)[0] - arm.fk(q)).max()
            if err > 1e-9:
                raise ValueError(f"URDF chain to {tip_link!r} does not match the UR5 DH model (error {err:.2e})")
        return arm

    def fk(self, q: np.ndarray) -> np.ndarray:
        """World pose of the tool point: q (6,) or (B, 6) [rad] -> (4, 4) or (B, 4, 4)."""
        return self.base_T @ forward_kinematics(q) @ self.tool_T

    def _flange_target(self, position: np.ndarray, orientation: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Flange rotation (3, 3) and position (3,) in DH frame 0 for a tool-point target."""
        R = np.asarray(orientation, dtype=float)
        if R.shape == (4,):
            R = quat_to_matrix(R)
        elif R.shape != (3, 3):
            raise ValueError(f"orientation must be a quaternion (4,) or a rotation (3, 3), got {R.shape}")
        # flange = base^-1 @ target @ tool^-1
        R06 = self._base_rt @ R @ self._tool_rt
        p06 = self._base_rt @ (np.asarray(position, dtype=float) - self.base_T[:3, 3]) - R06 @ self.tool_T[:3, 3]
        return R06, p06

    def all_solutions(self, position: np.ndarray, orientation: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """All 8 branches q (8, 6) [rad] and valid (8,) for the tool point at ``position`` (3,)
        [m] with ``orientation`` (quaternion (4,) x, y, z, w or rotation (3, 3)); limits ignored."""
        R06, p06 = self._flange_target(position, orientation)
        return all_solutions(_pose(R06, p06))

    def ik(self, position: np.ndarray, orientation: np.ndarray, q_ref: np.ndarray) -> np.ndarray | None:
        """Joint positions (6,) [rad] within the limits putting the tool point at ``position`` (3,)
        [m] with ``orientation`` (quaternion (4,) x, y, z, w, e.g. scene.TOOL_DOWN, or rotation
        (3, 3)), nearest ``q_ref`` (6,) [rad]; None when out of reach or outside the limits."""
        if not all(map(math.isfinite, np.asarray(position, dtype=float).tolist())):
            return None
        R06, p06 = self._flange_target(position, orientation)
        return _solve_nearest(R06.tolist(), p06.tolist(), np.asarray(q_ref, dtype=float).tolist(), *self._limits)

    def position_solver(self, orientation: np.ndarray) -> Callable[[Sequence[float], Sequence[float]], np.ndarray | None]:
        """:meth:`ik` for one fixed tool ``orientation`` (quaternion (4,) or rotation (3, 3)):
        returns ``solve(position, q_ref)`` -> q (6,) or None, the same solution with the flange
        rotation and the base/tool offsets precomputed and the flange position on plain floats
        (the per-step path of the simulated arm, whose cup always points down)."""
        R06, _ = self._flange_target(np.zeros(3), orientation)
        rows = R06.tolist()
        (m00, m01, m02), (m10, m11, m12), (m20, m21, m22) = self._base_rt.tolist()
        o0, o1, o2 = (self._base_rt @ self.base_T[:3, 3] + R06 @ self.tool_T[:3, 3]).tolist()
        lower, upper = self._limits
        isfinite = math.isfinite

        def solve(position: Sequence[float], q_ref: Sequence[float]) -> np.ndarray | None:
            x, y, z = (float(v) for v in position)
            if not (isfinite(x) and isfinite(y) and isfinite(z)):
                return None
            p = [m00 * x + m01 * y + m02 * z - o0, m10 * x + m11 * y + m12 * z - o1,
                 m20 * x + m21 * y + m22 * z - o2]
            return _solve_nearest(rows, p, [float(v) for v in q_ref], lower, upper)

        return solve
