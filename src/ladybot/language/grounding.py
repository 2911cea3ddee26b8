"""Grounding data and results: which box an instruction names, which it might name, or none.

The semantics (``docs/instructions.md``): an instruction is consistent with a set of the three
boxes (linear, circular, at rest) by the motion it names, and it may ask for no box at all. The
robot acts on a box when the set it is sure of holds exactly that box, asks when it holds two or
three ("take a moving box"), and refuses when it is empty or no box is asked for (an unrelated
request, a motion no box makes, a property the robot cannot see). The learned, calibrated model
that decides is :mod:`ladybot.language.grounder`; this module holds the sentences it learns from
and is measured on, and what a decision looks like.

Sentences: ``grounding.tsv`` (hand-written; sets ``train``, ``val`` and the frozen blind ``test``),
Table 1's training bag, and the composed rows of :mod:`ladybot.language.training_rows.compose`.
The hand-written ``val`` sentences (retired test sets and probes) are split by a hash of the
normalised text into thirds: one joins training, one chooses settings (``val``), one calibrates
the decision (``calibration``); all four splits are disjoint by normalised text.
"""

from __future__ import annotations

import hashlib
import re
from collections.abc import Sequence
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from ladybot.errors import LadybotError
from ladybot.language.instructions import load_bags

BOX_CLASSES = ("linear", "circular", "rest")
"""The boxes an instruction can name, in the data's class order (0 linear, 1 circular, 2 rest)."""
NONE = "none"
CLASSES = (*BOX_CLASSES, NONE)
"""Classes a grounding sentence or a user's instruction file may give."""
KINDS = ("canonical", "plain", "negation", "phrase", "unrelated", "unknown", "ambiguous", "moving", "paper")
SETS = ("train", "val", "test")
SPLITS = ("train", "val", "calibration", "test")
OUTCOMES = ("act", "ask", "refuse")
DESCRIPTIONS = {"linear": "the box moving in a straight line", "circular": "the one going in circles",
                "rest": "the box at rest", "high_five": "a high five", "toast_wine": "a toast"}
"""How a clarifying question names each candidate."""
CONTRACTION = re.compile(r"\b(do|does|did|is|are|was|were|has|have|had|wo|would|should|could|ca|ai)nt\b", re.IGNORECASE)
"""A negated auxiliary written without its apostrophe ("doesnt"): normalised to "n't" before grounding."""


def normalise(text: str) -> str:
    """Lower case, punctuation to spaces (apostrophes kept), single spaces: the disjointness key."""
    return " ".join(re.sub(r"[^\w\s']", " ", text.lower()).split())


@dataclass(frozen=True)
class Sentence:
    """One grounding sentence: its set, class (``CLASSES``), kind (``KINDS``) and text."""

    set: str
    cls: str
    kind: str
    text: str

    @property
    def label(self) -> str:
        """The classifier's internal label (``moving`` for kind ``moving``)."""
        return "moving" if self.kind == "moving" else self.cls


