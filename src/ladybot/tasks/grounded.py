"""The ``grounded`` table-top variant: words are grounded once, then the network sees a prototype.

Training: LaDyNet learns all three boxes (``n_classes = 3``: linear, circular, rest), each named
by its class's canonical instruction only (Table 1's for linear and circular, ours for rest),
with no augmentation. Beside it, a text-side grounder (:mod:`ladybot.language.grounding`) is
fitted on the training sentences, its refusal threshold chosen on the validation sentences,
and saved as ``grounder.json`` in the run directory.

Use: an instruction is grounded once (cached with its embedding); a grounded instruction
reaches the network as its class's canonical embedding, so a paraphrase never falls outside
the region the network was trained on; a refused one never reaches it. Control steps run the
network alone, exactly as for the other variants.

:func:`decide` is the one place every consumer (eval, predict, the closed loop) asks what an
instruction means; for the paper's variants it only embeds the text and never refuses.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ladybot.errors import LadybotError
from ladybot.evaluation.metrics import score
from ladybot.language import typos
from ladybot.language.grounding import (
    BOX_CLASSES,
    NONE,
    Grounder,
    Sentence,
    calibrate_threshold,
    canonical_texts,
    fit_grounder,
    grounding_metrics,
    load_grounder,
    load_sentences,
    rule_settings,
    save_grounder,
)
from ladybot.language.instructions import Instruction, InstructionBags, load_bags, read_instruction_file
from ladybot.tasks.tabletop import TabletopTask
from ladybot.windows.base import NOISE_LEVELS, TABLETOP_WINDOW, Windows

VARIANT = "grounded"
GROUNDER_FILE = "grounder.json"
TRAIN_NOISE_LEVELS = tuple(NOISE_LEVELS.values())
"""The grounded variant trains on windows at every noise condition of the paper (none, low,
high: 0, 1 mm, 1 cm, one drawn per window), so the recommended model is not tied to the 1 cm it
would otherwise see only; the paper's variants train at 1 cm as the paper does."""
GROUNDING_METHOD = "span"
GROUNDING_L2 = 1e-5
GROUNDING_TYPOS = True
GROUNDING_SCORE = "margin"
"""Method (v7: ``span`` against ``phrase``, ``--grid v7``), L2 weight, typo tolerance and open-set
score (lang3: the margin of the decided label's probability over the next one, against the plain
probability and the max-logit) chosen on the validation sentences
(``benchmarks/bench_grounding.py``, ``benchmarks/results_grounding*.json``); the encoder is
``LanguageConfig.grounding_encoder``."""


def grounded_bags() -> InstructionBags:
    """The grounded variant's bags: three classes, canonical instruction only; Table 1's NI
    sentences stay the test sentences of linear and circular."""
    paper = load_bags("tabletop")
    canon = canonical_texts()
    return InstructionBags(
        task="tabletop", classes=BOX_CLASSES, canonical=canon, train={c: (canon[c],) for c in BOX_CLASSES},
        test={c: paper.test.get(c, ()) for c in BOX_CLASSES},
    )


def fit_run_grounder(encoder, sentences: Sequence[Sentence] | None = None) -> Grounder:
    """Fit on the training sentences, choose the threshold on the validation sentences."""
    sents = load_sentences() if sentences is None else list(sentences)
    train = [s for s in sents if s.set == "train"]
    val = [s for s in sents if s.set == "val"]
    g = fit_grounder(train, encoder.encode, GROUNDING_METHOD, GROUNDING_L2, typos=GROUNDING_TYPOS,
                     score=GROUNDING_SCORE)
    g.threshold = calibrate_threshold(g, val, encoder.encode)
    g.info = {"encoder": encoder.key, "encoder_name": encoder.name, "train_sentences": len(train),
              "real_word_zipf": typos.REAL_WORD_ZIPF if GROUNDING_TYPOS else None, "rules": rule_settings(),
              "val_sentences": len(val), "val": grounding_metrics(g.ground([s.text for s in val], encoder.encode), val)}
    g.encoder = encoder
    return g


def grounding_encoder(name: str, encoder):
    """The grounder's encoder: the network's ``encoder`` when it is the one named, else a new
    cached one (the grounder embeds text; the network only sees canonical embeddings)."""
    from ladybot.language.encoders import make_encoder

    return encoder if encoder is not None and encoder.name == name else make_encoder(name)


