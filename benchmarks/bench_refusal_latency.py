"""Does grounding/refusal cost anything per control step? Times LaDyNetPredictor on a bag and a
grounded run: construction (embedding, and for grounded the grounding: once per instruction)
and ``predict`` (one control step's network call), median over many calls, one thread.

    PYTHONPATH=src python benchmarks/bench_refusal_latency.py --runs DIR [--profile quick]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch
from record import write_result

from ladybot.predictors.ladynet import LaDyNetPredictor
from ladybot.predictors.network import open_run


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", required=True)
    ap.add_argument("--profile", default="quick")
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--out", default="results/refusal_latency.json")
    a = ap.parse_args()
    torch.set_num_threads(1)
    rng = np.random.default_rng(0)
    obs = np.array([0.5, 0.0, 0.0175]) + 0.01 * rng.standard_normal((3, 51, 3))
    out, preds = {}, {}
    text = "Take the moving box that does not go in a straight line"
    for v in ("bag", "grounded"):
        lr = open_run(Path(a.runs) / f"{v}-{a.profile}", "tabletop", "cpu")
        t0 = time.perf_counter()
        preds[v] = LaDyNetPredictor(lr, text)
        out[v] = {"construct_ms": 1e3 * (time.perf_counter() - t0), "refused": preds[v].refused, "steps": []}
        for _ in range(50):
            preds[v].predict(obs, 0.3)
    for _ in range(10):  # interleaved rounds: both variants see the same machine load
        for v, p in preds.items():
            for _ in range(a.steps // 10):
                t = time.perf_counter()
                p.predict(obs, 0.3)
                out[v]["steps"].append(time.perf_counter() - t)
    for v in out:
        steps = out[v].pop("steps")
        out[v].update(step_median_ms=1e3 * float(np.median(steps)), step_p99_ms=1e3 * float(np.percentile(steps, 99)))
        print(v, json.dumps(out[v]))
    write_result(a.out, out)


if __name__ == "__main__":
    main()
