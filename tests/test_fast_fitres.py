"""The folded numpy path of ``fitres`` matches the torch module, and the grasp adapter uses it.

Tolerances (windows with observation noise, as the network is trained with): the same top slot,
logits within 1e-4, the offset within 1e-6 m at the 99th percentile (float32 in both, different
summation orders; measured 8e-6 and 3e-7 at sigma = 1 mm). Noise-free windows are not compared:
there a box's circle residual is float32 rounding noise in either path, and the two paths'
outputs differ by centimetres (see ``ladybot.predictors.fast_fitres``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from ladybot.model.ladynet import ModelSpec, build_model
from ladybot.predictors.fast_fitres import FastFitRes
from ladybot.predictors.ladynet import LaDyNetPredictor
from ladybot.predictors.network import LoadedRun
from ladybot.training.runs import Run
from ladybot.windows.base import TABLETOP_WINDOW


def _model(embed: int = 8, floor: float | None = None) -> torch.nn.Module:
    """A fitres network with a fitted-looking normaliser and a non-zero pose head (its init is 0);
    ``floor``: the fit-quality floor (None: none, as a run saved before the floor existed)."""
    spec = ModelSpec(pose_features=3 * 50 * 3, embed_dim=embed, n_select=3, out_dim=3, window=50,
                     input_transform="integrate", arch="fitres")
    torch.manual_seed(0)
    model = build_model(spec).eval()
    g = torch.Generator().manual_seed(1)
    with torch.no_grad():
        model.in_mean.copy_(0.01 * torch.randn(spec.pose_features + 1, generator=g))
        model.in_std.copy_(0.02 + 0.05 * torch.rand(spec.pose_features + 1, generator=g))
        model.fit_mean.fill_(-9.0)
        model.fit_std.copy_(0.2 + 0.4 * torch.rand(9, generator=g))
        model.out_scale.copy_(torch.tensor([0.05, 0.1, 0.01]))
        model.pose_head.weight.copy_(0.05 * torch.randn(model.pose_head.weight.shape, generator=g))
        model.pose_head.bias.copy_(torch.tensor([0.3, 0.1, -0.1, 0.0]))
        if floor is not None:
            model.fit_floor.fill_(floor)
    return model


def _windows(n: int, sigma: float, seed: int = 0) -> list[tuple[np.ndarray, float]]:
    """``n`` observed windows (3, 51, 3): a line (0.35 m/s), a circle (5 cm, 10.5 rad/s), a box at
    rest, plus N(0, sigma) noise, and a look-ahead in (0, 150/240] s each."""
    rng = np.random.default_rng(seed)
    out = []
    t = np.arange(51) / 240.0
    for _ in range(n):
        h = rng.uniform(0, 2 * np.pi)
        lin = np.c_[0.5 + 0.35 * t * np.cos(h), 0.35 * t * np.sin(h), np.full(51, 0.0175)]
        w, a0 = rng.choice([-1.0, 1.0]) * rng.uniform(10, 11), rng.uniform(0, 2 * np.pi)
        circ = np.c_[0.4 + 0.05 * np.cos(a0 + w * t), -0.2 + 0.05 * np.sin(a0 + w * t), np.full(51, 0.0175)]
        rest = np.tile([0.6, 0.3, 0.0175], (51, 1))
        obs = np.stack([lin, circ, rest]) + rng.normal(0.0, sigma, (3, 51, 3))
        out.append((obs, float(rng.uniform(1 / 240, 150 / 240))))
    return out


def _torch(model, obs, look, emb):
    pose = torch.from_numpy(np.diff(obs, axis=1).astype(np.float32).reshape(1, -1))
    with torch.no_grad():
        logits, offset = model.predict(pose, torch.tensor([look], dtype=torch.float32),
                                       None if emb is None else torch.from_numpy(emb)[None])
    return logits[0].numpy(), offset[0].numpy()


@pytest.mark.parametrize("sigma", [0.001, 0.01])
def test_fast_fitres_matches_torch_on_noisy_windows(sigma):
    model = _model()
    emb = np.random.default_rng(3).standard_normal(8).astype(np.float32)
    fast = FastFitRes(model)
    fast.prime(emb)
    dl, do = [], []
    for obs, look in _windows(200, sigma):
        want_l, want_o = _torch(model, obs, look, emb)
        got_l, got_o = fast.logits_offset(obs, look)
        assert int(np.argmax(got_l)) == int(np.argmax(want_l))
        dl.append(np.abs(got_l - want_l).max())
        do.append(np.abs(got_o - want_o).max())
    assert max(dl) < 1e-4
    assert np.percentile(do, 99) < 1e-6
    scores, pos = fast.predict(*_windows(1, sigma, seed=9)[0])
    assert scores.sum() == pytest.approx(1.0) and pos.shape == (3,)


@pytest.mark.parametrize("sigma", [0.0, 0.001])
def test_fast_fitres_applies_the_quality_floor(sigma):
    """With the network's floor on the fit quality, noise-free windows (whose residuals are
    rounding noise, below the floor) match too: both paths read them as the floor. The offset
    differs where the chosen box's best circle speeds tie (a straight line fits +w and -w alike)
    and rounding picks one, an untrained gate mixing in that circle: which windows tie depends on
    the CPU's kernels (a few of 100 where this test was written, 11 of 100 on an AVX2 EPYC), so at least 80 of the
    100 must match."""
    model = _model(floor=-11.0)
    emb = np.random.default_rng(3).standard_normal(8).astype(np.float32)
    fast = FastFitRes(model)
    fast.prime(emb)
    dl, do = [], []
    for obs, look in _windows(100, sigma, seed=5):
        want_l, want_o = _torch(model, obs, look, emb)
        got_l, got_o = fast.logits_offset(obs, look)
        assert int(np.argmax(got_l)) == int(np.argmax(want_l))
        dl.append(np.abs(got_l - want_l).max())
        do.append(np.abs(got_o - want_o).max())
    assert max(dl) < 1e-4
    assert np.median(do) < 1e-7 and np.mean(np.array(do) < 1e-6) >= 0.8
    assert np.all(fast._q >= np.log(2 * 51 * np.exp(-11.0)) - 1e-5)  # the floor binds (in _fits' units)


def test_fast_fitres_without_language_and_refusals():
    model = _model(embed=0)
    fast = FastFitRes(model)
    fast.prime(None)
    obs, look = _windows(1, 0.005)[0]
    want_l, want_o = _torch(model, obs, look, None)
    got_l, got_o = fast.logits_offset(obs, look)
    np.testing.assert_allclose(got_l, want_l, atol=1e-4)
    np.testing.assert_allclose(got_o, want_o, atol=1e-6)
    from ladybot.errors import LadybotError

    with pytest.raises(LadybotError, match="prime"):
        FastFitRes(_model()).logits_offset(obs, look)
    with pytest.raises(LadybotError, match="embedding"):
        FastFitRes(_model()).prime(None)


class _Enc:
    name, key, dim = "fake", "fake-0", 8

    def encode(self, texts):
        return np.stack([np.random.default_rng(len(t)).standard_normal(8).astype(np.float32) for t in texts])


def test_grasp_adapter_uses_the_fitres_fast_path_and_agrees_with_torch():
    model = _model()
    lr = LoadedRun(Run(Path("fake-run"), {"train": {}}, model, torch.device("cpu")), TABLETOP_WINDOW, _Enc(),
                   ("linear", "circular"), "tabletop")
    fast, slow = LaDyNetPredictor(lr, "pick the sliding box"), LaDyNetPredictor(lr, "pick the sliding box", fast=False)
    assert isinstance(fast.fast, FastFitRes) and slow.fast is None
    for obs, look in _windows(20, 0.005, seed=4):
        s1, p1 = fast.predict(obs, look)
        s2, p2 = slow.predict(obs, look)
        assert int(np.argmax(s1)) == int(np.argmax(s2))
        np.testing.assert_allclose(s1, s2, atol=1e-4)
        np.testing.assert_allclose(p1, p2, atol=1e-4)
