"""Wall time of ``ladybot reproduce`` per stage, with 1 and 2 workers: figures, not assertions.

    python benchmarks/bench_reproduce.py --out results/reproduce_timing.json [--profile quick|paper] [--workers 1 2]

Each configuration runs in a fresh temporary folder (nothing cached but the embedding cache),
then once more in the same folder to time the no-op re-run.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

from record import write_result

from ladybot.pipeline.backends import LocalBackend
from ladybot.pipeline.stages import ReproduceConfig, reproduce


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default="results/reproduce_timing.json")
    ap.add_argument("--profile", default="quick", choices=("quick", "paper"))
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    a = ap.parse_args()
    res: dict = {"profile": a.profile, "runs": {}}
    for w in a.workers:
        with tempfile.TemporaryDirectory() as tmp:
            out = Path(tmp) / "r"
            t0 = time.perf_counter()
            reproduce(out, ReproduceConfig(profile=a.profile), LocalBackend(w), log=lambda m: None)
            total = time.perf_counter() - t0
            stages = json.loads((out / "stages.json").read_text())["stages"]
            t1 = time.perf_counter()
            reproduce(out, ReproduceConfig(profile=a.profile), LocalBackend(w), log=lambda m: None)
            rerun = time.perf_counter() - t1
        res["runs"][str(w)] = {"total_s": total, "rerun_s": rerun,
                               "stages_s": {k: v["wall_s"] for k, v in stages.items()}}
        print(f"{a.profile} profile, {w} worker(s): {total:.0f} s in all, no-op re-run {rerun:.1f} s")
    names = list(next(iter(res["runs"].values()))["stages_s"])
    print(f"\n{'stage':34s}" + "".join(f"{w + ' worker(s)':>14s}" for w in res["runs"]))
    for n in names:
        print(f"{n:34s}" + "".join(f"{r['stages_s'][n] or 0:14.1f}" for r in res["runs"].values()))
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    write_result(a.out, res)


if __name__ == "__main__":
    main()
