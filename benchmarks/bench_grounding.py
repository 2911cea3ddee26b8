"""Grounding options compared on the VALIDATION sentences (test sentences are never read here).

For each training set (with or without the vocabulary review's rows), method and L2 weight: fit
on the training set, choose the refusal threshold on the
validation set (at most 1 % of valid sentences refused by it), report validation accuracy per
class, on negations, the share of ``none`` refused and of valid sentences refused.

    python benchmarks/bench_grounding.py --grid rules     # the shipped rules, each left out in turn
                                                          # -> results/grounding_rules_val.json
    python benchmarks/bench_grounding.py [--out FILE]     # encoder x method x L2
    python benchmarks/bench_grounding.py --grid shapes-scores --stage rows   # then --stage scores --shapes 1 --zipf Z
"""

from __future__ import annotations

import argparse
import json
import time

import torch
from record import write_result

from ladybot.language import grounding, typos
from ladybot.language.encoders import make_encoder
from ladybot.language.grounding import calibrate_threshold, fit_grounder, grounding_metrics, load_sentences

OPTIONS = [(True, "prototype", 0.0, None), (True, "classifier", 1e-5, None)] + [
    (True, m, l2, None) for m in ("negation-rule", "phrase") for l2 in (1e-6, 1e-5, 1e-4, 1e-3)
] + [(True, "phrase", 1e-5, pm) for pm in (0.3, 0.7)]
"""(with the vocabulary review's training rows, method, L2, PHRASE_MIN for method phrase); a wider
grid (without the review, L2 1e-2, PHRASE_MIN 0.9) lost on val to these and is in git history
(commit 82efddb's results_grounding.json)."""
ENCODER_NAMES = ("minilm", "mpnet")
TYPO_LIMITS = (None, (4, 8), (5, 8), (4, 99))
"""Typo tolerance compared (grid ``improvements``): off, or (MIN_LEN_1, MIN_LEN_2) of
:mod:`ladybot.language.typos` (99: never two edits)."""


ZIPF_LIMITS = (None, 2.5, 3.0, 3.5, 4.0)
"""Grid ``shapes-scores``: the typo corrector's real-word guard (``typos.REAL_WORD_ZIPF``; None: off)."""