def prepare_run(run_dir: str | Path, encoder, language=None) -> dict:
    """Fit and save the run's grounder (``grounder.json``: weights, threshold, validation
    figures, its encoder's key) with ``language.grounding_encoder``; returns what
    ``config.json`` records. The network does not depend on the grounder, so re-running
    ``train`` on a finished run refits only the grounder."""
    from ladybot.training.config import LanguageConfig

    name = (language or LanguageConfig()).grounding_encoder
    g = fit_run_grounder(grounding_encoder(name, encoder))
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    save_grounder(run_dir / GROUNDER_FILE, g)
    return {"method": g.method, "l2": g.l2, "typos": bool(g.vocab), "score": g.score, "encoder": g.info["encoder"],
            "file": GROUNDER_FILE}


def run_grounder(run_dir: str | Path, config: dict, encoder=None):
    """The saved grounder of a grounded run; the action refuser of a hand run with words
    (:mod:`ladybot.language.action_refusal`); None for the table-top paper variants."""
    variant = config.get("train", {}).get("language", {}).get("variant")
    if config.get("task", {}).get("name") == "hands" and encoder is not None and variant != "no-language":
        from ladybot.language.action_refusal import fit_action_refuser

        return fit_action_refuser(encoder)
    if variant != VARIANT:
        return None
    g = load_grounder(Path(run_dir) / GROUNDER_FILE)
    name = g.info.get("encoder_name", encoder.name if encoder is not None else "minilm")  # older runs: the network's
    g.encoder = grounding_encoder(name, encoder)
    if g.info.get("encoder") and g.encoder.key != g.info["encoder"]:
        raise LadybotError(f"{run_dir}: its grounder was fitted with encoder {g.info['encoder']}, "
                           f"but {g.encoder.key} is installed; retrain the run (ladybot train)")
    return g


@dataclass(frozen=True)
class Decision:
    """What one instruction means to a run: the embedding fed to the network, or a refusal.

    grounded_as: the class the grounder read (None for the paper's variants or when refused).
    """

    text: str
    embedding: np.ndarray | None
    refused: bool
    reason: str
    grounded_as: str | None = None
    confidence: float | None = None


def decide(lr, texts: Sequence[str]) -> list[Decision]:
    """Ground and embed ``texts`` once for the loaded run ``lr`` (a ``LoadedRun``)."""
    texts = [" ".join(t.split()) for t in texts]
    if any(not t for t in texts):
        raise LadybotError("empty instruction")
    grounder = getattr(lr, "grounder", None)
    if grounder is None:
        return [Decision(t, e, False, "") for t, e in zip(texts, lr.embed(list(texts)))]
    if getattr(grounder, "refuse_only", False):  # hands: the words' own embedding, or a refusal
        gs = grounder.ground(texts, lr.encoder.encode)
        return [Decision(t, None if g.refused else e, g.refused, g.reason, None, g.confidence)
                for t, e, g in zip(texts, lr.embed(list(texts)), gs)]
    canon = lr.run.config["canonical"]
    protos = dict(zip(lr.classes, lr.embed([canon[c] for c in lr.classes])))
    out = []
    for g in grounder.ground(texts, (getattr(grounder, "encoder", None) or lr.encoder).encode):
        if g.refused:
            out.append(Decision(g.text, None, True, g.reason, None, g.confidence))
        else:
            out.append(Decision(g.text, protos[g.cls], False, g.reason, g.cls, g.confidence))
    return out


def score_decision(lr, w: Windows, ci: int | None, d: Decision):
    """One evaluation row for an instruction naming class index ``ci`` of ``w`` (None: ``none``).

    A refused valid instruction fails every window (``success`` 0, no pose); a ``none``
    instruction succeeds exactly when refused. Returns ``(row, prediction or None)``.
    """
    n = int(len(w)) if ci is None else int(w.valid[:, ci].sum())
    if d.refused:
        return {"success": float(ci is None), "pose_error_m": None, "n": n, "refused": 1.0,
                "refusal_reason": d.reason}, None
    p = lr.predict(w, d.embedding)
    if ci is None:
        return {"success": 0.0, "pose_error_m": None, "n": n, "refused": 0.0}, p
    row = {**score(w, ci, p), "refused": 0.0}
    if d.grounded_as is not None:
        row["grounded_as"] = d.grounded_as
    return row, p


