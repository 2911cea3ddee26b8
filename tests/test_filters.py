"""Filters as predictors: exact on noise-free motion, fitted on training windows, closed-loop adapter."""

import numpy as np
import pytest

from ladybot.predictors.filters import (
    FILTERS,
    FilterParams,
    _transition,
    filter_predict,
    fit_filter_params,
    imm_filter,
    language_prior,
)

FPS = 240.0


def _line(b=4, f=51, speed=0.35, seed=0):
    rng = np.random.default_rng(seed)
    heading = rng.uniform(-np.pi, np.pi, b)
    v = speed * np.c_[np.cos(heading), np.sin(heading), np.zeros(b)]
    t = np.arange(-f + 1, 1) / FPS
    start = np.c_[rng.uniform(0.3, 0.7, b), rng.uniform(-0.3, 0.3, b), np.full(b, 0.0175)]
    return start[:, None] + t[None, :, None] * v[:, None], start, v


def _circle(b=4, f=51, radius=0.03, omega=10.5, seed=0):
    rng = np.random.default_rng(seed)
    centre = np.c_[rng.uniform(0.3, 0.7, b), rng.uniform(-0.3, 0.3, b), np.full(b, 0.0175)]
    phase = rng.uniform(0, 2 * np.pi, b)
    sign = np.where(np.arange(b) % 2 == 0, 1.0, -1.0)

    def at(t):  # t: (..., ) seconds relative to frame k
        a = phase[:, None] + sign[:, None] * omega * np.atleast_2d(t)
        return np.stack([centre[:, :1] + radius * np.cos(a), centre[:, 1:2] + radius * np.sin(a),
                         np.broadcast_to(centre[:, 2:], a.shape)], -1)

    return at(np.arange(-f + 1, 1) / FPS), at, sign


def test_coordinated_turn_transition_is_exact_and_its_jacobian_matches_finite_differences():
    om, r, dt = 10.3, 0.04, 0.2
    s = np.array([[r, 0.0, 0.0, om * r, om]])  # on a circle about the origin, CCW
    new, jac = _transition(s, np.array([dt]), np.array([True]))
    assert np.allclose(new[0, :2], [r * np.cos(om * dt), r * np.sin(om * dt)], atol=1e-12)
    eps = 1e-6
    num = np.zeros((5, 5))
    for j in range(5):
        d = np.zeros(5)
        d[j] = eps
        num[:, j] = (_transition(s + d, np.array([dt]), np.array([True]))[0][0] - _transition(
            s - d, np.array([dt]), np.array([True]))[0][0]) / (2 * eps)
    assert np.allclose(jac[0], num, atol=1e-6)
    cv, jcv = _transition(s, np.array([dt]), np.array([False]))
    assert np.allclose(cv[0, :2], [r, om * r * dt]) and np.allclose(jcv[0, 0, 2], dt)


def test_kalman_cv_recovers_a_noise_free_line():
    obs, start, v = _line()
    look = np.array([1, 30, 90, 150])
    pred = filter_predict("kalman_cv", obs, look, FilterParams(r=1e-4, q_cv=1e-8, v_sd=1.0))
    true = start + v * (look / FPS)[:, None]
    assert np.abs(pred - true).max() < 2e-4


def test_turn_modes_follow_a_noise_free_circle_either_way_round():
    obs, at, sign = _circle()
    look = np.array([10, 60, 120, 150])
    params = FilterParams(r=1e-4, q_ct=1e-6, q_omega=1e-3, omega0=10.5, omega_sd=0.3, p_stay=1.0)
    pred, mu = imm_filter(obs, look, params)
    true = np.stack([at(np.array([look[i] / FPS]))[i, 0] for i in range(4)])
    assert np.linalg.norm(pred - true, axis=1).max() < 1e-3
    # the turn mode of the right direction wins: ct+ for CCW (sign +1), ct- for CW
    assert np.all(np.where(sign > 0, mu[:, 1], mu[:, 2]) > 0.99)


def test_imm_prefers_cv_on_a_line_and_language_prior_shapes_it():
    obs, _, _ = _line(seed=1)
    noisy = obs + 0.01 * np.random.default_rng(2).standard_normal(obs.shape)
    params = FilterParams(r=0.01, q_cv=1e-3, q_ct=1e-3, p_stay=1.0)
    _, mu = imm_filter(noisy, np.full(4, 50), params)
    assert np.all(mu[:, 0] > 0.5)
    assert np.allclose(language_prior("linear", 0.1), [0.9, 0.05, 0.05])
    assert np.allclose(language_prior("circular", 0.1), [0.1, 0.45, 0.45])
    with pytest.raises(ValueError, match="grounded"):
        filter_predict("imm_language", noisy, np.full(4, 50), params)
    with pytest.raises(ValueError, match="unknown filter"):
        filter_predict("particle", noisy, np.full(4, 50), params)