def block_texts(comment: str = "# bare verbs") -> set[str]:
    """The rows of grounding.tsv's block under the comment starting with ``comment`` (the bare-verb
    block, the shape block or the val probes of retired test set 3), to fit or score without them."""
    from importlib import resources

    raw = resources.files("ladybot").joinpath("language/grounding.tsv").read_text("utf-8").splitlines()
    start = next(i for i, line in enumerate(raw) if line.startswith(comment))
    out = set()
    for line in raw[start + 1:]:
        if line.startswith("#") and out:
            break
        if line.strip() and not line.startswith("#"):
            out.add(line.split("\t")[3].strip())
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default=None, help="JSON to write (default: results/grounding_rules_val.json "
                                                 "for --grid rules, results/grounding_<grid>.json otherwise)")
    ap.add_argument("--encoders", nargs="+", default=list(ENCODER_NAMES))
    ap.add_argument("--stage", choices=("rows", "scores"), default="rows",
                    help="grid shapes-scores: rows = shape rows x real-word guard (confidence score); scores = "
                         "the open-set scores with --shapes / --zipf fixed")
    ap.add_argument("--shapes", type=int, default=1)
    ap.add_argument("--zipf", type=float, default=None)
    ap.add_argument("--rows", default="", help="grids frame-rows, frame-none-rows, near-miss-or: only these option "
                                               "rows (comma-separated indices), appended to --out")
    ap.add_argument("--grid", choices=("rules", "encoders", "improvements", "shapes-scores", *FRAME_GRIDS,
                                       "negation-readings"),
                    default="encoders",
                    help="rules: the shipped rules, each left out in turn; "
                         "encoders: encoder x method x L2 on a training set without bare verbs or "
                         "typo tolerance; improvements: method phrase, encoder x bare verbs x typo limits x L2; "
                         "shapes-scores: the shipped grounder x shape rows x real-word guard x open-set score; "
                         "frame-rows: method phrase or span x the frame review's rows; frame-none-rows: its none rows; "
                         "near-miss-or: near-miss motion rows x the 'or' rule; negation-readings: the 'non' and "
                         "'aint' cues, the clause-bound scope and MOVING_HEAD, each left out in turn")
    a = ap.parse_args()
    a.out = a.out or ("results/grounding_rules_val.json" if a.grid == "rules" else f"results/grounding_{a.grid}.json")
    torch.set_num_threads(1)
    sents = load_sentences()
    val = [s for s in sents if s.set == "val"]
    bare = block_texts()
    if a.grid == "shapes-scores":
        shapes_scores_grid(a, sents, val)
        return
    if a.grid in ("negation-readings", "rules"):
        {"negation-readings": negation_readings_grid, "rules": rules_grid}[a.grid](a, val)
        return
    if a.grid in FRAME_GRIDS:
        frames_grid(a, val)
        return
    rows = []
    default_min = grounding.PHRASE_MIN
    encoders = {n: make_encoder(n) for n in a.encoders}
    if a.grid == "encoders":
        options = [(n, False, None, *o) for n in a.encoders for o in OPTIONS]
    else:
        options = [(n, verbs, typo, True, "phrase", l2, None) for n in a.encoders for l2 in (1e-5, 1e-4)
                   for verbs in (False, True) for typo in TYPO_LIMITS if l2 == 1e-5 or (verbs and typo == (4, 8))]
    for name, verbs, typo, vocab, method, l2, phrase_min in options:
        enc = encoders[name]
        grounding.PHRASE_MIN = default_min if phrase_min is None else phrase_min  # read at grounding time
        if typo is not None:
            typos.MIN_LEN_1, typos.MIN_LEN_2 = typo  # read at grounding time
        train = [s for s in sents if s.set == "train" and (verbs or s.text not in bare)]
        t0 = time.perf_counter()
        g = fit_grounder(train, enc.encode, method, l2, typos=typo is not None)
        g.threshold = calibrate_threshold(g, val, enc.encode)
        m = grounding_metrics(g.ground([s.text for s in val], enc.encode), val)
        rows.append({"encoder": name, "bare_verbs": verbs, "typo_limits": typo, "vocab": vocab,
                     "n_train": len(train), "method": method, "l2": l2, "phrase_min": phrase_min,
                     "threshold": g.threshold, **m,
                     "fit_s": time.perf_counter() - t0})
        print(f"{name:6s} verbs={verbs!s:5s} typo={typo!s:8s} {method:14s} l2={l2:<7g} min={phrase_min!s:4s} "
              f"thr={g.threshold:6.3f} " + " ".join(
            f"{k}={m[k]:.3f}" for k in ("linear", "circular", "rest", "none", "negation", "valid_refused", "overall")))
    write_result(a.out, {"set": "val", "grid": a.grid, "n_val": len(val), "rows": rows})