def language_sentences() -> list[Instruction]:
    """The sentences of the language table: Table 1's NI sentences and our test paraphrases.

    ids: ``NI<i>`` for the paper's, ``test:<kind>`` for ours.
    """
    paper = load_bags("tabletop")
    out = [Instruction(c, t, f"NI{i}") for c in paper.classes for i, t in enumerate(paper.test[c], start=1)]
    out += [Instruction(s.cls, s.text, f"test:{s.kind}") for s in load_sentences(with_paper_bag=False) if s.set == "test"]
    return out


def language_rows(lr, w: Windows, instructions: Sequence[Instruction]) -> list[dict]:
    """Per-sentence selection and refusal on windows ``w`` (three classes)."""
    rows, cache = [], {}
    for ins, d in zip(instructions, decide(lr, [i.text for i in instructions])):
        key = d.grounded_as if d.grounded_as is not None and not d.refused else None
        if key is not None and (ins.cls, key) in cache:
            row = cache[(ins.cls, key)]
        else:
            row, _ = score_decision(lr, w, None if ins.cls == NONE else BOX_CLASSES.index(ins.cls), d)
            if key is not None:
                cache[(ins.cls, key)] = row
        rows.append({"class": ins.cls, "instruction_id": ins.id, "instruction": ins.text,
                     "success": row["success"], "refused": row["refused"],
                     "grounded_as": d.grounded_as, "reason": d.reason})
    return rows


def language_summary(rows: Sequence[dict]) -> dict:
    """Mean selection and refusal per sentence group: paper NI per class, our test sentences per
    class, negations, unrelated/unknown/ambiguous (``none``), all valid ones."""
    groups: dict[str, list[dict]] = {}
    for r in rows:
        paper = r["instruction_id"].startswith("NI")
        if paper:
            groups.setdefault(f"paper NI {r['class']}", []).append(r)
            continue
        groups.setdefault(f"test {r['class']}", []).append(r)
        if r["instruction_id"] == "test:negation":
            groups.setdefault("test negation", []).append(r)
        if r["class"] != NONE:
            groups.setdefault("test valid (all)", []).append(r)
    return {k: {"selection": float(np.mean([r["success"] for r in v])), "refused": float(np.mean([r["refused"] for r in v])),
                "min_selection": float(np.min([r["success"] for r in v])), "sentences": len(v)}
            for k, v in groups.items()}


class GroundedTabletopTask(TabletopTask):
    """The table-top task as the grounded variant sees it: three nameable boxes, and
    instructions of class ``none`` (to be refused) in evaluation files."""

    classes = BOX_CLASSES
    instruction_classes = (*BOX_CLASSES, NONE)
    window = replace(TABLETOP_WINDOW, train_noise_levels=TRAIN_NOISE_LEVELS)

    def bags(self, bag_file: str | Path | None = None) -> InstructionBags:
        if bag_file is not None:
            raise LadybotError("--bag goes with the bag and no-bag variants; the grounded variant reads grounding.tsv")
        return grounded_bags()

    def eval_instructions(self, instructions=None, **options) -> list[Instruction]:
        if isinstance(instructions, (str, Path)):
            return read_instruction_file(instructions, self.instruction_classes)
        return super().eval_instructions(instructions, **options)

    def prepare_run(self, run_dir: Path, encoder, language=None) -> dict:
        return {"grounding": prepare_run(run_dir, encoder, language)}

    def for_variant(self, variant: str):
        return self


def evaluate_language(run_dir: str | Path, data: str | Path, device: str = "auto", noise: float | None = None) -> dict:
    """Selection and refusal of a table-top run (any variant) on Table 1's NI sentences and our
    test sentences, on the fixed test windows: ``{"rows": [...], "summary": {group: ...}}``."""
    from ladybot.predictors.network import open_run
    from ladybot.tasks.base import Fold

    task = TabletopTask()
    lr = open_run(run_dir, task.name, device)
    dataset = task.load(data)
    task.check_hash(dataset, lr.config["task"]["data_hash"], data)
    sigma = lr.spec.noise_sigma if noise is None else noise
    w, _ = task.eval_windows(dataset, Fold(None), lr.spec, sigma)
    rows = language_rows(lr, w, language_sentences())
    return {"rows": rows, "summary": language_summary(rows), "variant": lr.config["train"]["language"]["variant"],
            "noise_sigma_m": sigma, "test_windows": len(w)}
