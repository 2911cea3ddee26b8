"""The language table measured: bag, no-bag and grounded side by side (test sentences, NI).

Trains (or resumes) the three variants on one data set, each with the network a plain
``ladybot train tabletop --variant V`` trains (grounded: fitres; the paper's variants: the MLP), then scores Table 1's NI
sentences and our held-out test sentences (``grounding.tsv``, set ``test``) for selection and refusal on the
fixed test windows, plus the paper's evaluation rows (Tables 2/4 layout) of each run.

    PYTHONPATH=src python benchmarks/bench_language.py --data DATA --runs DIR [--profile quick]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import torch
from record import write_result

from ladybot.evaluation.evaluate import evaluate
from ladybot.report.language import language_table
from ladybot.tasks import TASKS, get_task
from ladybot.tasks.grounded import evaluate_language
from ladybot.training.config import resolve_config
from ladybot.training.loop import train


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", required=True)
    ap.add_argument("--runs", required=True)
    ap.add_argument("--profile", default="quick")
    ap.add_argument("--variants", default="bag,no-bag,grounded")
    ap.add_argument("--out", default="results/language_quick.json")
    a = ap.parse_args()
    torch.set_num_threads(1)
    res = {"profile": a.profile, "data": a.data, "variants": {}}
    for v in a.variants.split(","):
        run = Path(a.runs) / f"{v}-{a.profile}"
        t0 = time.perf_counter()
        arch = TASKS["tabletop"].recommended_arch.get(v)  # what `ladybot train tabletop --variant v` trains
        tabletop = get_task("tabletop")
        train(tabletop, a.data, run, resolve_config(tabletop, a.profile, variant=v, arch=arch, threads=1, device="cpu"),
              progress=False)
        t1 = time.perf_counter()
        ev = evaluate(tabletop, run, a.data, device="cpu")
        lang = evaluate_language(run, a.data, device="cpu")
        res["variants"][v] = {"arch": arch or "mlp", "train_s": t1 - t0, "rows": ev["rows"], "switch_rate": ev["switch_rate"],
                              "language": lang}
        print(v, json.dumps(lang["summary"]), flush=True)
    write_result(a.out, res)
    print(language_table({v: r["language"]["summary"] for v, r in res["variants"].items()}))


if __name__ == "__main__":
    main()