def shapes_scores_grid(a, sents, val) -> None:
    """Grid ``shapes-scores`` (MPNet, method phrase, L2 1e-5, bare verbs, typo limits 5 / 8): with or
    without the shape rows, the real-word guard's Zipf threshold, the open-set score; the
    threshold is chosen on val for each row as always. Appends to ``--out`` when it exists."""
    import os

    from ladybot.language.decisions import GROUNDING_L2, GROUNDING_METHOD

    enc = make_encoder(a.encoders[0] if a.encoders != list(ENCODER_NAMES) else "mpnet")
    shape = block_texts("# shapes, sizes and colours")
    probes = block_texts("# val probes of retired test set 3")
    options = ([(sh, z, "confidence") for sh in (False, True) for z in ZIPF_LIMITS] if a.stage == "rows"
               else [(bool(a.shapes), a.zipf, sc) for sc in grounding.SCORES])
    rows = []
    fitted = {}
    for shapes, zipf, score in options:
        typos.REAL_WORD_ZIPF = zipf  # read at grounding time
        train = [s for s in sents if s.set == "train" and (shapes or s.text not in shape)]
        t0 = time.perf_counter()
        if shapes not in fitted:
            fitted[shapes] = fit_grounder(train, enc.encode, GROUNDING_METHOD, GROUNDING_L2, typos=True)
        g = fitted[shapes]
        g.score = score
        g.threshold = calibrate_threshold(g, val, enc.encode)
        gs = g.ground([s.text for s in val], enc.encode)
        m = grounding_metrics(gs, val)
        pr = [(d, s) for d, s in zip(gs, val) if s.text in probes]
        m["probes"] = grounding_metrics([d for d, _ in pr], [s for _, s in pr])["overall"]
        rows.append({"encoder": enc.name, "shape_rows": shapes, "real_word_zipf": zipf, "score": score,
                     "n_train": len(train), "threshold": g.threshold, **m, "fit_s": time.perf_counter() - t0})
        print(f"shapes={shapes!s:5s} zipf={zipf!s:4s} score={score:10s} thr={g.threshold:7.3f} " + " ".join(
            f"{k}={m[k]:.3f}" for k in ("linear", "circular", "rest", "none", "negation", "valid_refused",
                                        "probes", "overall")), flush=True)
    old = json.load(open(a.out))["rows"] if os.path.exists(a.out) else []
    write_result(a.out, {"set": "val", "grid": a.grid, "n_val": len(val), "rows": old + rows})


FRAME_OPTIONS = [("phrase", 0, (), 0), ("span", 0, (), 0), ("phrase", 160, grounding.BOX_CLASSES, 0)] + [
    ("span", n, labels, 0) for labels in (grounding.BOX_CLASSES, (*grounding.BOX_CLASSES, "moving", "none"))
    for n in (60, 160)]
"""Grid ``frame-rows``: (method, frame-review rows per label, labels augmented, none rows of frames
alone); each row is read with ``grounding.DISJUNCTION`` off and records ``or_ambiguous`` False."""
FRAME_NONE_OPTIONS = [("span", 160, grounding.BOX_CLASSES, n) for n in (0, 80, 160, 320)]
"""Grid ``frame-none-rows``: the frame review's none rows of frames without a motion. An "or" rule
compared with it at commit 27001e1 (a sentence whose parts joined by "or" name two boxes refused as
ambiguous) gave the same val decisions, and a participle rule at commit 22e5e5a (a noun's words
read alone only when they start with a participle) lost on val (0.982 against 0.984 with 160 rows);
both were removed."""


NEAR_MISS_OPTIONS = [("span", 160, grounding.BOX_CLASSES, 160, n, dis) for n in (0, 100, 200, 400)
                     for dis in (False, True)]
"""Grid ``near-miss-or``: near-miss motion rows (``grounding_frames.NEAR_MISS_ROWS``: 0,
100, 200, 400) x the "or" rule (``grounding.DISJUNCTION``); thresholds on a 0.005 grid (``step``).
Compared on the same val sentences by a dev script (same 0.005 threshold grid), with code since
removed: a part read alone stands for a refused sentence only when the whole sentence gives its box
a probability >= 0.01 / 0.03 (the same decisions as without), 0.1 / 0.3 (overall 0.9813 -> 0.9806 /
0.9782); each motion a negation's scope joins read in a frame, "That ..." / "the box that ..."
(0.9763 / 0.9757); and the valid-refusal budget of the threshold, 0 / 0.25 / 0.5 / 0.75 / 1 / 1.5 %
with the "or" rule (0.9757 / 0.9788 / 0.9813 / 0.9825 / 0.9825 / 0.9825: 1 % stays). All rejected."""


FRAME_GRIDS = {"frame-rows": FRAME_OPTIONS, "frame-none-rows": FRAME_NONE_OPTIONS, "near-miss-or": NEAR_MISS_OPTIONS}
"""The grids of :func:`frames_grid`, by name."""


