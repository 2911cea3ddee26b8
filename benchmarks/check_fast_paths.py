"""The folded numpy paths against the torch module: per-window differences and closed-loop outcomes.

    python benchmarks/check_fast_paths.py --run runs/bag --run runs/grounded --data data/tt \\
        --sequences 20 --out results/fast_paths.json

For each run (canonical linear and circular instructions):

- ``windows``: logits and offset of the folded path (``LaDyNetPredictor``'s ``fast``) against
  ``model.predict`` in torch on windows of the benchmark generator (``bench_grasp._episode``)
  at observation noise 0, 1 mm and 1 cm: largest and 99th-percentile differences, and how often
  the top box differs;
- ``closed_loop``: the same unseen sequences grasped through each path at noise none, low and high:
  success per class and how many episodes end with the same outcome.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).parent))
from bench_grasp import _episode  # noqa: E402
from record import write_result  # noqa: E402

from ladybot.experiments.grasp import RowSettings, _run_rows, suite_setup  # noqa: E402
from ladybot.predictors.ladynet import LaDyNetPredictor  # noqa: E402
from ladybot.sim.controller import ControllerConfig  # noqa: E402
from ladybot.sim.rules import WINDOW  # noqa: E402


def windows(lr, instructions, episodes: int = 20) -> dict:
    """Per-window differences of the folded path against torch, by noise sigma."""
    model = lr.run.model.eval()
    out = {}
    for sigma in (0.0, 0.001, 0.01):
        dl, do, flips, n = [], [], 0, 0
        rng = np.random.default_rng(0)
        for ins in instructions:
            pred = LaDyNetPredictor(lr, ins)
            emb = pred.embedding
            for seed in range(episodes):
                pos = _episode(100 + seed)
                noise = rng.normal(0.0, sigma, pos.shape)
                for k in range(WINDOW, 400, 17):
                    obs = pos[:, k - WINDOW : k + 1] + noise[:, k - WINDOW : k + 1]
                    look = float(rng.uniform(1 / 240, 150 / 240))
                    x = torch.from_numpy(np.diff(obs, axis=1).astype(np.float32).reshape(1, -1))
                    with torch.inference_mode():
                        logits, off = model.predict(x, torch.tensor([look], dtype=torch.float32), emb)
                    got_l, got_o = pred.fast.logits_offset(obs, look)
                    n += 1
                    if int(np.argmax(got_l)) != int(logits.argmax()):
                        flips += 1
                        continue
                    dl.append(float(np.abs(got_l - logits[0].numpy()).max()))
                    do.append(float(np.abs(got_o - off[0].numpy()).max()))
        out[str(sigma)] = {"windows": n, "top_box_differs": flips, "logits_max": max(dl),
                           "offset_max_m": max(do), "offset_p99_m": float(np.percentile(do, 99)),
                           "offset_median_m": float(np.median(do))}
    return out


def closed_loop(lr, data: str, instructions, sequences: int) -> dict:
    """Outcomes of the same sequences through each path, at noise none, low and high."""
    out = {}
    for noise in ("none", "low", "high"):
        got = {}
        for fast in (True, False):
            tic = time.perf_counter()
            settings = RowSettings("model", noise, sequences, 0, ControllerConfig(),
                                   make_predictor=lambda r, i, s, f=fast: LaDyNetPredictor(r, i, fast=f))
            rows, eps, scene, _ = _run_rows(lr, data, instructions, settings)
            scene.close()
            got["numpy" if fast else "torch"] = {"success": {r["class"]: r["success"] for r in rows},
                                                 "outcomes": [e["outcome"] for e in eps],
                                                 "wall_s": time.perf_counter() - tic}
        a, b = got["numpy"]["outcomes"], got["torch"]["outcomes"]
        out[noise] = {**got, "same_outcome": sum(x == y for x, y in zip(a, b, strict=True)), "episodes": len(a)}
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run", action="append", required=True, help="a table-top run (repeat for several)")
    ap.add_argument("--data", required=True, help="the data folder the runs were trained on")
    ap.add_argument("--sequences", type=int, default=20, help="unseen sequences per class")
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args()
    torch.set_num_threads(1)
    res = {"command": "python benchmarks/check_fast_paths.py " + " ".join(sys.argv[1:]), "runs": {}}
    for run in args.run:
        lr, _, _, ins = suite_setup(run, args.data, "cpu")
        ins = ins[:2]  # linear, circular
        res["runs"][run] = {"arch": lr.run.spec.arch, "windows": windows(lr, [i.text for i in ins]),
                            "closed_loop": closed_loop(lr, args.data, ins, args.sequences)}
        r = res["runs"][run]
        print(run, r["arch"])
        for sigma, w in r["windows"].items():
            print(f"  sigma {sigma}: top box differs {w['top_box_differs']}/{w['windows']}, logits max "
                  f"{w['logits_max']:.2g}, offset max {w['offset_max_m']:.2g} m, p99 {w['offset_p99_m']:.2g} m")
        for noise, c in r["closed_loop"].items():
            print(f"  closed loop noise {noise}: numpy {c['numpy']['success']}, torch {c['torch']['success']}, "
                  f"same outcome {c['same_outcome']}/{c['episodes']}")
    write_result(args.out, res)


if __name__ == "__main__":
    main()
