"""The shipped grounder, measured ONCE on the held-out test sentences and the paper's NI sentences.

Run only after every choice is frozen (encoder, method, L2, typo tolerance and its real-word guard,
open-set score, training rows: all chosen on validation by ``bench_grounding.py``). It fits the
grounded variant's grounder exactly as a run does (``fit_run_grounder``: train fit, threshold on
val), grounds each test sentence (text side only: a grounded sentence reaches the network as its
class's canonical embedding, whose selection is reported by ``bench_language.py``), and writes per-class figures, the paper NI
sentences one by one, and every wrong test decision (reading them retires this test set).

    PYTHONPATH=src python benchmarks/bench_grounding_test.py [--encoder mpnet] [--out FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import time

import torch
from record import write_result

from ladybot.language.decisions import GROUNDING_L2, GROUNDING_METHOD, GROUNDING_SCORE, GROUNDING_TYPOS, fit_run_grounder
from ladybot.language.encoders import make_encoder
from ladybot.language.grounding import grounding_metrics, load_sentences
from ladybot.language.instructions import load_bags
from ladybot.training.config import LanguageConfig


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--encoder", default=LanguageConfig().grounding_encoder)
    ap.add_argument("--out", default="results/grounding_test.json")
    a = ap.parse_args()
    torch.set_num_threads(1)
    enc = make_encoder(a.encoder)
    t0 = time.perf_counter()
    g = fit_run_grounder(enc)
    fit_s = time.perf_counter() - t0
    load = os.getloadavg()[0]
    test = [s for s in load_sentences() if s.set == "test"]
    gs = g.ground([s.text for s in test], enc.encode)
    m = grounding_metrics(gs, test)
    bags = load_bags("tabletop")
    ni = [{"class": c, "n": i + 1, "text": t, "grounded_as": d.cls, "score": d.confidence, "reason": d.reason}
          for c in bags.classes for i, (t, d) in enumerate(zip(bags.test[c], g.ground(list(bags.test[c]), enc.encode)))]
    wrong = [{"class": s.cls, "kind": s.kind, "text": s.text, "grounded_as": d.cls, "reason": d.reason}
             for s, d in zip(test, gs) if d.cls != (None if s.cls == "none" else s.cls)]
    out = {"set": "test v12", "encoder": enc.key, "method": GROUNDING_METHOD, "l2": GROUNDING_L2, "typos": GROUNDING_TYPOS,
           "real_word_zipf": g.info["real_word_zipf"], "score": GROUNDING_SCORE, "threshold": g.threshold,
           "val": g.info["val"], "test": m, "paper_ni": ni, "wrong": wrong, "fit_s": fit_s,
           "load_avg_1min": load}
    write_result(a.out, out)
    print(json.dumps({"test": m, "ni": [(x["class"], x["n"], x["grounded_as"], round(x["score"], 2)) for x in ni]}))
    for w in wrong:
        print(w)


if __name__ == "__main__":
    main()
