"""The bag variant's ``text_noise`` redone on the VALIDATION sentences (quick profile).

Trains the bag variant at each noise level on one data set and scores selection on the
validation sentences of the classes the bag variant knows (linear, circular; plain and
negation kinds separately), on the windows of a separate validation data set (``--val-data``,
generated with another seed), so neither test sentences nor test episodes are read.

    PYTHONPATH=src python benchmarks/bench_text_noise.py --data DATA --val-data VDATA --runs DIR
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch
from record import write_result

from ladybot.language.grounding import load_sentences
from ladybot.language.instructions import Instruction
from ladybot.predictors.network import open_run
from ladybot.tasks import get_task
from ladybot.tasks.base import Fold
from ladybot.tasks.grounded import language_rows
from ladybot.tasks.tabletop import TabletopTask
from ladybot.training.config import resolve_config
from ladybot.training.loop import train


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", required=True)
    ap.add_argument("--val-data", required=True, help="a data set of other episodes (ladybot data --seed N)")
    ap.add_argument("--runs", required=True)
    ap.add_argument("--levels", default="0,0.02,0.05")
    ap.add_argument("--out", default="results/text_noise_bag.json")
    a = ap.parse_args()
    torch.set_num_threads(1)
    val = [Instruction(s.cls, s.text, f"val:{s.kind}") for s in load_sentences(with_paper_bag=False)
           if s.set == "val" and s.cls in ("linear", "circular")]
    rows = []
    for level in (float(x) for x in a.levels.split(",")):
        run = Path(a.runs) / f"bag-noise-{level:g}"
        tabletop = get_task("tabletop")
        cfg = resolve_config(tabletop, "quick", variant="bag", text_noise=level, threads=1, device="cpu")
        train(tabletop, a.data, run, cfg, progress=False)
        lr = open_run(run, "tabletop", "cpu")
        task = TabletopTask()
        w, _ = task.eval_windows(task.load(a.val_data), Fold(None), lr.spec, lr.spec.noise_sigma)
        res = language_rows(lr, w, val)
        out = {"text_noise": level}
        for kind in ("plain", "negation"):
            for c in ("linear", "circular"):
                sel = [r["success"] for r in res if r["class"] == c and r["instruction_id"] == f"val:{kind}"]
                out[f"{c} {kind}"] = float(np.mean(sel))
        out["plain mean"] = (out["linear plain"] + out["circular plain"]) / 2
        rows.append(out)
        print(json.dumps(out))
    write_result(a.out, {"profile": "quick", "set": "val", "val_data": a.val_data, "rows": rows})


if __name__ == "__main__":
    main()
