from dataclasses import replace

import numpy as np

from ladybot.data.episodes import TabletopDataConfig, generate_episodes
from ladybot.windows.base import TABLETOP_WINDOW
from ladybot.windows.tabletop import observed_to_input, tabletop_windows


def _eps(n=4):
    return generate_episodes(TabletopDataConfig(episodes=n, seed=11))


def test_shapes_and_frame_ranges():
    eps = _eps()
    w = tabletop_windows(eps.positions, eps.classes, np.random.default_rng(0), TABLETOP_WINDOW, keep_observed=True)
    b = 4 * (400 - 1 - 50)
    assert w.x.shape == (b, 3, 50, 3) and w.target.shape == (b, 2, 3) and w.anchor.shape == (b, 3, 3)
    assert w.frame.min() == 50 and w.frame.max() == 398
    assert w.lookahead.min() >= 1 and w.lookahead.max() <= 150
    assert np.all(w.frame + w.lookahead <= 399)
    assert np.allclose(w.lookahead_s, w.lookahead / 240)


def test_relative_encoding_and_targets_without_noise():
    eps = _eps()
    w = tabletop_windows(eps.positions, eps.classes, np.random.default_rng(1), replace(TABLETOP_WINDOW, noise_sigma=0.0),
                         keep_observed=True)
    rows = np.arange(len(w))
    for i in (0, 777, len(w) - 1):
        e, k, L = w.episode[i], w.frame[i], w.lookahead[i]
        for c in (0, 1):
            slot = w.label[i, c]
            box = eps.box_of_class(c)[e]
            true = eps.positions[e, box]
            assert np.allclose(w.x[i, slot], true[k - 49 : k + 1] - true[k - 50 : k])
            assert np.allclose(w.future[i, c], true[k + L])
            assert np.allclose(w.target[i, c], true[k + L] - true[k], atol=1e-6)
    assert np.allclose(w.anchor[rows, w.label[:, 0]] + w.target[:, 0], w.future[:, 0], atol=1e-6)


def test_noise_is_on_observed_positions_target_uses_true_future():
    eps = _eps(2)
    w = tabletop_windows(eps.positions, eps.classes, np.random.default_rng(2), replace(TABLETOP_WINDOW, noise_sigma=0.01),
                         keep_observed=True)
    rows = np.arange(len(w))
    box = eps.box_of_class(0)[w.episode]  # (B,)
    frames = w.frame[:, None] + np.arange(-50, 1)
    true_window = eps.positions[w.episode[:, None], box[:, None], frames]  # (B, 51, 3)
    noise = w.observed[rows, w.label[:, 0]] - true_window
    assert abs(noise.std() - 0.01) < 0.0005 and abs(noise.mean()) < 0.0005
    true_future = eps.positions[w.episode, box, w.frame + w.lookahead]
    assert np.array_equal(w.future[:, 0], true_future)  # targets are noise-free
    assert np.allclose(w.target[:, 0], true_future - w.observed[rows, w.label[:, 0], -1], atol=1e-6)


def test_label_cannot_be_read_off_input_order():
    eps = _eps(8)
    w = tabletop_windows(eps.positions, eps.classes, np.random.default_rng(3), TABLETOP_WINDOW)
    for c in (0, 1):
        share = np.bincount(w.label[:, c], minlength=3) / len(w)
        assert np.all(np.abs(share - 1 / 3) < 0.03)


def test_fresh_draws_differ_fixed_seed_repeats():
    eps = _eps(2)
    cfg = TABLETOP_WINDOW
    a = tabletop_windows(eps.positions, eps.classes, np.random.default_rng(5), cfg)
    b = tabletop_windows(eps.positions, eps.classes, np.random.default_rng(5), cfg)
    c = tabletop_windows(eps.positions, eps.classes, np.random.default_rng(6), cfg)
    assert np.array_equal(a.x, b.x) and np.array_equal(a.lookahead, b.lookahead)
    assert not np.array_equal(a.lookahead, c.lookahead) and not np.allclose(a.x, c.x)


def test_observed_to_input_checks():
    import pytest

    from ladybot.errors import LadybotError

    obs = np.cumsum(np.ones((3, 51, 3)), axis=1)
    assert np.allclose(observed_to_input(obs), 1.0)
    with pytest.raises(LadybotError):
        observed_to_input(np.ones((3, 51, 2)))
    bad = obs.copy()
    bad[0, 3, 1] = np.nan
    with pytest.raises(LadybotError):
        observed_to_input(bad)
