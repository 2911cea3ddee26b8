"""ONNX export runs in onnxruntime and matches torch; the folded numpy path matches torch."""

import numpy as np
import pytest
import torch

from ladybot.cli import main
from ladybot.model.ladynet import ModelSpec, build_model
from ladybot.predictors.fast import FastMLP


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("export")
    assert main(["data", "tabletop", "--out", str(d / "data"), "--episodes", "10", "--seed", "2"]) == 0
    assert main(["train", "tabletop", "--data", str(d / "data"), "--out", str(d / "run"), "--profile", "quick",
                 "--epochs", "1", "--device", "cpu", "--threads", "1", "--predictor", "mlp"]) == 0
    return d / "run"


def test_onnx_file_matches_torch(run_dir, tmp_path, capsys):
    ort = pytest.importorskip("onnxruntime")
    pytest.importorskip("onnxscript")
    from ladybot.predictors.export import example_inputs
    from ladybot.training.runs import load_run

    out = tmp_path / "ladynet.onnx"
    assert main(["export", "--run", str(run_dir), "--onnx", str(out)]) == 0
    assert "wrote" in capsys.readouterr().out and out.stat().st_size > 100_000
    run = load_run(run_dir, "cpu")
    sess = ort.InferenceSession(str(out), providers=["CPUExecutionProvider"])
    for batch in (1, 7):  # the batch dimension is dynamic
        args = example_inputs(run.spec, batch=batch, seed=batch)
        with torch.no_grad():
            logits, offset = run.model.predict(*args)
        got = sess.run(["logits", "offset"], {n: a.numpy() for n, a in zip(("pose", "lookahead_s", "embedding"), args)})
        assert got[0].shape == (batch, 3) and got[1].shape == (batch, 3)
        np.testing.assert_allclose(got[0], logits.numpy(), atol=1e-5, rtol=0)
        np.testing.assert_allclose(got[1], offset.numpy(), atol=1e-5, rtol=0)


@pytest.mark.parametrize("transform,embed", [("integrate", 8), ("none", 0)])
def test_fast_numpy_path_matches_torch(transform, embed):
    spec = ModelSpec(pose_features=3 * 50 * 3, embed_dim=embed, n_select=3, out_dim=3, window=50,
                     input_transform=transform)
    torch.manual_seed(0)
    model = build_model(spec).eval()
    g = torch.Generator().manual_seed(1)
    model.in_mean.copy_(0.01 * torch.randn(spec.pose_features + 1, generator=g))
    model.in_std.copy_(0.5 + torch.rand(spec.pose_features + 1, generator=g))
    model.out_scale.copy_(torch.tensor([0.05, 0.1, 0.01]))
    rng = np.random.default_rng(2)
    observed = np.cumsum(0.003 * rng.standard_normal((3, 51, 3)), axis=1) + [0.5, 0.0, 0.0175]
    emb = rng.standard_normal(embed).astype(np.float32) if embed else None
    fast = FastMLP(model)
    fast.prime(emb)
    pose = torch.from_numpy(np.diff(observed, axis=1).astype(np.float32).reshape(1, -1))
    with torch.no_grad():
        logits, offset = model.predict(pose, torch.tensor([0.3]), None if emb is None else torch.from_numpy(emb)[None])
    got_logits, got_offset = fast.logits_offset(observed, 0.3)
    np.testing.assert_allclose(got_logits, logits[0].numpy(), atol=1e-5)
    np.testing.assert_allclose(got_offset, offset[0].numpy(), atol=1e-6)
    scores, pos = fast.predict(observed, 0.3)
    assert scores.sum() == pytest.approx(1.0) and np.allclose(pos, observed[int(np.argmax(scores)), -1] + got_offset)
