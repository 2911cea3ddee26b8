"""Small statistics shared by every stage that reports a rate."""

from __future__ import annotations

import math

import numpy as np

from ladybot.errors import LadybotError


def wilson_interval(successes: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """Wilson score interval (low, high) for a binomial rate; (0, 1) when n == 0."""
    if n < 0 or not 0 <= successes <= max(n, 0):
        raise LadybotError(f"need 0 <= successes <= n, got {successes} of {n}")
    if n == 0:
        return 0.0, 1.0
    p = successes / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return max(0.0, centre - half), min(1.0, centre + half)


def conformal_quantile(scores: np.ndarray, eps: float) -> float:
    """The split-conformal threshold of nonconformity ``scores`` at miscoverage ``eps``: the
    ``ceil((n + 1)(1 - eps))``-th smallest score (``inf`` when that exceeds ``n``)."""
    if not 0.0 < eps < 1.0:
        raise LadybotError(f"eps must be in (0, 1), got {eps}")
    s = np.sort(np.asarray(scores, float).ravel())
    if s.size == 0 or not np.all(np.isfinite(s)):
        raise LadybotError("conformal calibration needs at least one finite score")
    k = math.ceil((s.size + 1) * (1.0 - eps) - 1e-9)  # the guard keeps e.g. 20 * 0.95 at 19
    return float(s[k - 1]) if k <= s.size else math.inf