READINGS = ("non", "aint", "clause_scope", "moving_head")
"""Grid ``negation-readings``: these readings, each left out in turn, all, none. ``non``: the
prefix as a negation cue ("the non-moving box"); ``aint``: "aint" read as "ain't"; ``clause_scope``:
a negation's scope ends at the next clause break; ``moving_head``: ``grounding.MOVING_HEAD`` (a
negated motion names the other moving box only when the words before the cue name the moving boxes),
0.05 / 0.1 / 0.2. Thresholds on a 0.005 grid."""
READING_OPTIONS = [(), *[tuple(r for r in READINGS if r != x) for x in READINGS], READINGS] + [
    (*READINGS[:3], f"moving_head={t}") for t in (0.1, 0.2)]


def _shipped_grounder(enc):
    """The grounded variant's grounder fitted on the training sentences (threshold 0), for the rule grids."""
    from ladybot.language.decisions import GROUNDING_L2, GROUNDING_METHOD, GROUNDING_SCORE

    return fit_grounder([s for s in load_sentences() if s.set == "train"], enc.encode, GROUNDING_METHOD,
                        GROUNDING_L2, typos=True, score=GROUNDING_SCORE)


def _rules_row(g, val, enc, rules, base: str) -> dict:
    """One row of a rule grid (negation-readings, rules): the threshold on a 0.005 grid, the val metrics, printed."""
    t0 = time.perf_counter()
    g.threshold = calibrate_threshold(g, val, enc.encode, step=0.005)
    m = grounding_metrics(g.ground([s.text for s in val], enc.encode), val)
    print(f"{'+'.join(rules) or base:50s} thr={g.threshold:6.3f} " + " ".join(
        f"{k}={m[k]:.4f}" for k in ("linear", "circular", "rest", "none", "negation", "valid_refused", "overall")),
        flush=True)
    return {"rules": list(rules), "moving_head": grounding.MOVING_HEAD, "threshold": g.threshold, **m,
            "fit_s": time.perf_counter() - t0}


def negation_readings_grid(a, val) -> None:
    """Grid ``negation-readings``: the shipped grounder (fitted once) read with and without each of
    :data:`READINGS`; a reading left out is re-created here without it (cue and contraction patterns
    without "non" and "aint", scope to the end of the sentence, MOVING_HEAD None)."""
    import re

    enc = make_encoder("mpnet")
    g = _shipped_grounder(enc)
    shipped = (grounding.NEGATION, grounding.CONTRACTION, grounding.split_negation, grounding.MOVING_HEAD)
    negation_without_non = re.compile(shipped[0].pattern.split("|\\bnon")[0], re.IGNORECASE)
    contraction_without_aint = re.compile(shipped[1].pattern.replace("|ai)nt", ")nt"), re.IGNORECASE)

    def split_to_sentence_end(text):
        m = grounding.NEGATION.search(text)
        return None if m is None else (text[: m.start()].strip(" ,;.-"), text[m.end():].strip(" ,;.?!-"))

    rows = []
    for rules in READING_OPTIONS:
        head = next((float(r.split("=")[1]) for r in rules if r.startswith("moving_head=")), shipped[3])
        grounding.NEGATION = shipped[0] if "non" in rules else negation_without_non
        grounding.CONTRACTION = shipped[1] if "aint" in rules else contraction_without_aint
        grounding.split_negation = shipped[2] if "clause_scope" in rules else split_to_sentence_end
        grounding.MOVING_HEAD = head if any(r.startswith("moving_head") for r in rules) else None
        rows.append(_rules_row(g, val, enc, rules, "none of these readings"))
    write_result(a.out, {"set": "val", "grid": a.grid, "n_val": len(val), "rows": rows})


RULES = ("unknown_motion", "double_negation", "min_len_1=4")
RULE_OPTIONS = [(), *[(x,) for x in RULES], *[tuple(r for r in RULES if r != x) for x in RULES], RULES,
                *[(*RULES, f"moving_head={t}") for t in (0.1, 0.15, 0.2)]]
"""Grid ``rules``: none of :data:`RULES`, each alone, each left out, all, and all with a higher MOVING_HEAD."""


