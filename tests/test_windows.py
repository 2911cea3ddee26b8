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
    assert w.frame.min() >= 50 and w.frame.max() <= 398
    assert w.lookahead.min() >= 1 and w.lookahead.max() <= 150
    assert np.all(w.frame + w.lookahead <= 399)
    assert np.allclose(w.lookahead_s, w.lookahead / 240)


def test_uniform_lookahead_is_uniform_for_every_window():
    """L ~ U{1..150} whatever k: the mean is 75.5 frames and no window is capped."""
    from ladybot.windows.tabletop import sample_frames

    ep, k, la = sample_frames(np.random.default_rng(0), 200, 400, TABLETOP_WINDOW)
    assert ep.size == k.size == la.size == 200 * 349
    assert la.min() == 1 and la.max() == 150 and np.all(k >= 50) and np.all(k + la <= 399)
    counts = np.bincount(la, minlength=151)[1:]
    expected = la.size / 150
    chi2 = ((counts - expected) ** 2 / expected).sum()
    assert chi2 < 210  # 149 degrees of freedom: p < 0.001 above ~ 210
    assert abs(la.mean() - 75.5) < 0.3
    # given L, k is uniform over the frames that leave room for it
    long_ = la == 150
    assert k[long_].max() == 249 and abs(k[long_].mean() - (50 + 249) / 2) < 5


def test_capped_lookahead_is_the_old_protocol():
    from ladybot.windows.tabletop import sample_frames

    ep, k, la = sample_frames(np.random.default_rng(0), 200, 400, replace(TABLETOP_WINDOW, lookahead_sampling="capped"))
    assert np.array_equal(k[:349], np.arange(50, 399))  # every k once per episode
    capped = np.minimum(150, 399 - k) < 150
    assert abs(capped.mean() - 0.427) < 0.001 and abs(la.mean() - 60.0) < 1.0


def test_unknown_lookahead_sampling_and_short_episodes_are_refused():
    import pytest

    from ladybot.errors import LadybotError
    from ladybot.windows.tabletop import sample_frames

    with pytest.raises(LadybotError, match="look-ahead sampling"):
        replace(TABLETOP_WINDOW, lookahead_sampling="triangular")
    with pytest.raises(LadybotError, match="no room"):
        sample_frames(np.random.default_rng(0), 1, 150, TABLETOP_WINDOW)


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


def test_training_noise_levels_draw_one_sigma_per_window_and_leave_the_paper_protocol_alone():
    eps = _eps(2)
    mixed = replace(TABLETOP_WINDOW, train_noise_levels=(0.0, 0.01))
    w = tabletop_windows(eps.positions, eps.classes, np.random.default_rng(2), mixed, keep_observed=True)
    box = eps.box_of_class(0)[w.episode]
    frames = w.frame[:, None] + np.arange(-50, 1)
    err = w.observed[np.arange(len(w)), w.label[:, 0]] - eps.positions[w.episode[:, None], box[:, None], frames]
    per_window = err.reshape(len(w), -1).std(axis=1)
    clean = per_window == 0
    assert 0.4 < clean.mean() < 0.6  # about half the windows are noise-free, the others at 1 cm
    assert np.all(np.abs(per_window[~clean] - 0.01) < 0.004)
    # an explicit sigma (evaluation) ignores the levels; without levels the draws are the paper's
    fixed = tabletop_windows(eps.positions, eps.classes, np.random.default_rng(2), mixed, noise_sigma=0.01)
    paper = tabletop_windows(eps.positions, eps.classes, np.random.default_rng(2), TABLETOP_WINDOW)
    assert np.array_equal(fixed.x, paper.x) and np.array_equal(fixed.label, paper.label)
    assert "train_noise_levels" not in TABLETOP_WINDOW.to_dict()
    assert type(mixed)(**mixed.to_dict()) == mixed
