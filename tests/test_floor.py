"""The analytic floor of the line fit (docs/error_floor.md) against a seeded Monte-Carlo least-squares fit."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ladybot.errors import LadybotError
from ladybot.evaluation.floor import expected_norm, line_fit_axis_variance, line_fit_floor
from ladybot.evaluation.metrics import pose_errors
from ladybot.evaluation.references import constant_velocity

SIGMA, W = 0.01, 50


def _straight_windows(rng, b: int, lookahead: np.ndarray, window: int = W):
    """``b`` noisy straight paths at table-top speeds: observed ``(b, W+1, 3)``, truth at ``+L``."""
    t = np.arange(-window, 1, dtype=float)
    start = rng.uniform(0.3, 0.7, (b, 3))
    start[:, 2] = 0.0175
    heading = rng.uniform(0, 2 * np.pi, b)
    vel = rng.uniform(0.3, 0.4, b)[:, None] / 240.0 * np.c_[np.cos(heading), np.sin(heading), np.zeros(b)]
    true = start[:, None, :] + vel[:, None, :] * t[None, :, None]
    observed = true + SIGMA * rng.standard_normal(true.shape)
    future = start + vel * lookahead[:, None]
    return observed, future


@pytest.mark.parametrize("lookahead", [1, 75, 150])
def test_axis_variance_matches_monte_carlo_fit(lookahead: int) -> None:
    rng = np.random.default_rng(24)
    b = 20000
    lk = np.full(b, lookahead)
    obs, fut = _straight_windows(rng, b, lk)
    err = constant_velocity(obs, lk) - fut  # (b, 3)
    var_mc = err.var(axis=0, ddof=0)  # per axis; each is chi^2 with b dof: relative SE sqrt(2 / b) = 1 %
    expected = line_fit_axis_variance(SIGMA, W, lookahead)
    assert np.all(np.abs(var_mc / expected - 1) < 0.04), (var_mc, expected)


def test_mean_norm_floor_matches_monte_carlo_over_uniform_lookahead() -> None:
    """The repo's statistic: mean 3-D Euclidean error over windows with L ~ U{1..150}."""
    rng = np.random.default_rng(7)
    b = 30000
    lk = rng.integers(1, 151, b)
    obs, fut = _straight_windows(rng, b, lk)
    full = pose_errors(constant_velocity(obs, lk), fut)
    planar = pose_errors(constant_velocity(obs, lk, planar=True), fut)
    floor_full = line_fit_floor(SIGMA, W, lk).mean()
    floor_planar = line_fit_floor(SIGMA, W, lk, dims=2, held_dims=1).mean()
    # relative SE of a mean of b norms is below 0.6 % here; 2 % is > 3 SE and still catches a wrong n
    assert abs(full.mean() / floor_full - 1) < 0.02, (full.mean(), floor_full)
    assert abs(planar.mean() / floor_planar - 1) < 0.02, (planar.mean(), floor_planar)
    # the floor on the windows protocol: 12.3 mm for the planar fit, 15.5 mm for the 3-D line
    assert floor_planar == pytest.approx(0.01228, abs=5e-5)
    assert floor_full == pytest.approx(0.01546, abs=5e-5)
    # the test has the power to see an off-by-one window (W frames instead of W + 1)
    wrong = line_fit_floor(SIGMA, W - 1, lk, dims=2, held_dims=1).mean()
    assert abs(wrong / floor_planar - 1) > 0.02


def test_rms_statistic_matches_monte_carlo() -> None:
    rng = np.random.default_rng(11)
    b = 20000
    lk = np.full(b, 100)
    obs, fut = _straight_windows(rng, b, lk)
    rms = math.sqrt(np.mean(np.sum((constant_velocity(obs, lk, planar=True) - fut) ** 2, axis=1)))
    assert rms == pytest.approx(line_fit_floor(SIGMA, W, 100, dims=2, held_dims=1, statistic="rms"), rel=0.02)


def test_closed_form_is_the_cramer_rao_bound() -> None:
    """sigma^2 g^T (X^T X)^-1 g with the Fisher information of (intercept, slope) is the closed form."""
    t = np.arange(-W, 1, dtype=float)
    x = np.c_[np.ones_like(t), t]
    inv_fisher = SIGMA**2 * np.linalg.inv(x.T @ x)
    for lookahead in (1, 30, 150):
        g = np.array([1.0, lookahead])
        assert g @ inv_fisher @ g == pytest.approx(line_fit_axis_variance(SIGMA, W, lookahead), rel=1e-12)


def test_expected_norm_matches_chi_means_and_scales() -> None:
    assert expected_norm([1.0]) == pytest.approx(math.sqrt(2 / math.pi), rel=1e-9)
    assert expected_norm([1.0, 1.0]) == pytest.approx(math.sqrt(math.pi / 2), rel=1e-9)
    assert expected_norm([1.0, 1.0, 1.0]) == pytest.approx(2 * math.sqrt(2 / math.pi), rel=1e-9)
    assert expected_norm([4e-4, 4e-4, 4e-4]) == pytest.approx(0.02 * 2 * math.sqrt(2 / math.pi), rel=1e-9)
    assert expected_norm([0.0, 0.0]) == 0.0
    z = np.random.default_rng(3).standard_normal((200000, 3)) * np.sqrt([1.0, 1.0, 0.01])
    assert expected_norm([1.0, 1.0, 0.01]) == pytest.approx(np.linalg.norm(z, axis=1).mean(), rel=0.01)


def test_floor_shapes_and_bad_arguments() -> None:
    assert isinstance(line_fit_floor(SIGMA, W, 10), float)
    assert line_fit_floor(SIGMA, W, np.arange(1, 5)).shape == (4,)
    assert line_fit_floor(0.0, W, 10) == 0.0
    assert np.all(np.diff(line_fit_floor(SIGMA, W, np.arange(1, 151))) > 0)  # grows with the look-ahead
    with pytest.raises(LadybotError):
        line_fit_floor(SIGMA, W, 10, statistic="median")
    with pytest.raises(LadybotError):
        line_fit_axis_variance(SIGMA, 0, 10)
    with pytest.raises(LadybotError):
        line_fit_floor(-1.0, W, 10)
    with pytest.raises(LadybotError):
        line_fit_floor(SIGMA, W, 10, dims=0, held_dims=0)
