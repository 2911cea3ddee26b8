"""Grasp throughput with parallel workers: ``ladybot grasp --workers N`` against one process.

    python benchmarks/bench_grasp_workers.py --data DATA --run RUN [--run RUN2] --sequences 50 \\
        --out results/grasp_workers.json

For each mode (GT, and the paper's controller with each run) and each worker count, one
``grasp_experiment`` at noise high over ``--sequences`` unseen sequences per class (the test
split, then fresh sequences), timed end to end in this process. Reported per (mode, workers):

- ``throughput_rtf``: simulated time of every episode over the experiment's wall time, worker
  start-up (spawn, imports, loading the run) and the sequences' selection included: what the
  machine delivers to a user of ``ladybot grasp``;
- ``episode_rtf``: simulated time over the episodes' own wall times (each with its scene reset),
  the single-process real-time factor as the grasp loop sees it, in whichever process ran it;
- ``same_records``: whether the records equal the one-worker run's (outcomes, frames, grasp
  frames, joint speeds), which they must.

The load average is recorded beside each run (the machine is shared).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

from record import write_result

from ladybot.experiments.grasp import grasp_experiment
from ladybot.sim.world import DT


def _records(res: dict) -> list:
    timing = {"wall_s", "step_latency_median_s"}
    return [{k: v for k, v in e.items() if k not in timing} for e in res["episodes"]]


def _one(run: str | None, data: str, mode: str, sequences: int, workers: int) -> tuple[dict, list]:
    load = os.getloadavg()[0]
    tic = time.perf_counter()
    res = grasp_experiment(run, data, mode=mode, noise="high", sequences=sequences, progress=False, workers=workers)
    wall = time.perf_counter() - tic
    eps = res["episodes"]
    sim_s = sum(e["sim_frames"] for e in eps) * DT
    ep_wall = sum(e["wall_s"] for e in eps)
    out = {"workers": workers, "episodes": len(eps), "sim_s": sim_s, "wall_s": wall, "throughput_rtf": sim_s / wall,
           "episode_wall_s": ep_wall, "episode_rtf": sim_s / ep_wall,
           "success": sum(e["outcome"] == "success" for e in eps) / len(eps), "load_average_1min": load}
    return out, _records(res)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", required=True)
    ap.add_argument("--run", action="append", default=[], help="a table-top run (model mode); repeat for several")
    ap.add_argument("--sequences", type=int, default=50, help="sequences per class")
    ap.add_argument("--workers", type=int, action="append", help="worker counts (default 1 and 2)")
    ap.add_argument("--out", default="results/grasp_workers.json")
    a = ap.parse_args()
    counts = a.workers or [1, 2]
    modes = [("gt", None)] + [("model", r) for r in a.run]
    results = []
    for mode, run in modes:
        base = None
        for w in counts:
            row, records = _one(run, a.data, mode, a.sequences, w)
            base = records if base is None else base
            row.update(mode=mode, run=run, same_records=records == base)
            results.append(row)
            print(json.dumps(row), flush=True)
    out = {"command": "python benchmarks/bench_grasp_workers.py " + " ".join(
               [f"--data {a.data}"] + [f"--run {r}" for r in a.run] + [f"--sequences {a.sequences}"]),
           "machine": {"cpus": os.cpu_count(), "python": platform.python_version(), "processor": platform.processor()},
           "noise": "high", "results": results}
    write_result(a.out, out, indent=1)


if __name__ == "__main__":
    main()
