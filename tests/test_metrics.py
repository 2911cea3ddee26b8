"""Metrics and references with hand-computed cases; fixed test windows across variants and runs."""

import numpy as np
import pytest
import torch

from ladybot.evaluation.metrics import pose_errors, score, switch_rate
from ladybot.evaluation.references import circle_fit, constant_velocity
from ladybot.predictors.network import Prediction, predict
from ladybot.windows.base import Windows


def _windows(valid, label, anchor, future) -> Windows:
    b = len(valid)
    return Windows(
        x=np.zeros((b, 3, 2, 3), np.float32), lookahead_s=np.full(b, 0.1, np.float32), valid=np.asarray(valid),
        label=np.asarray(label), target=np.zeros((b, 2, 3), np.float32), future=np.asarray(future, float),
        anchor=np.asarray(anchor, float), episode=np.zeros(b, np.int64), frame=np.zeros(b, np.int64),
        lookahead=np.zeros(b, np.int64),
    )


def test_pose_errors_are_mean_per_joint_euclidean_distances():
    assert np.allclose(pose_errors(np.array([[0.0, 0, 0], [1, 1, 1]]), np.array([[3.0, 4, 0], [1, 1, 1]])), [5, 0])
    # two joints per pose: distances 1 and 3 -> 2
    assert np.allclose(pose_errors(np.array([[0.0, 0, 0, 0, 0, 0]]), np.array([[1.0, 0, 0, 0, 3, 0]])), [2.0])


def test_score_counts_only_valid_windows_and_measures_from_the_chosen_anchor():
    anchor = np.zeros((3, 3, 3))
    anchor[:, 1] = [1.0, 0, 0]  # slot 1 sits at x = 1
    w = _windows(valid=[[True, True], [True, True], [False, True]], label=[[1, 0], [2, 0], [0, 0]], anchor=anchor,
                 future=[[[1.0, 0, 0.3], [0, 0, 0]], [[0.0, 0.4, 0], [0, 0, 0]], [[9.0, 9, 9], [0, 0, 0]]])
    # window 0 picks slot 1 (right) with offset 0 -> error 0.3; window 1 picks slot 1 (wrong, label 2)
    # with offset (-1, 0, 0) -> at the origin, error 0.4; window 2 is not valid for class 0
    pred = Prediction(probs=np.zeros((3, 3)), choice=np.array([1, 1, 0]),
                      offset=np.array([[0.0, 0, 0], [-1.0, 0, 0], [5.0, 5, 5]]))
    s = score(w, 0, pred)
    assert s["n"] == 2 and s["success"] == pytest.approx(0.5) and s["pose_error_m"] == pytest.approx(0.35)


def test_switch_rate_needs_every_class_to_pick_its_own_slot():
    w = _windows(valid=[[True, True]] * 3 + [[True, False]], label=[[0, 1], [0, 1], [2, 0], [0, 0]],
                 anchor=np.zeros((4, 3, 3)), future=np.zeros((4, 2, 3)))
    lin = Prediction(np.zeros((4, 3)), np.array([0, 0, 2, 1]), np.zeros((4, 3)))
    circ = Prediction(np.zeros((4, 3)), np.array([1, 0, 0, 1]), np.zeros((4, 3)))
    # window 0: both right; 1: circular wrong; 2: both right; 3 is not valid for both -> 2/3
    assert switch_rate(w, {0: lin, 1: circ}) == pytest.approx(2 / 3)
    assert switch_rate(w, {0: lin, 1: lin}) == pytest.approx(0.0)  # word-blind: same pick under both


def test_constant_velocity_by_hand():
    # frames -2, -1, 0: x = 0, 2, 1 -> mean 1, slope (-1*0 + 0*2 + 1*1) / 2 = 0.5 per frame
    obs = np.array([[[0.0, 0, 1], [2.0, 0, 0], [1.0, 0, 2]]])
    # at frame L = 1: 1 + 0.5 * (1 - (-1)) = 2; z: mean 1, slope (2 - 1) / 2 = 0.5 -> 2
    assert np.allclose(constant_velocity(obs, np.array([1])), [[2.0, 0.0, 2.0]])
    # planar: the same line in x, y, z held at its mean
    assert np.allclose(constant_velocity(obs, np.array([1]), planar=True), [[2.0, 0.0, 1.0]])
    line = np.arange(-50, 1, dtype=float)[None, :, None] * np.array([0.001, -0.002, 0.0])  # exact line
    assert np.allclose(constant_velocity(line, np.array([150])), [[0.15, -0.3, 0.0]])


