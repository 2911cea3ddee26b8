"""Grounding options compared on the VALIDATION sentences (test sentences are never read here).

For each training set (with or without the vocabulary review's rows), method and L2 weight: fit
on the training set, choose the refusal threshold on the
validation set (at most 1 % of valid sentences refused by it), report validation accuracy per
class, on negations, the share of ``none`` refused and of valid sentences refused.

    PYTHONPATH=src python benchmarks/bench_grounding.py [--out benchmarks/results_grounding.json]
"""

from __future__ import annotations

import argparse
import json
import time

import torch

from ladybot.language import grounding
from ladybot.language.encoders import make_encoder
from ladybot.language.grounding import calibrate_threshold, fit_grounder, grounding_metrics, load_sentences

OPTIONS = [(v, "prototype", 0.0, None) for v in (False, True)] + [
    (v, m, l2, None) for v in (False, True) for m in ("classifier", "negation-rule") for l2 in (1e-6, 1e-5, 1e-4, 1e-3, 1e-2)
] + [(True, "phrase", l2, pm) for l2 in (1e-6, 1e-5, 1e-4, 1e-3) for pm in (0.3, 0.5, 0.7, 0.9)]
"""(with the vocabulary review's training rows, method, L2, PHRASE_MIN for method phrase)."""


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default="benchmarks/results_grounding.json")
    a = ap.parse_args()
    torch.set_num_threads(1)
    enc = make_encoder("minilm")
    sets = {v: load_sentences(with_vocab=v) for v in (False, True)}
    val = [s for s in sets[True] if s.set == "val"]
    rows = []
    default_min = grounding.PHRASE_MIN
    for vocab, method, l2, phrase_min in OPTIONS:
        grounding.PHRASE_MIN = default_min if phrase_min is None else phrase_min  # read at grounding time
        train = [s for s in sets[vocab] if s.set == "train"]
        t0 = time.perf_counter()
        g = fit_grounder(train, enc.encode, method, l2)
        g.threshold = calibrate_threshold(g, val, enc.encode)
        m = grounding_metrics(g.ground([s.text for s in val], enc.encode), val)
        rows.append({"vocab": vocab, "n_train": len(train), "method": method, "l2": l2, "phrase_min": phrase_min,
                     "threshold": g.threshold, **m,
                     "fit_s": time.perf_counter() - t0})
        print(f"vocab={vocab!s:5s} {method:14s} l2={l2:<7g} min={phrase_min!s:4s} thr={g.threshold:6.3f} " + " ".join(
            f"{k}={m[k]:.3f}" for k in ("linear", "circular", "rest", "none", "negation", "valid_refused", "overall")))
    with open(a.out, "w") as f:
        json.dump({"set": "val", "n_val": len(val), "rows": rows}, f, indent=2)


if __name__ == "__main__":
    main()
