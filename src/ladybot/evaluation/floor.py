"""The error floor of a straight path under Gaussian pose noise (``docs/error_floor.md``).

A box on a straight path at constant speed, observed on ``W + 1`` equally spaced frames with
i.i.d. noise ``N(0, sigma^2)`` per axis: the least-squares line fit extrapolated ``L`` frames past
the last frame has, per axis, the variance of the OLS prediction

    sigma^2 * (1 / n + (L + W / 2)^2 / S_tt),   n = W + 1,   S_tt = n (n^2 - 1) / 12,

which is also the Cramér-Rao bound for that model (the fit is linear, unbiased and efficient).
An axis the fit holds at the window mean (``z`` in the planar fit of
:func:`ladybot.evaluation.references.constant_velocity`) has variance ``sigma^2 / n``.

The repository scores a box by the Euclidean distance of its 3-D position
(:func:`ladybot.evaluation.metrics.pose_errors`), averaged over windows: :func:`line_fit_floor`
returns that expected distance (``statistic="mean"``) or its root mean square (``"rms"``).
Everything here is a pure function of its arguments.
"""

from __future__ import annotations

import math

import numpy as np

from ladybot.errors import LadybotError

STATISTICS = ("mean", "rms")


def line_fit_axis_variance(sigma: float, window_frames: int, lookahead_frames) -> np.ndarray:
    """Per-axis variance (m^2) of the line fit's extrapolation ``lookahead_frames`` past the last frame.

    ``window_frames`` is ``W``: the fit sees ``W + 1`` frames ``-W..0``. ``lookahead_frames``: a
    number or an array of ``L`` (frames); the result has its shape.
    """
    if window_frames < 1:
        raise LadybotError(f"a line fit needs window_frames >= 1 (two frames), got {window_frames}")
    if not sigma >= 0:
        raise LadybotError(f"sigma must be >= 0, got {sigma}")
    n = window_frames + 1
    s_tt = n * (n * n - 1) / 12.0
    lead = np.asarray(lookahead_frames, float) + window_frames / 2.0  # distance from the window's centre
    return sigma * sigma * (1.0 / n + lead * lead / s_tt)


def expected_norm(variances) -> float:
    """``E ||X||`` for ``X ~ N(0, diag(variances))``, by one exact 1-D integral.

    Uses ``sqrt(q) = (1 / (2 sqrt(pi))) * int_0^inf (1 - exp(-s q)) s^(-3/2) ds``, whose
    expectation under the Gaussian is ``1 - prod_i (1 + 2 s v_i)^(-1/2)``; with ``s = e^u`` the
    integrand decays exponentially both ways and the trapezoid rule on 1001 points is accurate to ~1e-10.
    """
    v = np.asarray(variances, float).ravel()
    if v.size == 0 or np.any(v < 0):
        raise LadybotError(f"variances must be a non-empty list of values >= 0, got {variances}")
    top = float(v.max())
    if top == 0.0:
        return 0.0
    u = np.linspace(-50.0, 50.0, 1001) - math.log(top)
    f = -np.expm1(-0.5 * np.log1p(2.0 * np.exp(u)[:, None] * v[None, :]).sum(axis=1)) * np.exp(-0.5 * u)
    integral = float(np.sum((f[1:] + f[:-1]) * np.diff(u)) / 2.0)  # trapezoid rule
    return integral / (2.0 * math.sqrt(math.pi))


def line_fit_floor(
    sigma: float, window_frames: int, lookahead_frames, dims: int = 3, held_dims: int = 0,
    statistic: str = "mean",
) -> float | np.ndarray:
    """The least-squares line fit's error (m) on a straight path, for each look-ahead.

    ``dims``: axes the line is fitted on; ``held_dims``: axes held at the window's mean (the
    truth constant on them). The repository's references: ``constant_velocity`` is
    ``dims=3``, its planar form and the linear class's model fit ``dims=2, held_dims=1``.
    ``statistic``: ``"mean"`` the expected Euclidean norm of the error (what
    :func:`ladybot.evaluation.metrics.pose_errors` averages), ``"rms"`` its root mean square
    (``sqrt(dims * v_line + held_dims * sigma^2 / n)``). A scalar look-ahead gives a float, an
    array one value per entry; the floor of a test set is the mean over its windows' look-aheads.
    """
    if statistic not in STATISTICS:
        raise LadybotError(f"statistic must be one of {', '.join(STATISTICS)}, got {statistic!r}")
    if dims < 0 or held_dims < 0 or dims + held_dims < 1:
        raise LadybotError(f"need dims, held_dims >= 0 and at least one axis, got {dims}, {held_dims}")
    v_line = line_fit_axis_variance(sigma, window_frames, lookahead_frames)
    v_held = sigma * sigma / (window_frames + 1)
    if statistic == "rms":
        out = np.sqrt(dims * v_line + held_dims * v_held)
    else:
        uniq, inverse = np.unique(np.atleast_1d(v_line).ravel(), return_inverse=True)  # few distinct L
        per = np.array([expected_norm([v] * dims + [v_held] * held_dims) for v in uniq])
        out = per[inverse].reshape(np.shape(v_line))
    return float(out) if np.ndim(out) == 0 else out
