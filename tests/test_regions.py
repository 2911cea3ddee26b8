"""Split-conformal future-position regions (ladybot/evaluation/regions.py), on seeded synthetic errors."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ladybot.errors import LadybotError
from ladybot.evaluation.regions import (
    calibrate,
    conformal_quantile,
    coverage,
    coverage_by_bin,
    line_residual_rms,
    lookahead_bin,
)

EDGES = (1, 31, 61, 91, 121, 151)


def _errors(rng, n: int, hetero: bool = False):
    """Exchangeable 3-D error norms that grow with the look-ahead; ``hetero``: a per-window scale."""
    lk = rng.integers(1, 151, n)
    scale = 0.003 + 0.0001 * lk
    d = np.exp(rng.normal(0.0, 0.6, n)) if hetero else np.ones(n)
    err = np.linalg.norm(rng.standard_normal((n, 3)), axis=1) * scale * d
    return err, lk, d


def test_conformal_quantile_is_the_finite_sample_order_statistic() -> None:
    s = np.arange(1.0, 20.0)  # n = 19
    assert conformal_quantile(s, 0.1) == 18.0  # ceil(20 * 0.9) = 18
    assert conformal_quantile(s, 0.05) == 19.0  # ceil(20 * 0.95) = 19
    assert conformal_quantile(np.arange(1.0, 16.0), 0.1) == 15.0  # ceil(16 * 0.9) = 15, not 14
    assert math.isinf(conformal_quantile(np.arange(10.0), 0.05))  # ceil(11 * 0.95) = 11 > 10
    with pytest.raises(LadybotError):
        conformal_quantile(s, 0.0)
    with pytest.raises(LadybotError):
        conformal_quantile(np.array([]), 0.1)


def test_small_calibration_sets_keep_the_guarantee_on_average() -> None:
    """n = 15, eps = 0.1: expected coverage is 15/16 = 0.9375 >= 0.9; the plain 90 % quantile gives 14/16."""
    rng = np.random.default_rng(5)
    trials = 4000
    cal, test = rng.exponential(size=(trials, 15)), rng.exponential(size=(trials, 50))
    r = np.array([conformal_quantile(c, 0.1) for c in cal])
    cover = (test <= r[:, None]).mean()
    # per-trial coverage is Beta(15, 1): sd 0.06, so the mean of 4000 has sd 0.001
    assert cover == pytest.approx(15 / 16, abs=0.005)
    naive = np.quantile(cal, 0.9, axis=1, method="inverted_cdf")
    assert (test <= naive[:, None]).mean() < 0.9


@pytest.mark.parametrize("eps", [0.05, 0.1])
@pytest.mark.parametrize("normalised", [False, True])
def test_coverage_on_exchangeable_errors_is_within_wilson_of_target(eps: float, normalised: bool) -> None:
    rng = np.random.default_rng(24 + int(100 * eps) + normalised)
    e_val, lk_val, d_val = _errors(rng, 20000, hetero=True)
    e_test, lk_test, d_test = _errors(rng, 5000, hetero=True)
    reg = calibrate(e_val, lk_val, EDGES, eps, d_val if normalised else None)
    out = coverage_by_bin(reg, e_test, lk_test, d_test if normalised else None)
    row = out["all"]
    assert row["n"] == 5000 and row["target"] == pytest.approx(1 - eps)
    assert row["target_in_interval"], row
    assert row["wilson_low"] <= row["coverage"] <= row["wilson_high"]
    assert len(out["bins"]) == 5 and sum(b["n"] for b in out["bins"]) == 5000
    # each bin is calibrated on its own: coverage within 3 points of the target in every bin
    assert all(abs(b["coverage"] - (1 - eps)) < 0.03 for b in out["bins"]), out["bins"]
    # the radii grow with the look-ahead, as the errors do
    assert all(np.diff([b["radius_mean_m"] for b in out["bins"]]) > 0)


def test_normalised_radii_tighten_when_difficulty_explains_the_spread() -> None:
    rng = np.random.default_rng(3)
    e_val, lk_val, d_val = _errors(rng, 20000, hetero=True)
    e_test, lk_test, d_test = _errors(rng, 5000, hetero=True)
    plain = coverage_by_bin(calibrate(e_val, lk_val, EDGES, 0.1), e_test, lk_test)["all"]
    norm = coverage_by_bin(calibrate(e_val, lk_val, EDGES, 0.1, d_val), e_test, lk_test, d_test)["all"]
    assert norm["radius_mean_m"] < 0.85 * plain["radius_mean_m"], (norm, plain)
    assert norm["target_in_interval"] and plain["target_in_interval"]
    # a difficulty unrelated to the errors buys nothing: no tighter than 0.95 of the plain radius
    noise = np.exp(rng.normal(0.0, 0.6, (2, 20000)))
    unrel = coverage_by_bin(calibrate(e_val, lk_val, EDGES, 0.1, noise[0]), e_test, lk_test, noise[1][:5000])["all"]
    assert unrel["radius_mean_m"] > 0.95 * plain["radius_mean_m"]


def test_coverage_counts_and_refusals() -> None:
    row = coverage(np.array([0.1, 0.2, 0.3, 0.4]), np.array([0.2, 0.2, 0.2, 0.5]), target=0.9)
    assert (row["covered"], row["n"], row["coverage"]) == (3, 4, 0.75)
    assert row["target_in_interval"] is True  # Wilson(3, 4) is 0.30-0.95
    with pytest.raises(LadybotError):
        coverage(np.zeros(3), np.zeros(2))
    with pytest.raises(LadybotError):
        lookahead_bin(np.array([0, 5]), EDGES)
    with pytest.raises(LadybotError):
        calibrate(np.ones(10), np.full(10, 5), EDGES, 0.1)  # bins past the first are empty
    reg = calibrate(np.ones(40), np.repeat([5, 40, 70, 100, 130], 8), EDGES, 0.1, np.ones(40))
    with pytest.raises(LadybotError):
        reg.radii(np.array([5]))  # normalised regions need the difficulty
    assert reg.to_dict()["normalised"] is True and reg.to_dict()["n"] == [8] * 5
    assert reg.to_dict()["radius"] == [None] * 5  # n = 8 at eps 0.1 needs ceil(8.1) = 9 > 8: no finite radius


def test_line_residual_rms_is_sigma_on_a_line_and_grows_on_a_circle() -> None:
    rng = np.random.default_rng(1)
    t = np.arange(51, dtype=float)
    line = np.stack([0.4 + 0.0015 * t, 0.1 - 0.0005 * t, np.full(51, 0.0175)], axis=1)
    obs = line[None] + 0.01 * rng.standard_normal((2000, 51, 3))
    r = line_residual_rms(obs)
    # planar RMS residual of a 2-parameter fit: sigma * sqrt(2 (n - 2) / n)
    assert r.mean() == pytest.approx(0.01 * math.sqrt(2 * 49 / 51), rel=0.01)
    ang = 10.5 * t / 240.0
    circle = np.stack([0.5 + 0.04 * np.cos(ang), 0.04 * np.sin(ang), np.full(51, 0.0175)], axis=1)
    assert line_residual_rms(circle[None])[0] > 0.002 > line_residual_rms(line[None])[0]
