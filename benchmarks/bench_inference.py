"""Batch-1 prediction latency with a cached instruction: figures, not test assertions.

Paths, each timed on the same observed window (3 boxes x 51 frames) and look-ahead:

- ``torch_no_grad``: the evaluator's path (``model.predict`` under ``torch.no_grad``, input built
  with ``np.diff``), the figure the issue measured;
- ``torch_inference_mode``: the same under ``torch.inference_mode``;
- ``fast_numpy``: :class:`ladybot.predictors.fast.FastMLP` (first layer's instruction part folded
  in once; observed positions -> scores and absolute position);
- ``grasp_adapter``: :class:`ladybot.experiments.grasp.LaDyNetPredictor.predict`, the closed loop's
  per-step call (input checks + the fast path);
- ``onnxruntime``: the exported graph (when the ``onnx`` extra is installed);
- ``fitres_inference_mode``: the fitres predictor's forward (fits included);
- ``fitres_fast_numpy``: :class:`ladybot.predictors.fast_fitres.FastFitRes` on the same network
  (fits in numpy, first layer folded as for the MLP);
- ``imm_window`` / ``imm_step``: the language-primed IMM over a whole 51-frame window, and one
  recursive step of it (as in the grasp loop).

Weights are random at the paper's sizes (latency does not depend on their values) unless
``--run RUN`` is given. One torch thread. Writes JSON (``--out``) and prints a table.

    python benchmarks/bench_inference.py --out results/inference_speed.json [--run RUN]
"""

from __future__ import annotations

import argparse
import platform
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from record import write_result

import ladybot
from ladybot.model.ladynet import ModelSpec, build_model
from ladybot.predictors.fast import FastMLP
from ladybot.predictors.fast_fitres import FastFitRes
from ladybot.predictors.filters import IMM, MODES, FilterParams, language_prior


def latency(fn, n: int = 3000, warm: int = 200) -> dict:
    for _ in range(warm):
        fn()
    t = np.empty(n)
    for i in range(n):
        t0 = time.perf_counter()
        fn()
        t[i] = time.perf_counter() - t0
    return {"median_us": float(np.median(t) * 1e6), "p99_us": float(np.percentile(t, 99) * 1e6), "n": n}