def test_circle_fit_recovers_a_noise_free_circle_both_ways():
    fps, r, c = 240.0, 0.02, np.array([0.5, 0.1])
    t = np.arange(-50, 1) / fps
    out = []
    for om in (10.5, -10.5):
        a = 0.3 + om * t
        out.append(np.c_[c[0] + r * np.cos(a), c[1] + r * np.sin(a), np.full(51, 0.0175)])
    look = np.array([48, 150])
    pred = circle_fit(np.stack(out), look, fps)
    for i, om in enumerate((10.5, -10.5)):
        a = 0.3 + om * look[i] / fps
        assert np.allclose(pred[i], [c[0] + r * np.cos(a), c[1] + r * np.sin(a), 0.0175], atol=1e-9)


class _Stub(torch.nn.Module):
    """predict(): logits from the first pose feature, offset = look-ahead (s) on every axis."""

    def predict(self, pose, lookahead_s, embedding):
        self.seen = getattr(self, "seen", 0) + 1
        assert embedding is not None and embedding.shape == (pose.shape[0], 2)
        logits = torch.stack([pose[:, 0], -pose[:, 0], embedding[:, 0]], 1)
        return logits, lookahead_s[:, None].expand(-1, 3)


def test_predict_batches_softmaxes_and_picks_the_argmax():
    x = np.zeros((5, 3, 2, 3), np.float32)
    x[:, 0, 0, 0] = [2.0, -2.0, 0.0, 5.0, -5.0]
    w = _windows(valid=[[True, True]] * 5, label=np.zeros((5, 2), np.int64), anchor=np.zeros((5, 3, 3)),
                 future=np.zeros((5, 2, 3)))
    w.x, w.lookahead_s = x, np.arange(5, dtype=np.float32) / 10
    model = _Stub()
    p = predict(model, w, np.array([1.0, 0.0]), torch.device("cpu"), batch_size=2)
    assert model.seen == 3  # 5 windows in batches of 2
    e = np.exp([[2, -2, 1], [-2, 2, 1], [0, 0, 1], [5, -5, 1], [-5, 5, 1]])
    assert np.allclose(p.probs, e / e.sum(1, keepdims=True), atol=1e-6)
    assert list(p.choice) == [0, 1, 2, 0, 1]
    assert np.allclose(p.offset, np.repeat(np.arange(5)[:, None] / 10, 3, 1), atol=1e-7)


def test_fixed_test_windows_are_identical_across_variants_and_runs(small_data, tmp_path, fake_encoder):
    from ladybot.predictors.network import open_run
    from ladybot.tasks import get_task
    from ladybot.tasks.base import Fold
    from ladybot.tasks.tabletop import TabletopTask
    from ladybot.training.config import resolve_config
    from ladybot.training.loop import train

    d, _, _ = small_data
    task = TabletopTask()
    windows = []
    for variant in ("bag", "no-language"):
        cfg = resolve_config(get_task("tabletop"), "quick", variant=variant, epochs=1, device="cpu", threads=1)
        train(task, d, tmp_path / variant, cfg, encoder=fake_encoder, progress=False)
        lr = open_run(tmp_path / variant, "tabletop", "cpu", encoder=fake_encoder)
        for _ in range(2):  # two evaluations of the same run, each from a fresh load of the data
            windows.append(task.eval_windows(task.load(d), Fold(None), lr.spec, 0.01)[0])
    first = windows[0]
    for w in windows[1:]:
        for name in ("x", "lookahead", "frame", "episode", "label", "future", "anchor", "observed"):
            assert np.array_equal(getattr(w, name), getattr(first, name)), name
