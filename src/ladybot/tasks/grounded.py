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

:func:`ladybot.language.decisions.decide` is the one place every consumer (eval, predict, the
closed loop) asks what an instruction means; this module holds the task's side: its bags, the
grounder's fit before training, and the language table (selection and refusal per sentence).
Table 1's "NI" sentences are the paper's held-out *noncanonical instructions* (NI 1..4 per class).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

import numpy as np

from ladybot.errors import LadybotError
from ladybot.evaluation.metrics import score_decision
from ladybot.language.decisions import GROUNDER_FILE, VARIANT, decide, fit_run_grounder, grounding_encoder
from ladybot.language.grounding import BOX_CLASSES, NONE, canonical_texts, load_sentences, save_grounder
from ladybot.language.instructions import Instruction, InstructionBags, load_bags, read_instruction_file
from ladybot.tasks.tabletop import TabletopTask
from ladybot.windows.base import NOISE_LEVELS, TABLETOP_WINDOW, Windows

TRAIN_NOISE_LEVELS = tuple(NOISE_LEVELS.values())
"""The grounded variant trains on windows at every noise condition of the paper (none, low,
high: 0, 1 mm, 1 cm, one drawn per window), so the recommended model is not tied to the 1 cm it
would otherwise see only; the paper's variants train at 1 cm as the paper does."""


def grounded_bags() -> InstructionBags:
    """The grounded variant's bags: three classes, canonical instruction only; Table 1's NI
    (held-out noncanonical) sentences stay the test sentences of linear and circular."""
    paper = load_bags("tabletop")
    canon = canonical_texts()
    return InstructionBags(
        task="tabletop", classes=BOX_CLASSES, canonical=canon, train={c: (canon[c],) for c in BOX_CLASSES},
        test={c: paper.test.get(c, ()) for c in BOX_CLASSES},
    )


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


TabletopTask.variant_tasks[VARIANT] = GroundedTabletopTask
