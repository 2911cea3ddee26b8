import numpy as np
import pytest

from ladybot.data.episodes import TabletopDataConfig, generate_episodes, split_indices
from ladybot.data.trajectories import (
    Workspace,
    boxes_overlap,
    circular_trajectory,
    linear_trajectory,
    sample_linear,
    stratified_uniform,
)


def test_stratified_uniform_balances_strata_and_stays_in_range():
    rng = np.random.default_rng(0)
    v = stratified_uniform(rng, 0.3, 0.4, 103, n_strata=10)
    assert v.min() >= 0.3 and v.max() < 0.4
    counts = np.bincount(np.floor((v - 0.3) / 0.01).astype(int), minlength=10)
    assert counts.max() - counts.min() <= 1


def test_linear_trajectory_speed_and_circular_radius():
    dt = 1 / 240
    lin = linear_trajectory(np.array([0.4, 0.0, 0.0175]), 0.3, 0.35, 400, dt)
    speed = np.linalg.norm(np.diff(lin, axis=0), axis=1) / dt
    assert np.allclose(speed, 0.35)
    c = np.array([0.5, 0.1, 0.0175])
    circ = circular_trajectory(c, 0.03, -10.5, 0.2, 400, dt)
    assert np.allclose(np.linalg.norm(circ[:, :2] - c[:2], axis=1), 0.03)
    # clockwise: the cross product of radius and velocity is negative
    r, v = circ[:-1, :2] - c[:2], np.diff(circ[:, :2], axis=0)
    assert np.all(r[:, 0] * v[:, 1] - r[:, 1] * v[:, 0] < 0)


def test_sampled_linear_path_stays_in_workspace():
    ws = Workspace()
    rng = np.random.default_rng(1)
    for _ in range(50):
        p = sample_linear(rng, 0.4, 400, 1 / 240, ws, 0.02)
        assert np.all(ws.contains(p[:, :2], 0.02 - 1e-9))


def test_episodes_ranges_classes_and_no_overlap():
    cfg = TabletopDataConfig(episodes=40, seed=7)
    eps = generate_episodes(cfg)
    assert eps.positions.shape == (40, 3, 400, 3)
    assert np.all(np.sort(eps.classes, axis=1) == [0, 1, 2])
    assert np.all(cfg.workspace.contains(eps.positions[..., :2]))
    assert np.all((eps.speed >= 0.3) & (eps.speed < 0.4))
    assert np.all((np.abs(eps.omega) >= 10) & (np.abs(eps.omega) < 11))
    assert set(np.sign(eps.omega)) == {-1.0, 1.0}
    assert np.all((eps.radius >= 0.01) & (eps.radius <= 0.05))
    for e in range(40):
        assert not boxes_overlap(eps.positions[e], cfg.box_size[:2])
        rest = eps.positions[e, eps.box_of_class(2)[e]]
        assert np.ptp(rest, axis=0).max() == 0
        lin = eps.positions[e, eps.box_of_class(0)[e]]
        assert np.allclose(np.linalg.norm(np.diff(lin, axis=0), axis=1) * 240, eps.speed[e])


def test_generation_is_deterministic_and_seed_dependent():
    a = generate_episodes(TabletopDataConfig(episodes=6, seed=1))
    b = generate_episodes(TabletopDataConfig(episodes=6, seed=1))
    c = generate_episodes(TabletopDataConfig(episodes=6, seed=2))
    assert np.array_equal(a.positions, b.positions)
    assert not np.allclose(a.positions, c.positions)


def test_split_is_by_episode_four_to_one_with_disjoint_seeds():
    cfg = TabletopDataConfig()
    train, test = split_indices(cfg)
    assert len(train) == 96 and len(test) == 24
    assert not set(train) & set(test)
    eps = generate_episodes(TabletopDataConfig(episodes=120))
    assert not set(eps.episode_seed[train]) & set(eps.episode_seed[test])
    assert (eps.target_class[test] == 0).sum() == 12


def test_overlap_detection():
    a = np.zeros((2, 3, 3))
    a[1, :, 0] = 0.05  # 5 cm apart along x, boxes 8.9 cm wide
    assert boxes_overlap(a, (0.089, 0.110))
    a[1, :, 0] = 0.2
    assert not boxes_overlap(a, (0.089, 0.110))


@pytest.mark.parametrize("n", [0, 1])
def test_too_few_episodes_is_an_error(n):
    from ladybot.errors import LadybotError

    with pytest.raises(LadybotError):
        generate_episodes(TabletopDataConfig(episodes=n))
