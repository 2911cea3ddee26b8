"""CPU and wall time of one ``grasp_experiment`` per mode, for A/B runs of two source trees.

    python benchmarks/bench_env_ab.py DATA RUN   # prints one JSON line

Model mode (RUN) and gt mode, 3 sequences per class, noise low, one thread, after a one-episode
warm-up. Alternate ``PYTHONPATH=<tree>/src`` between two source trees, e.g. on the golden
test's tiny data and run (``ladybot data tabletop --episodes 10 --seed 3``; ``train ... --profile
quick --epochs 2 --seed 1 --variant bag``); commit 4024feb's
``benchmarks/results_env_experiments_ab.json`` holds 5 such rounds (before and after the
experiments ran through the env: the same outcomes, no slowdown beyond the rounds' spread).
"""

from __future__ import annotations

import json
import sys
import time

import torch

from ladybot.experiments.grasp import grasp_experiment


def main() -> None:
    data, run = sys.argv[1], sys.argv[2]
    torch.set_num_threads(1)
    grasp_experiment(None, data, mode="gt", sequences=1, progress=False)  # warm-up: imports, first scene
    out = {}
    for mode in ("model", "gt"):
        c0, t0 = time.process_time(), time.perf_counter()
        res = grasp_experiment(run if mode == "model" else None, data, mode=mode, noise="low", sequences=3,
                               progress=False)
        out[mode] = {"cpu_s": time.process_time() - c0, "wall_s": time.perf_counter() - t0,
                     "frames": sum(e.get("sim_frames", 0) for e in res["episodes"]),
                     "lat": res["config"]["step_latency"], "outcomes": [e["outcome"] for e in res["episodes"]]}
    print(json.dumps(out))


if __name__ == "__main__":
    main()