def rules_grid(a, val) -> None:
    """Grid ``rules``: the shipped grounder (fitted once) with and without each of :data:`RULES`: the words of
    motions no box makes (``grounding.UNKNOWN_MOTION``), a negated stop read as "keeps"
    (``grounding.DOUBLE_NEGATION``) and one-edit typo correction from four letters on
    (``typos.MIN_LEN_1`` 4, was 5), and with all three a higher ``grounding.MOVING_HEAD``; the module
    settings are restored afterwards."""
    enc = make_encoder("mpnet")
    g = _shipped_grounder(enc)
    shipped = (grounding.UNKNOWN_MOTION, grounding.DOUBLE_NEGATION, typos.MIN_LEN_1, grounding.MOVING_HEAD)
    rows = []
    try:
        for rules in RULE_OPTIONS:
            grounding.UNKNOWN_MOTION = shipped[0] if "unknown_motion" in rules else None
            grounding.DOUBLE_NEGATION = "double_negation" in rules
            typos.MIN_LEN_1 = 4 if "min_len_1=4" in rules else 5
            grounding.MOVING_HEAD = next((float(r.split("=")[1]) for r in rules if r.startswith("moving_head=")), 0.05)
            rows.append(_rules_row(g, val, enc, rules, "none of these rules"))
    finally:
        grounding.UNKNOWN_MOTION, grounding.DOUBLE_NEGATION, typos.MIN_LEN_1, grounding.MOVING_HEAD = shipped
    write_result(a.out, {"set": "val", "grid": a.grid, "n_val": len(val), "rows": rows})


def frames_grid(a, val) -> None:
    """Grids ``frame-rows``, ``frame-none-rows``, ``near-miss-or`` (the shipped grounder otherwise: MPNet,
    L2 1e-5, typos, margin score): method ``phrase`` or ``span`` (motion phrases after an object noun, in each clause),
    with or without the frame review's rows (:mod:`ladybot.language.training_rows.frames`), how many per
    label and for which labels; the threshold is chosen on val for each row as always."""
    from ladybot.language.decisions import GROUNDING_L2, GROUNDING_SCORE
    from ladybot.language.training_rows import frames as grounding_frames

    enc = make_encoder("mpnet")
    base = [s for s in load_sentences(with_frames=False) if s.set == "train"]
    rows = []
    import os

    options = FRAME_GRIDS[a.grid]
    keep = [int(i) for i in a.rows.split(",")] if a.rows else range(len(options))
    fitted = {}
    for method, n, labels, none_rows, *more in [options[i] for i in keep]:
        near, disjunction = more or (0, False)
        key = (method, n, labels, none_rows, near)
        t0 = time.perf_counter()
        if key not in fitted:
            rows_ = grounding_frames.generate(per_label=n, labels=labels, none_rows=none_rows,
                                              near_miss_rows=near) if n else []
            frames = [grounding.Sentence("train", c, k, t) for c, k, t in rows_]
            fitted[key] = (fit_grounder(base + frames, enc.encode, method, GROUNDING_L2, typos=True,
                                        score=GROUNDING_SCORE), len(frames))
        g, n_frames = fitted[key]
        grounding.DISJUNCTION = disjunction  # read at grounding time
        g.threshold = calibrate_threshold(g, val, enc.encode, step=0.005 if a.grid == "near-miss-or" else None)
        m = grounding_metrics(g.ground([s.text for s in val], enc.encode), val)
        rows.append({"method": method, "frame_rows_per_label": n, "frame_labels": list(labels), "none_rows": none_rows,
                     "near_miss_rows": near, "or_ambiguous": disjunction,
                     "n_train": len(base) + n_frames, "threshold": g.threshold, **m, "fit_s": time.perf_counter() - t0})
        print(f"{method:6s} frames={n:3d} {','.join(labels) or '-':34s} none={none_rows:3d} near={near:3d} "
              f"or={disjunction!s:5s} "
              f"thr={g.threshold:6.3f} " + " ".join(
            f"{k}={m[k]:.3f}" for k in ("linear", "circular", "rest", "none", "negation", "valid_refused", "overall")),
            flush=True)
    old = json.load(open(a.out))["rows"] if a.rows and os.path.exists(a.out) else []
    write_result(a.out, {"set": "val", "grid": a.grid, "n_val": len(val), "rows": old + rows})


if __name__ == "__main__":
    main()
