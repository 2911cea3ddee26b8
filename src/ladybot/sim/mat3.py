"""3-vector and 3x3-matrix arithmetic on plain floats, for the per-step physics code.

A numpy call on 3 or 9 numbers costs ~1 µs of overhead (``np.linalg.solve`` ~15 µs), far more
than the arithmetic; the held box's spring (:meth:`ladybot.sim.gripper.SuctionGripper.apply`)
does a few dozen such operations every step. Here a matrix is a row-major 9-tuple (what
``pybullet.getMatrixFromQuaternion`` returns), a vector a 3-tuple; the results are the same
numbers as numpy's up to rounding.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

Vec = Sequence[float]
Mat = Sequence[float]


def cross(a: Vec, b: Vec) -> tuple[float, float, float]:
    """a x b."""
    a0, a1, a2 = a
    b0, b1, b2 = b
    return a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0


def mv(m: Mat, v: Vec) -> tuple[float, float, float]:
    """m @ v."""
    x, y, z = v
    return (m[0] * x + m[1] * y + m[2] * z, m[3] * x + m[4] * y + m[5] * z, m[6] * x + m[7] * y + m[8] * z)


def mtv(m: Mat, v: Vec) -> tuple[float, float, float]:
    """m.T @ v."""
    x, y, z = v
    return (m[0] * x + m[3] * y + m[6] * z, m[1] * x + m[4] * y + m[7] * z, m[2] * x + m[5] * y + m[8] * z)


def mm(a: Mat, b: Mat) -> tuple[float, ...]:
    """a @ b."""
    return (
        a[0] * b[0] + a[1] * b[3] + a[2] * b[6],
        a[0] * b[1] + a[1] * b[4] + a[2] * b[7],
        a[0] * b[2] + a[1] * b[5] + a[2] * b[8],
        a[3] * b[0] + a[4] * b[3] + a[5] * b[6],
        a[3] * b[1] + a[4] * b[4] + a[5] * b[7],
        a[3] * b[2] + a[4] * b[5] + a[5] * b[8],
        a[6] * b[0] + a[7] * b[3] + a[8] * b[6],
        a[6] * b[1] + a[7] * b[4] + a[8] * b[7],
        a[6] * b[2] + a[7] * b[5] + a[8] * b[8],
    )


def mtm(a: Mat, b: Mat) -> tuple[float, ...]:
    """a.T @ b."""
    return (
        a[0] * b[0] + a[3] * b[3] + a[6] * b[6],
        a[0] * b[1] + a[3] * b[4] + a[6] * b[7],
        a[0] * b[2] + a[3] * b[5] + a[6] * b[8],
        a[1] * b[0] + a[4] * b[3] + a[7] * b[6],
        a[1] * b[1] + a[4] * b[4] + a[7] * b[7],
        a[1] * b[2] + a[4] * b[5] + a[7] * b[8],
        a[2] * b[0] + a[5] * b[3] + a[8] * b[6],
        a[2] * b[1] + a[5] * b[4] + a[8] * b[7],
        a[2] * b[2] + a[5] * b[5] + a[8] * b[8],
    )


def mmt(a: Mat, b: Mat) -> tuple[float, ...]:
    """a @ b.T."""
    return (
        a[0] * b[0] + a[1] * b[1] + a[2] * b[2],
        a[0] * b[3] + a[1] * b[4] + a[2] * b[5],
        a[0] * b[6] + a[1] * b[7] + a[2] * b[8],
        a[3] * b[0] + a[4] * b[1] + a[5] * b[2],
        a[3] * b[3] + a[4] * b[4] + a[5] * b[5],
        a[3] * b[6] + a[4] * b[7] + a[5] * b[8],
        a[6] * b[0] + a[7] * b[1] + a[8] * b[2],
        a[6] * b[3] + a[7] * b[4] + a[8] * b[5],
        a[6] * b[6] + a[7] * b[7] + a[8] * b[8],
    )


def solve(a: Mat, b: Vec) -> tuple[float, float, float]:
    """x with a @ x = b, by the adjugate (for the well-conditioned systems of the physics code;
    a singular ``a`` raises ZeroDivisionError)."""
    a0, a1, a2, a3, a4, a5, a6, a7, a8 = a
    c0, c3, c6 = a4 * a8 - a5 * a7, a5 * a6 - a3 * a8, a3 * a7 - a4 * a6
    inv_det = 1.0 / (a0 * c0 + a1 * c3 + a2 * c6)
    c1, c4, c7 = a2 * a7 - a1 * a8, a0 * a8 - a2 * a6, a1 * a6 - a0 * a7
    c2, c5, c8 = a1 * a5 - a2 * a4, a2 * a3 - a0 * a5, a0 * a4 - a1 * a3
    x, y, z = b
    return ((c0 * x + c1 * y + c2 * z) * inv_det, (c3 * x + c4 * y + c5 * z) * inv_det,
            (c6 * x + c7 * y + c8 * z) * inv_det)


def rotvec(r: Mat) -> tuple[float, float, float]:
    """Rotation vector (axis x angle) [rad] of the rotation matrix ``r``."""
    c = min(1.0, max(-1.0, (r[0] + r[4] + r[8] - 1.0) / 2.0))
    angle = math.acos(c)
    v0, v1, v2 = r[7] - r[5], r[2] - r[6], r[3] - r[1]
    s = math.sin(angle)
    f = 0.5 if s < 1e-9 else angle / (2.0 * s)
    return v0 * f, v1 * f, v2 * f
