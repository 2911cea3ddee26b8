"""Small statistics shared by every stage that reports a rate."""

from __future__ import annotations

import math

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
