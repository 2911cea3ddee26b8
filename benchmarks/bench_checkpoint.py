"""Cost of a checksummed checkpoint per epoch, against the two plain atomic writes it replaced.

Model: the paper's table-top LaDyNet (MLP 2 x 256, 384-D MiniLM embeddings). Usage:
``python benchmarks/bench_checkpoint.py [--repeats 20] [--out results/checkpoint_cost.json]``.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import tempfile
import time
from pathlib import Path

import torch
from record import write_result
from safetensors.torch import save_file

from ladybot.io import atomic_write
from ladybot.model.ladynet import ModelSpec, build_model
from ladybot.training.checkpoint import read_checkpoint, write_checkpoint


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("--out", default="results/checkpoint_cost.json")
    a = ap.parse_args()
    torch.set_num_threads(1)
    torch.manual_seed(0)
    spec = ModelSpec(pose_features=3 * 50 * 3, embed_dim=384, n_select=3, out_dim=3, window=50)
    model = build_model(spec)
    model.fitted.fill_(1.0)
    opt = torch.optim.Adam(model.parameters())
    model({"pose": torch.randn(8, 450), "lookahead_s": torch.rand(8), "embedding": torch.randn(8, 384),
           "label": torch.randint(0, 3, (8,)), "target": torch.randn(8, 3)})[0].backward()
    opt.step()
    log = [{"epoch": e + 1, "loss": 1.0, "acc": 0.5, "seconds": 1.0} for e in range(200)]
    plain, manifest, verify = [], [], []
    with tempfile.TemporaryDirectory() as tmp:
        run = Path(tmp)
        (run / "config.json").write_text(json.dumps({"train": {}, "model": spec.to_dict()}))
        for i in range(a.repeats):
            t0 = time.perf_counter()
            tensors = {k: v.detach().contiguous() for k, v in model.state_dict().items()}
            atomic_write(run / "model.safetensors", lambda p, t=tensors: save_file(t, str(p)))
            atomic_write(run / "train_state.pt", lambda p, i=i: torch.save({"epoch": i, "optimiser": opt.state_dict()}, p))
            plain.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            write_checkpoint(run, model, opt, 200, log)
            manifest.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            read_checkpoint(run, need_optimiser=True)
            verify.append(time.perf_counter() - t0)
        size = sum(p.stat().st_size for p in run.glob("weights-*")) + sum(p.stat().st_size for p in run.glob("optimiser-*"))
    res = {
        "machine": f"{platform.machine()}, {platform.processor() or 'cpu'}, torch {torch.__version__}, 1 thread",
        "repeats": a.repeats,
        "checkpoint_bytes": size,
        "plain_two_atomic_writes_ms_median": 1e3 * statistics.median(plain),
        "checksummed_checkpoint_ms_median": 1e3 * statistics.median(manifest),
        "verify_on_load_ms_median": 1e3 * statistics.median(verify),
    }
    write_result(a.out, res)
    print(json.dumps(res, indent=2))


if __name__ == "__main__":
    main()