def _model(arch: str, run: str | None):
    if run is not None:
        from ladybot.training.runs import load_run

        r = load_run(run, "cpu")
        return r.model, r.spec
    spec = ModelSpec(pose_features=450, embed_dim=384, n_select=3, out_dim=3, window=50, arch=arch)
    torch.manual_seed(0)
    m = build_model(spec).eval()
    m.fitted.fill_(1.0)
    return m, spec


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default="results/inference_speed.json")
    ap.add_argument("--run", help="a trained mlp run (default: random weights at the paper's sizes)")
    a = ap.parse_args()
    torch.set_num_threads(1)
    rng = np.random.default_rng(0)
    observed = np.cumsum(0.003 * rng.standard_normal((3, 51, 3)), axis=1) + [0.5, 0.0, 0.0175]
    look = 0.3
    model, spec = _model("mlp", a.run)
    emb_np = rng.standard_normal(spec.embed_dim).astype(np.float32)
    emb_np /= np.linalg.norm(emb_np)
    emb = torch.from_numpy(emb_np)[None]
    res: dict = {"machine": {"python": platform.python_version(), "torch": torch.__version__, "numpy": np.__version__,
                             "threads": 1, "cpu": platform.processor() or platform.machine(),
                             "ladybot": ladybot.__version__},
                 "weights": a.run or "random, paper sizes (450 pose features, 384-D embedding, 2 x 256)"}
    paths: dict = {}

    def torch_path():
        x = torch.from_numpy(np.diff(observed, axis=1).astype(np.float32).reshape(1, -1))
        logits, off = model.predict(x, torch.tensor([look]), emb)
        probs = torch.softmax(logits, 1)[0].numpy()
        return probs, observed[int(probs.argmax()), -1] + off[0].numpy()

    with torch.no_grad():
        paths["torch_no_grad"] = latency(torch_path)
    with torch.inference_mode():
        paths["torch_inference_mode"] = latency(torch_path)
    fast = FastMLP(model)
    fast.prime(emb_np)
    paths["fast_numpy"] = latency(lambda: fast.predict(observed, look))
    paths["fast_numpy_prime"] = latency(lambda: fast.prime(emb_np), n=500)

    from ladybot.predictors.ladynet import LaDyNetPredictor
    from ladybot.predictors.network import LoadedRun
    from ladybot.training.runs import Run
    from ladybot.windows.base import TABLETOP_WINDOW

    class _Enc:
        name, key, dim = "bench", "bench-0", spec.embed_dim

        def encode(self, texts):
            return np.repeat(emb_np[None], len(texts), 0)

    lr = LoadedRun(Run(Path("bench"), {"train": {}}, model, torch.device("cpu")), TABLETOP_WINDOW, _Enc(),
                   ("linear", "circular"), "tabletop")
    adapter = LaDyNetPredictor(lr, "pick the sliding box")
    paths["grasp_adapter"] = latency(lambda: adapter.predict(observed, look))

    try:
        import onnxruntime as ort

        from ladybot.predictors.export import _Graph

        with tempfile.TemporaryDirectory() as d:
            f = Path(d) / "m.onnx"
            x0 = torch.from_numpy(np.diff(observed, axis=1).astype(np.float32).reshape(1, -1))
            batch = torch.export.Dim("batch", min=1)
            prog = torch.onnx.export(_Graph(model, True), (x0, torch.tensor([look]), emb), dynamo=True,
                                     input_names=["pose", "lookahead_s", "embedding"], output_names=["logits", "offset"],
                                     dynamic_shapes={"pose": {0: batch}, "lookahead_s": {0: batch},
                                                     "embedding": {0: batch}}, verbose=False)
            prog.save(str(f))
            so = ort.SessionOptions()
            so.intra_op_num_threads = 1
            sess = ort.InferenceSession(str(f), so, providers=["CPUExecutionProvider"])
            feed = {"pose": x0.numpy(), "lookahead_s": np.array([look], np.float32), "embedding": emb.numpy()}
            paths["onnxruntime"] = latency(lambda: sess.run(None, feed))
    except ImportError:
        paths["onnxruntime"] = "skipped: onnxruntime not installed"

    fitres, _ = _model("fitres", None)
    with torch.inference_mode():
        x1 = torch.from_numpy(np.diff(observed, axis=1).astype(np.float32).reshape(1, -1))
        paths["fitres_inference_mode"] = latency(lambda: fitres.predict(x1, torch.tensor([look]), emb), n=1000)
    fast_fitres = FastFitRes(fitres)
    fast_fitres.prime(emb_np)
    paths["fitres_fast_numpy"] = latency(lambda: fast_fitres.predict(observed, look))

    params = FilterParams(p_stay=1.0)
    prior = language_prior("circular", params.eps)

    def imm_window():
        f = IMM(params, MODES, observed[:, 0, :2], prior)
        for t in range(1, 51):
            f.step(observed[:, t, :2])
        return f.extrapolate(np.full(3, 72.0))

    paths["imm_window"] = latency(imm_window, n=100, warm=5)
    tracker = IMM(params, MODES, observed[:, 0, :2], prior)
    paths["imm_step"] = latency(lambda: (tracker.step(observed[:, -1, :2]), tracker.extrapolate(np.full(3, 72.0))),
                                n=1000)
    res["batch1"] = paths
    # training cost: one optimiser step on a batch of 512 windows, mlp and fitres interleaved
    train_ms = {}
    for arch in ("mlp", "fitres"):
        net, nspec = _model(arch, None)
        net.train()
        opt = torch.optim.Adam(net.parameters(), lr=1e-4)
        g = torch.Generator().manual_seed(0)
        batch = {"pose": 0.003 * torch.randn(512, nspec.pose_features, generator=g),
                 "lookahead_s": torch.rand(512, generator=g) * 0.625,
                 "embedding": torch.nn.functional.normalize(torch.randn(512, nspec.embed_dim, generator=g), dim=1),
                 "label": torch.randint(0, 3, (512,), generator=g), "target": 0.01 * torch.randn(512, 3, generator=g)}

        def step(net=net, opt=opt, batch=batch):
            loss, _ = net(batch)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()

        train_ms[arch] = {k: v / 1e3 if k.endswith("_us") else v for k, v in latency(step, n=60, warm=5).items()}
    res["train_step_512"] = {a: {"median_ms": v["median_us"], "p99_ms": v["p99_us"], "n": v["n"]}
                             for a, v in train_ms.items()}
    res["target_us"] = 50.0
    write_result(a.out, res)
    for k, v in paths.items():
        print(f"{k:<24} " + (f"median {v['median_us']:8.1f} us   p99 {v['p99_us']:8.1f} us" if isinstance(v, dict) else v))
    for k, v in res["train_step_512"].items():
        print(f"train step 512 {k:<9} median {v['median_ms']:8.1f} ms   p99 {v['p99_ms']:8.1f} ms")


if __name__ == "__main__":
    main()
