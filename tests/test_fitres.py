"""The fitres predictor's fit-quality features: floored at their training range."""

import numpy as np
import pytest
import torch

from ladybot.data.episodes import TabletopDataConfig, generate_episodes
from ladybot.model.fitres import FitResidual
from ladybot.model.ladynet import ModelSpec
from ladybot.windows.base import TABLETOP_WINDOW
from ladybot.windows.tabletop import tabletop_windows


def _model_and_windows():
    eps = generate_episodes(TabletopDataConfig(episodes=3, seed=5))
    noisy = tabletop_windows(eps.positions, eps.classes, np.random.default_rng(0), TABLETOP_WINDOW)
    clean = tabletop_windows(eps.positions, eps.classes, np.random.default_rng(1), TABLETOP_WINDOW, noise_sigma=0.0)
    spec = ModelSpec(arch="fitres", pose_features=3 * 50 * 3, n_select=3, out_dim=3, window=50, frame_dim=3,
                     embed_dim=0)
    torch.manual_seed(0)
    m = FitResidual(spec)
    pose = torch.from_numpy(noisy.x.reshape(len(noisy), -1))
    look = torch.from_numpy(noisy.lookahead_s)
    m.fit_normaliser(pose, look, torch.from_numpy(noisy.target[:, 0]))
    return m, pose, look, torch.from_numpy(clean.x.reshape(len(clean), -1)), torch.from_numpy(clean.lookahead_s)


def _features(m, pose, look):
    q = m.fits(pose, look)[2].reshape(len(pose), -1)
    return (torch.maximum(q, m.fit_floor) - m.fit_mean) / m.fit_std


def test_noise_free_windows_stay_inside_the_training_range_of_the_fit_features():
    m, pose, look, clean_pose, clean_look = _model_and_windows()
    train = _features(m, pose, look)
    clean = _features(m, clean_pose, clean_look)
    raw = (m.fits(clean_pose, clean_look)[2].reshape(len(clean_pose), -1) - m.fit_mean) / m.fit_std
    assert raw.min() < train.min() - 5  # unfloored, a clean window is far below anything trained on
    assert torch.all(clean >= train.min(0).values - 1e-5)


def test_load_weights_refuses_a_fitres_checkpoint_that_lacks_a_tensor(monkeypatch, tmp_path):
    from ladybot.errors import LadybotError
    from ladybot.training import runs

    m, *_ = _model_and_windows()
    monkeypatch.setattr(runs, "weights_path", lambda run_dir: tmp_path / "weights.safetensors")
    monkeypatch.setattr(runs, "check_normaliser", lambda tensors, run_dir: None)
    full = dict(m.state_dict())
    monkeypatch.setattr(runs, "load_tensors", lambda path: dict(full))
    fresh = FitResidual(m.spec)
    runs.load_weights(tmp_path, fresh)
    assert torch.equal(fresh.fit_floor, m.fit_floor) and torch.equal(fresh.fit_mean, m.fit_mean)
    for missing in ("fit_floor", "fit_mean"):  # every tensor is required: one run format
        partial = {k: v for k, v in full.items() if k != missing}
        monkeypatch.setattr(runs, "load_tensors", lambda path, partial=partial: dict(partial))
        with pytest.raises(LadybotError, match="different tensors"):
            runs.load_weights(tmp_path, FitResidual(m.spec))