def test_fit_recovers_the_noise_level_and_only_uses_the_windows_given():
    rng = np.random.default_rng(3)
    lin, start, v = _line(b=60, seed=4)
    circ, at, _ = _circle(b=60, seed=5)
    look = rng.integers(1, 151, 120)
    future = np.concatenate([start + v * (look[:60] / FPS)[:, None],
                             np.stack([at(np.array([look[60 + i] / FPS]))[i, 0] for i in range(60)])])
    obs = np.concatenate([lin, circ]) + 0.01 * rng.standard_normal((120, 51, 3))
    cls = np.array(["linear"] * 60 + ["circular"] * 60, dtype=object)
    params, record = fit_filter_params(obs, look, future, cls, FPS, np.full(10, 10.5))
    assert abs(params.r - 0.01) < 0.0005  # residual sd of the line fit
    assert params.omega0 == pytest.approx(10.5)
    for key in ("q_cv", "q_ct_q_omega", "p_stay", "eps"):
        errs = record[key]["mean_error_m"]
        assert record[key]["chosen"] == int(np.argmin(errs))
    # the language-primed IMM is at least as good as the uniform-prior IMM on these windows
    e = {n: np.linalg.norm(filter_predict(n, obs, look, params, cls) - future, axis=1).mean() for n in FILTERS}
    assert e["imm_language"] <= e["imm"] + 1e-9


def test_filter_predictor_tracks_the_box_ladynet_picks():
    from ladybot.predictors.tabletop_filters import FilterPredictor

    lin, start, v = _line(b=1)
    circ, _, _ = _circle(b=1)
    observed = np.concatenate([circ, lin])  # (2, 51, 3): box 1 is the linear one

    class Picker:
        min_s, max_s = 1 / FPS, 150 / FPS

        def predict(self, observed, lookahead_s):
            return np.array([0.2, 0.8]), np.zeros(3)

    pred = FilterPredictor(Picker(), "imm_language", FilterParams(r=1e-4, q_cv=1e-8, p_stay=1.0), "linear")
    scores, pos = pred.predict(observed, 0.25)
    assert np.allclose(scores, [0.2, 0.8])
    assert np.allclose(pos, start[0] + v[0] * 0.25, atol=5e-4)
    _, far = pred.predict(observed, 5.0)  # clamped to the trained 150 frames like LaDyNet's
    assert np.allclose(far, start[0] + v[0] * 150 / FPS, atol=5e-4)


def test_filter_predictor_is_recursive_in_the_loop_and_matches_the_batch_filter():
    from ladybot.predictors.tabletop_filters import FilterPredictor

    rng = np.random.default_rng(9)
    circ, _, _ = _circle(b=3, f=53, seed=3)
    circ = circ + 0.01 * rng.standard_normal(circ.shape)

    class Picker:
        min_s, max_s = 1 / FPS, 150 / FPS

        def predict(self, observed, lookahead_s):
            return np.array([0.1, 0.1, 0.8]), np.zeros(3)

    params = FilterParams(p_stay=0.999, q_ct=1e-3)
    pred = FilterPredictor(Picker(), "imm_language", params, "circular")
    pred.predict(circ[:, 0:51], 0.2)
    pred.predict(circ[:, 0:51], 0.3)  # the same frame again: no step
    _, pos = pred.predict(circ[:, 1:52], 0.2)  # moved on by one frame: one step
    assert pred.steps == 1
    batch = imm_filter(circ[2:3, :52], np.array([0.2 * FPS]), params, prior=language_prior("circular", params.eps))[0]
    assert np.allclose(pos[:2], batch[0, :2], atol=1e-10)
    _, again = pred.predict(circ[:, 2:53][:, ::-1], 0.2)  # not a continuation: re-initialised
    assert pred.steps == 1 and np.all(np.isfinite(again))


def test_fit_on_training_uses_the_training_split_and_caches_on_disk(small_data, tmp_path, monkeypatch):
    from ladybot.predictors import tabletop_filters as tf
    from ladybot.windows.base import TABLETOP_WINDOW

    d, _, _ = small_data
    monkeypatch.setenv("LADYBOT_CACHE", str(tmp_path))
    monkeypatch.setattr(tf, "_FITS", {})
    params, record = tf.fit_on_training(d, TABLETOP_WINDOW, 0.01, per_class=200)
    assert record["split"] == "train" and record["windows"] == {"linear": 200, "circular": 200}
    assert 0.009 < params.r < 0.011  # the training windows' noise, measured
    files = list((tmp_path / "filters").glob("*.json"))
    assert len(files) == 1
    monkeypatch.setattr(tf, "_FITS", {})
    again, _ = tf.fit_on_training(d, TABLETOP_WINDOW, 0.01, per_class=200)  # read back from disk
    assert again == params
    other, _ = tf.fit_on_training(d, TABLETOP_WINDOW, 0.001, per_class=200)  # another noise: another fit
    assert len(list((tmp_path / "filters").glob("*.json"))) == 2 and other.r < 0.002


def test_filters_are_registered_closed_loop_predictors():
    import ladybot.predictors.tabletop_filters  # noqa: F401
    from ladybot.predictors import PREDICTORS, make_predictor
    from ladybot.predictors.tabletop_filters import FilterPredictor

    with pytest.raises(Exception, match="unknown predictor"):
        make_predictor("particle", None, "x")  # (imports every built-in predictor first)
    assert {"ladynet", "kalman_cv", "imm", "imm_language"} <= set(PREDICTORS)
    pred = FilterPredictor(object(), "imm", FilterParams())
    pred.state, pred.last = "something", np.zeros((3, 3))
    pred.reset()
    assert pred.state is None and pred.last is None
