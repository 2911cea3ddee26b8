"""The grounded closed loop at scale: canonical words, a negation, an unrelated sentence and an
ambiguous one, each over N unseen sequences at noise none and high.

    python benchmarks/bench_grasp_grounded.py --run RUN --data DATA [--sequences 100] [--workers 2]

RUN is a paper-profile grounded run (``ladybot train tabletop --profile paper``), DATA its data
set. Writes ``results/grasp_grounded_paper.json`` (rows without the per-episode records).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from record import RESULTS, write_result  # noqa: E402

from ladybot.experiments.grasp_grounded import grounded_grasp_suite  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run", required=True)
    ap.add_argument("--data", required=True)
    ap.add_argument("--sequences", type=int, default=100)
    ap.add_argument("--workers", type=int, default=2)
    a = ap.parse_args()
    t0 = time.perf_counter()
    res = grounded_grasp_suite(a.run, a.data, sequences=a.sequences, workers=a.workers, progress=False)
    write_result(RESULTS / "grasp_grounded_paper.json", {
        "note": "RUN: a paper-profile grounded run (fitres, trained at every noise level, the learned grounder); "
                "DATA: its data set (ladybot data tabletop --out DATA --seed 0)",
        "wall_s": time.perf_counter() - t0, "rows": res["rows"], "config": res["config"]})


if __name__ == "__main__":
    main()