def tsv_rows(raw: str, where: str, layout: str) -> list[tuple[int, list[str]]]:
    """``(line number, stripped fields)`` of a sentence table, comments and blank lines skipped;
    a row whose field count differs from ``layout``'s is a clear error naming the line."""
    n_fields = layout.count("<TAB>") + 1
    rows = []
    for n, line in enumerate(raw.splitlines(), start=1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        parts = [x.strip() for x in line.split("\t")]
        if len(parts) != n_fields:
            raise LadybotError(f"{where}:{n}: expected {layout}, got {len(parts)} fields")
        rows.append((n, parts))
    return rows


def _read_sentences(raw: str, where: str) -> list[Sentence]:
    out = []
    for n, (s, c, k, t) in tsv_rows(raw, where, "set<TAB>class<TAB>kind<TAB>text"):
        if s not in SETS or c not in CLASSES or k not in KINDS or not t:
            raise LadybotError(f"{where}:{n}: bad row (set {SETS}, class {CLASSES}, kind {KINDS}, non-empty text)")
        out.append(Sentence(s, c, k, " ".join(t.split())))
    return out


def restore_apostrophes(text: str) -> str:
    """``text`` with each :data:`CONTRACTION` in its "n't" form ("doesnt" -> "doesn't")."""
    return CONTRACTION.sub(lambda m: m.group(1) + "n't", text)


def split_of(sentence: Sentence) -> str:
    """The sentence's split: a ``val`` sentence goes to ``train``, ``val`` or ``calibration`` by a
    hash of its normalised text (a third each; disjoint by text and stable)."""
    if sentence.set != "val":
        return sentence.set
    return ("train", "val", "calibration")[hashlib.sha256(normalise(sentence.text).encode()).digest()[0] % 3]


def meaning(sentence: Sentence) -> tuple[frozenset[str] | None, bool, str]:
    """``(boxes, asks, expected outcome)`` of a labelled sentence. ``boxes`` is the set it is
    consistent with, None where the file does not say which (kind ``ambiguous`` outside train:
    two or three boxes)."""
    if sentence.cls in BOX_CLASSES:
        return frozenset({sentence.cls}), True, "act"
    if sentence.kind == "moving":
        return frozenset({"linear", "circular"}), True, "ask"
    if sentence.kind == "ambiguous":
        return (frozenset(BOX_CLASSES) if sentence.set == "train" else None), True, "ask"
    return frozenset(), sentence.kind != "unrelated", "refuse"


def load_sentences(path: str | Path | None = None, with_paper_bag: bool = True) -> list[Sentence]:
    """The grounding sentences (``language/grounding.tsv`` or ``path``), plus Table 1's training
    bag as set ``train``, kind ``paper`` (``with_paper_bag``)."""
    if path is None:
        where = "ladybot/language/grounding.tsv"
        raw = resources.files("ladybot").joinpath("language/grounding.tsv").read_text("utf-8")
    else:
        p = Path(path)
        if not p.is_file():
            raise LadybotError(f"{path}: grounding file not found")
        raw, where = p.read_text("utf-8"), str(path)
    out = _read_sentences(raw, where)
    if with_paper_bag:
        bags = load_bags("tabletop")
        out += [Sentence("train", c, "paper", t) for c in bags.classes for t in bags.train[c]]
    return out


def canonical_texts(sentences: Sequence[Sentence] | None = None) -> dict[str, str]:
    """Each box class's canonical instruction: Table 1's for linear and circular, ours for rest."""
    bags = load_bags("tabletop")
    sentences = load_sentences() if sentences is None else sentences
    rest = [s.text for s in sentences if s.cls == "rest" and s.kind == "canonical"]
    if len(rest) != 1:
        raise LadybotError("grounding sentences need exactly one canonical instruction for rest")
    return {"linear": bags.canonical["linear"], "circular": bags.canonical["circular"], "rest": rest[0]}


@dataclass(frozen=True)
class Grounding:
    """The decision on one instruction: ``outcome`` (``act``, ``ask`` or ``refuse``), the
    ``candidates`` the calibrated set holds, ``cls`` the box acted on (None unless ``act``),
    the score of that decision, and why (or the clarifying question when asking)."""

    text: str
    cls: str | None
    confidence: float
    reason: str
    candidates: tuple[str, ...] = ()
    outcome: str = "refuse"

    @property
    def refused(self) -> bool:
        """Not acted on: refused or asked (the arm stays home either way)."""
        return self.outcome != "act"

    @property
    def asked(self) -> bool:
        return self.outcome == "ask"


def question(candidates: Sequence[str]) -> str:
    """The clarifying question that names ``candidates`` ("Do you mean A or B?")."""
    names = [DESCRIPTIONS.get(c, c.replace("_", " ")) for c in candidates]
    return f"Do you mean {', '.join(names[:-1])} or {names[-1]}?"


def grounding_metrics(groundings: Sequence[Grounding], sentences: Sequence[Sentence]) -> dict:
    """Shares of right decisions on labelled sentences: per class (a box sentence acted on its
    box, a ``none`` one refused or, when ambiguous, asked), negations, the box sentences asked
    and refused, the ambiguous asked, the rest refused, and overall."""
    exp = [meaning(s)[2] for s in sentences]
    ok = np.array([g.outcome == e and (e != "act" or g.cls == s.cls) for g, s, e in zip(groundings, sentences, exp)])
    cls = np.array([s.cls for s in sentences])
    kind = np.array([s.kind for s in sentences])
    outcome = np.array([g.outcome for g in groundings])
    box = cls != NONE
    out = {c: float(ok[cls == c].mean()) for c in CLASSES if (cls == c).any()}
    for name, sel, val in (("negation", box & (kind == "negation"), ok), ("valid_refused", box, outcome == "refuse"),
                           ("valid_asked", box, outcome == "ask"), ("ambiguous_asked", kind == "ambiguous", outcome == "ask"),
                           ("none_refused", ~box & (kind != "ambiguous") & (kind != "moving"), outcome == "refuse")):
        if sel.any():
            out[name] = float(val[sel].mean())
    out["overall"] = float(ok.mean())
    out["n"] = len(sentences)
    return out
