"""The ``grounded`` table-top variant: words are grounded once, then the network sees a prototype.

Training: LaDyNet learns all three boxes (``n_classes = 3``: linear, circular, rest), each named
by its class's canonical instruction only (Table 1's for linear and circular, ours for rest),
with no augmentation. Beside it, a learned grounder (:mod:`ladybot.language.grounder`) is
fitted once on the grounding training sentences, calibrated on the calibration sentences, and
saved as ``grounder.safetensors`` in the run directory (its SHA-256 in ``config.json``).

Use: an instruction is grounded once; one acted on reaches the network as its class's
canonical embedding, so a paraphrase never falls outside the region the network was trained
on; one asked about or refused never reaches it. Control steps run the
network alone, exactly as for the other variants.

:func:`ladybot.language.decisions.decide` is the one place every consumer (eval, predict, the
closed loop) asks what an instruction means; this module holds the task's side: its bags, the
grounder's fit before training, and the language table (selection and refusal per sentence).
Table 1's "NI" sentences are the paper's held-out *noncanonical instructions* (NI 1..4 per class).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np

from ladybot.errors import LadybotError
from ladybot.evaluation.metrics import score_decision
from ladybot.io import file_sha256
from ladybot.language.decisions import GROUNDER_FILE, VARIANT, decide, fit_run_grounder
from ladybot.language.grounder import GrounderConfig, coverage, load_grounder, save_grounder
from ladybot.language.grounding import BOX_CLASSES, NONE, canonical_texts, load_sentences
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


def grounder_config(language=None) -> GrounderConfig:
    """The grounder a run of this version builds, from the run's language config."""
    from ladybot.training.config import LanguageConfig

    lang = language or LanguageConfig()
    return GrounderConfig(encoder=lang.grounding_encoder, epsilon=lang.grounding_epsilon)


def prepare_run(run_dir: str | Path, encoder, language=None) -> dict:
    """Fit and save the run's grounder (``grounder.safetensors``) once; returns what
    ``config.json`` records (the file, its SHA-256 and the grounder's config). A run folder that
    already holds a grounder of this version and config keeps it (a resumed run never refits);
    one of another version or config is refused."""
    config = grounder_config(language)
    path = Path(run_dir) / GROUNDER_FILE
    if not path.is_file():
        g = fit_run_grounder(config)
        path.parent.mkdir(parents=True, exist_ok=True)
        save_grounder(path, g)
    g = load_grounder(path, config)
    return {"method": g.method, "file": GROUNDER_FILE, "sha256": file_sha256(path), "config": asdict(config),
            "encoder": g.info.get("encoder"), "quantiles": {str(k): v for k, v in g.quantiles.items()}}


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
                     "success": row["success"], "refused": float(d.refused and not d.asked), "asked": float(d.asked),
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
                "asked": float(np.mean([r.get("asked", 0.0) for r in v])),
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
    out = {"rows": rows, "summary": language_summary(rows), "variant": lr.config["train"]["language"]["variant"],
           "noise_sigma_m": sigma, "test_windows": len(w)}
    if getattr(lr, "grounder", None) is not None:
        out["coverage"] = grounder_coverage(lr.grounder)
    return out


def grounder_coverage(grounder) -> dict:
    """The grounder on the frozen test sentences: per epsilon, the share whose meant box is in
    the calibrated set (Wilson 95 %), and per sentence group the shares acted / asked / refused."""
    from ladybot.language.grounding import meaning
    from ladybot.stats import wilson_interval

    test = [s for s in load_sentences(with_paper_bag=False) if s.set == "test"]
    single = [(s.text, s.cls) for s in test if s.cls in BOX_CLASSES]
    rows = []
    for eps, (k, n) in coverage(grounder, single).items():
        lo, hi = wilson_interval(k, n)
        rows.append({"epsilon": eps, "target": 1 - eps, "covered": k, "n": n, "coverage": k / n, "ci": [lo, hi]})
    shares: dict[str, dict] = {}
    for s, g in zip(test, grounder.ground([s.text for s in test])):
        group = s.cls if s.cls in BOX_CLASSES else f"none ({'fits several' if meaning(s)[2] == 'ask' else s.kind})"
        d = shares.setdefault(group, {"act": 0, "ask": 0, "refuse": 0, "n": 0})
        d[g.outcome] += 1
        d["n"] += 1
    return {"coverage": rows, "outcomes": shares, "epsilon": grounder.config.epsilon, "sentences": len(test)}


TabletopTask.variant_tasks[VARIANT] = GroundedTabletopTask
