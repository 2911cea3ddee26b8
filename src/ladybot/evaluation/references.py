"""Reference predictors on the same windows: constant velocity and the true motion model's fit.

Both are pure functions of the observed window, no training: a floor-free yardstick for the
pose head (``docs/metrics.md``).
"""

from __future__ import annotations

import numpy as np


def constant_velocity(observed: np.ndarray, lookahead: np.ndarray) -> np.ndarray:
    """Least-squares line through each window, extrapolated ``lookahead`` frames past its end.

    ``observed: (B, F, 3)`` positions at frames ``-F+1..0``; ``lookahead: (B,)`` frames.
    Returns ``(B, 3)``.
    """
    f = observed.shape[1]
    t = np.arange(-f + 1, 1, dtype=float)
    tc = t - t.mean()
    mean = observed.mean(axis=1)  # (B, 3)
    slope = np.einsum("f,bfd->bd", tc, observed) / (tc @ tc)
    return mean + slope * (lookahead[:, None] - t.mean())


def circle_fit(
    observed: np.ndarray, lookahead: np.ndarray, fps: float, omega_range: tuple[float, float] = (10.0, 11.0),
    n_omega: int = 41,
) -> np.ndarray:
    """Fit uniform circular motion to each window and extrapolate (``docs/metrics.md``).

    For each signed angular speed on a grid over ``±omega_range`` the model
    ``x = cx + a cos(wt) - b sin(wt)``, ``y = cy + b cos(wt) + a sin(wt)`` is linear in
    ``(cx, cy, a, b)``: solve it by least squares, keep the speed with the smallest residual.
    ``observed: (B, F, 3)``, ``lookahead: (B,)`` frames -> ``(B, 3)``.
    """
    b, f, _ = observed.shape
    t = np.arange(-f + 1, 1, dtype=float) / fps
    xy = observed[:, :, :2].reshape(b, 2 * f)  # x0, y0, x1, y1 ...
    omegas = np.concatenate([np.linspace(*omega_range, n_omega), -np.linspace(*omega_range, n_omega)])
    best_res = np.full(b, np.inf)
    best = np.zeros((b, 2))
    t_future = lookahead / fps
    for w in omegas:
        c, s = np.cos(w * t), np.sin(w * t)
        a = np.zeros((2 * f, 4))
        a[0::2] = np.c_[np.ones(f), np.zeros(f), c, -s]
        a[1::2] = np.c_[np.zeros(f), np.ones(f), s, c]
        pinv = np.linalg.pinv(a)  # (4, 2F)
        params = xy @ pinv.T  # (B, 4)
        res = ((xy - params @ a.T) ** 2).sum(axis=1)
        better = res < best_res
        if np.any(better):
            cf, sf = np.cos(w * t_future[better]), np.sin(w * t_future[better])
            p = params[better]
            best[better] = np.c_[p[:, 0] + p[:, 2] * cf - p[:, 3] * sf, p[:, 1] + p[:, 3] * cf + p[:, 2] * sf]
            best_res[better] = res[better]
    z = observed[:, :, 2].mean(axis=1)
    return np.c_[best, z]
