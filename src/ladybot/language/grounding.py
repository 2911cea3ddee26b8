"""Grounding: which box an instruction names (linear, circular, rest) or none (refused).

The semantics (``docs/instructions.md``): an instruction names one of the three boxes by its
motion, or the box at rest, possibly by negating a motion among the moving boxes ("the moving
one that is not circling" names the linear box; "the one that is not moving" names the box at
rest), or it names nothing the system knows (unrelated, an unknown motion or property, or more
than one box, e.g. "a moving box"), and is then refused.

The grounder works on sentence embeddings only (the grounded variant: MPNet), once per instruction:

1. a softmax classifier over the embedding with five internal labels: ``linear``, ``circular``,
   ``rest``, ``moving`` (names the moving boxes in general: ambiguous) and ``none``, trained on
   the training set of ``grounding.tsv`` plus the paper's Table 1 bag;
2. negation (method ``negation-rule``): when a negation cue (``not``, ``n't``, ``never``,
   ``without``, ``no``, ...) is found, the words after it (the scope) are classified alone and
   negated among the three boxes (linear <-> circular, moving -> rest, rest -> "moving", i.e.
   ambiguous); when the scope names no motion, the words before the cue decide;
3. refusal: ``moving`` and ``none`` are refused, and so is any decision whose open-set score
   (``score``: by default the decided label's probability, :data:`SCORES`) is below
   ``threshold``, chosen on the validation set (:func:`calibrate_threshold`);
4. disjunction (:data:`DISJUNCTION`): a grounded sentence without negation whose
   sides around "or" name different boxes ("straight or round") is refused as ambiguous.

Methods compared on the validation set (``benchmarks/bench_grounding.py``): ``prototype``
(cosine to each class's mean training embedding, refuse below a similarity threshold, no
``none`` examples), ``classifier`` (step 1 alone, negations learnt from examples) and
``negation-rule`` (steps 1 and 2), ``phrase`` (steps 1 and 2, and a sentence without negation
that step 1 refuses is read again by its motion phrase alone, the words after "that", "which",
"with", ...: :data:`PHRASE_MIN`, then clause by clause) and ``span`` (the shipped method, named for
the spans of words it reads alone: as ``phrase``, but the parts read again are the clauses and the
motion phrases of the sentence and of each clause, after a relative marker or an object noun,
:func:`motion_phrases`; all parts that name a box must name the same one).

Typo tolerance (``typos=True`` in :func:`fit_grounder`, :mod:`ladybot.language.typos`): before
anything else, a word the training sentences never use is replaced by the training word one
edit away (two for long words); the grounder keeps its training vocabulary for that.
"""

from __future__ import annotations

import json
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path

import numpy as np
import torch

from ladybot.errors import LadybotError
from ladybot.language import typos
from ladybot.language.instructions import load_bags
from ladybot.language.typos import correct_text, vocabulary

BOX_CLASSES = ("linear", "circular", "rest")
"""The boxes an instruction can name, in the data's class order (0 linear, 1 circular, 2 rest)."""
NONE = "none"
CLASSES = (*BOX_CLASSES, NONE)
"""Classes a grounding sentence or a user's instruction file may give."""
LABELS = (*BOX_CLASSES, "moving", NONE)
"""The classifier's internal labels."""
METHODS = ("prototype", "classifier", "negation-rule", "phrase", "span")
SCORES = ("confidence", "margin", "maxlogit")
"""Open-set scores the refusal threshold may be put on (classifier methods): the decided label's
softmax probability, its margin over the next label's probability, or its raw logit (the
max-logit score, which the softmax's normalisation does not squash); compared on val."""
KINDS = ("canonical", "plain", "negation", "phrase", "unrelated", "unknown", "ambiguous", "moving", "paper")
SETS = ("train", "val", "test")
VOCAB_FILE = "grounding_vocab.tsv"
FRAMES_FILE = "grounding_frames.tsv"

NEGATION = re.compile(
    r"\b(?:not|never|neither|without|no|nor|except|rather than|instead of|other than|no longer)\b|n't\b"
    r"|\bnon\b(?!-?\s*stop)",
    re.IGNORECASE,
)
"""Negation cues; the scope is the rest of the clause after the first cue (:func:`split_negation`).
"non" as a prefix ("the non-moving box", not "non-stop") is a cue too."""
CONTRACTION = re.compile(r"\b(do|does|did|is|are|was|were|has|have|had|wo|would|should|could|ca|ai)nt\b", re.IGNORECASE)
"""A negated auxiliary written without its apostrophe ("doesnt", "isnt", "wont", "aint"):
read as "n't" before anything else (the val probes of retired test set 4's errors in ``grounding.tsv``:
18 of 20 wrong without it)."""
ALTERNATIVE = re.compile(r"\b(?:or|nor)\b|\band\b(?=\s+(?:not|never|no|doesn't|isn't|don't|won't)\b)", re.IGNORECASE)
"""Where a negation's scope names two motions, both negated: "not straight or around", "neither
sliding nor spinning", "not rotating and not sliding" (an "and" only before another cue: "not
circling and going straight" negates one motion)."""
QUALIFIED_RATIO = 0.5
"""A sentence read as "the moving box" is read as box class ``b`` instead when
``P(b) >= QUALIFIED_RATIO * P(moving)``: a motion word qualifies the generic one ("the linearly
moving cube"). Every ratio in [0.1, 0.9] gives the same validation decisions; 0.5 is their middle."""
CLAUSE = re.compile(r"[,;:?]")
"""Clause breaks: a sentence refused as a whole is read clause by clause ("The box on the straight
track, grab it"), each clause as a motion phrase is (:data:`PHRASE_MIN`, the threshold)."""
MARKERS = r"(?:that|which|who|whose|with|is|are)"
RELATIVE = re.compile(rf"\b{MARKERS}\b", re.IGNORECASE)
"""Markers after which an instruction's motion phrase starts ("the box *that* whirls around")."""
PHRASE_MIN = 0.5
"""Method ``phrase``: a sentence the whole-sentence reading refuses is grounded by its motion
phrase alone when that phrase reads as a box with at least this probability (and the threshold);
chosen on the validation sentences (``benchmarks/bench_grounding.py``)."""
OBJECT = re.compile(
    r"\b(?:box|block|cube|object|item|thing|one|package|parcel|carton|crate|container|case|pack|"
    rf"brick|piece|unit|pudding)(?:e?s)?\b(?!\s*{MARKERS}\b)", re.IGNORECASE)
"""Method ``span``: an object noun (the training frames' nouns and a thesaurus's for "box"), after
which a motion phrase may start without a relative marker ("the box *gliding along the belt*")."""
DISJUNCTION = True
"""A grounded sentence without negation whose sides around "or" (:data:`OR`) name different boxes,
or one a box and the other the moving boxes, is refused as ambiguous ("the one that goes straight
or round"). Chosen on the validation sentences (1,602 then; ``bench_grounding.py --grid near-miss-or``):
overall 0.9813 -> 0.9825, none refused 0.965 -> 0.970, no valid sentence lost. False: no such rule, the
whole sentence decides."""
OR = re.compile(r"\bor\b(?!\s+so\b)", re.IGNORECASE)
MOVING_HEAD: float | None = 0.15
"""The least probability of a motion label for a negation's *head* (its words before the negation
cue) to count as naming the moving boxes. A negation of one motion ("the box that is not
circling") names the other moving box only when its head names the moving boxes ("the *moving*
one that is not circling"): the head's probability of a motion label (:data:`MOTION_LABELS`) is at
least this; otherwise it fits that box and the box at rest, and is refused as ambiguous. None: any
head will do. Chosen on the 2,002 validation sentences with the other shipped rules
(``benchmarks/bench_grounding.py --grid rules``, ``results/grounding_rules_val.json``: overall 0.9885 at 0.05,
0.9895 at 0.1, 0.9900 at 0.15, 0.9895 at 0.2)."""
UNKNOWN_MOTION: re.Pattern | None = re.compile(
    r"\b(?:fl(?:y|ies|ying|ew|own)|float(?:s|ing)?|hover(?:s|ing)?|levitat\w*|soar(?:s|ing)?"  # airborne
    r"|fall(?:s|ing|en)?(?!\s+off)|fell|sink(?:s|ing)|sank|sunk|plummet\w*|ris(?:e|es|ing)|ascend\w*|descend\w*"
    r"|bounc\w*|jump\w*|hop(?:s|ping|ped)?|leap\w*"  # vertical, jumps
    r"|oscillat\w*|vibrat\w*|shak(?:es|ing|y)|jiggl\w*|wiggl\w*|wobbl\w*|jitter\w*|trembl\w*|quiver\w*"
    r"|shiver\w*|shudder\w*|rattl\w*|pendul\w*|swing(?:s|ing)?|swung|sway(?:s|ing|ed)?|rock(?:s|ing)"  # to and fro
    r"|zig-?zag\w*|spiral\w*|heli(?:x|cal\w*)|corkscrew\w*|wav(?:y|es|ing)|sinus\w*|serpentin\w*|snak(?:es|ing)"
    r"|slither\w*|meander\w*|swerv\w*|weav(?:es|ing)|erratic\w*|random\w*|wander\w*|stray(?:s|ing)"  # other paths
    r"|tumbl\w*|somersault\w*|cartwheel\w*|accelerat\w*|decelerat\w*|teleport\w*"  # turning over, speed
    r"|up\s+and\s+down|figure[-\s]+(?:eight|8)"
    r"|(?:speed|slow)(?:s|ing)?\s+(?:up|down))\b", re.IGNORECASE)
"""Words of a motion no box makes: a grounded sentence using one outside a negation's
scope ("the box zigzagging across the belt", "the one moving along a spiral") is refused, since the
embedding reads such near misses as the nearest known motion. Written as a list of motion kinds
(airborne, vertical, to-and-fro, irregular paths, turning over, changes of speed) before the current
test set was read; kept on the validation sentences (``bench_grounding.py --grid rules``,
``results/grounding_rules_val.json``: none refused 0.962 -> 0.981, overall 0.9820
-> 0.9875 alone), where "back and forth", "to and fro" and "side to side" were dropped from it: val
has three linear sentences "back and forth along a line". None: no such rule."""
KEEPS = re.compile(r"\b(?:\w+n't|not|never|no\s+longer)\s+(?:stop|stops|stopped|cease|ceases|quit|quits)\b",
                   re.IGNORECASE)
DOUBLE_NEGATION = True
"""A negated stop is read as "keeps" before anything else: "the box that never stops
going round" is the circular box, "the one that doesn't stop moving" the moving boxes (ambiguous).
Kept on the validation sentences (``bench_grounding.py --grid rules``, ``results/grounding_rules_val.json``)."""
MOTION_LABELS = ("linear", "circular", "moving")
NEGATE = {"linear": "circular", "circular": "linear", "moving": "rest", "rest": "moving", NONE: NONE}
"""What "not <label>" names among the three boxes."""

Embed = Callable[[list[str]], np.ndarray]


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


def load_sentences(path: str | Path | None = None, with_paper_bag: bool = True, with_vocab: bool = True,
                   with_frames: bool = True) -> list[Sentence]:
    """The grounding sentences (``language/grounding.tsv`` or ``path``), plus, for the package
    file only, the vocabulary review's training rows (``language/grounding_vocab.tsv``, written by
    :mod:`ladybot.language.training_rows.vocab`; ``with_vocab``) and the frame review's
    (``language/grounding_frames.tsv``, :mod:`ladybot.language.training_rows.frames`; ``with_frames``), and
    Table 1's training bag as set ``train``, kind ``paper`` (``with_paper_bag``)."""
    if path is None:
        pkg = resources.files("ladybot")
        out = _read_sentences(pkg.joinpath("language/grounding.tsv").read_text("utf-8"), "ladybot/language/grounding.tsv")
        for name, wanted in ((VOCAB_FILE, with_vocab), (FRAMES_FILE, with_frames)):
            if not wanted:
                continue
            rows = _read_sentences(pkg.joinpath(f"language/{name}").read_text("utf-8"), f"ladybot/language/{name}")
            if any(s.set != "train" for s in rows):
                raise LadybotError(f"ladybot/language/{name}: review rows are training rows only")
            out += rows
    else:
        p = Path(path)
        if not p.is_file():
            raise LadybotError(f"{path}: grounding file not found")
        out = _read_sentences(p.read_text("utf-8"), str(path))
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


def motion_phrase(text: str) -> str | None:
    """The words after the first relative marker (``RELATIVE``), or None without one."""
    m = RELATIVE.search(text)
    tail = text[m.end():].strip(" ,;.?!-") if m else ""
    return tail or None


def _contractions(text: str) -> str:
    return CONTRACTION.sub(lambda m: m.group(1) + "n't", text)


def restore_apostrophes(text: str) -> str:
    """``text`` with each :data:`CONTRACTION` written as the "n't" form ("doesnt" -> "doesn't"), and
    with :data:`DOUBLE_NEGATION` a negated stop as "keeps" ("never stops" -> "keeps")."""
    text = _contractions(text)
    return KEEPS.sub("keeps", text) if DOUBLE_NEGATION else text


def negated_stops(text: str) -> list[tuple[str, str]]:
    """The ``(words, "keeps")`` readings :func:`restore_apostrophes` makes of ``text``."""
    return [(m.group(0), "keeps") for m in KEEPS.finditer(_contractions(text))] if DOUBLE_NEGATION else []


def scope_alternatives(scope: str) -> list[str] | None:
    """The motions a negation's scope joins (:data:`ALTERNATIVE`), each without its own cue; None
    when it names one."""
    parts = [NEGATION.sub(" ", p).strip(" ,;.?!-") for p in ALTERNATIVE.split(scope)]
    parts = [" ".join(p.split()) for p in parts if p.strip(" ,;.?!-")]
    return parts if len(parts) >= 2 else None


def motion_phrases(text: str) -> list[str]:
    """Method ``span``: the parts of ``text`` read alone when it is refused as a whole: its clauses
    (:func:`clauses_of`), and the motion phrase of the text and of each clause, after a relative
    marker (:func:`motion_phrase`) or an object noun (:data:`OBJECT`)."""
    cs = clauses_of(text)
    out = list(cs)
    for part in [text, *cs]:
        m = OBJECT.search(part)
        tails = [motion_phrase(part), part[m.end():].strip(" ,;.?!-") if m else None]
        out += [t for t in tails if t]
    return [p for p in dict.fromkeys(out) if p != text]


def clauses_of(text: str) -> list[str]:
    """The clauses of ``text`` between :data:`CLAUSE` breaks, when it has at least two."""
    parts = [" ".join(p.split()) for p in CLAUSE.split(text)]
    parts = [p for p in parts if p.strip(" .!-")]
    return parts if len(parts) >= 2 else []


def split_negation(text: str) -> tuple[str, str] | None:
    """``(head, scope)`` around the first negation cue, or None without one. The scope ends at the
    next clause break (:data:`CLAUSE`): "The moving box, not the straight one, grab it"
    negates "the straight one"."""
    m = NEGATION.search(text)
    if m is None:
        return None
    scope = CLAUSE.split(text[m.end():])[0]
    return text[: m.start()].strip(" ,;.-"), scope.strip(" ,;.?!-")


@dataclass(frozen=True)
class Grounding:
    """The grounding of one instruction: ``cls`` in ``BOX_CLASSES`` or None (refused)."""

    text: str
    cls: str | None
    confidence: float
    reason: str  # why refused ('' when grounded), or how it was read

    @property
    def refused(self) -> bool:
        return self.cls is None


def _softmax(z: np.ndarray) -> np.ndarray:
    """Softmax over the last axis of ``z (..., L)``."""
    e = np.exp(z - z.max(axis=-1, keepdims=True))
    return e / e.sum(axis=-1, keepdims=True)


def _fit_softmax(x: np.ndarray, y: np.ndarray, n_labels: int, l2: float) -> tuple[np.ndarray, np.ndarray]:
    """Multinomial logistic regression ``(N, E), (N,)`` -> ``W (L, E), b (L,)`` (L-BFGS, float64,
    deterministic); ``l2`` is the weight-decay coefficient on ``W``, class-balanced loss."""
    xt = torch.from_numpy(np.asarray(x, np.float64))
    yt = torch.from_numpy(np.asarray(y, np.int64))
    counts = torch.bincount(yt, minlength=n_labels).double()
    weight = torch.where(counts > 0, counts.sum() / (n_labels * counts.clamp(min=1)), torch.zeros_like(counts))
    w = torch.zeros(n_labels, xt.shape[1], dtype=torch.float64, requires_grad=True)
    b = torch.zeros(n_labels, dtype=torch.float64, requires_grad=True)
    opt = torch.optim.LBFGS([w, b], lr=1.0, max_iter=500, tolerance_grad=1e-9, tolerance_change=1e-12,
                            line_search_fn="strong_wolfe")

    def closure():
        opt.zero_grad()
        loss = torch.nn.functional.cross_entropy(xt @ w.T + b, yt, weight=weight) + l2 * (w * w).sum()
        loss.backward()
        return loss

    opt.step(closure)
    return w.detach().numpy().copy(), b.detach().numpy().copy()


def rule_settings() -> dict:
    """The module-level reading rules in force, as a grounder's record says what ran."""
    return {"moving_head": MOVING_HEAD, "disjunction": DISJUNCTION, "unknown_motion": UNKNOWN_MOTION is not None,
            "double_negation": DOUBLE_NEGATION, "typo_min_len": [typos.MIN_LEN_1, typos.MIN_LEN_2]}


def _unknown_motion(g: Grounding, split: tuple[str, str] | None) -> Grounding:
    """:data:`UNKNOWN_MOTION`: ``g`` refused when its words outside a negation's scope name a motion
    no box makes."""
    m = None if g.refused else UNKNOWN_MOTION.search(g.text if split is None else split[0])
    if m is None:
        return g
    return Grounding(g.text, None, g.confidence, f"it names a motion no box makes ({m.group(0)!r})")


@dataclass
class Grounder:
    """A fitted grounder (see the module docstring); ``weight (L, E)``, ``bias (L,)`` over
    ``LABELS`` for the classifier methods, or ``weight (3, E)`` unit prototypes for ``prototype``."""

    method: str
    weight: np.ndarray
    bias: np.ndarray
    threshold: float = 0.0
    l2: float = 0.0
    info: dict = field(default_factory=dict)
    vocab: dict = field(default_factory=dict)  # training word counts; empty: no typo correction
    score: str = "confidence"  # the open-set score the threshold is on (SCORES)
    encoder: object = field(default=None, repr=False, compare=False)  # set when loaded for a run; not saved
    corrected: dict = field(default_factory=dict, repr=False, compare=False)  # typo corrections memo; not saved
    probe: list | None = field(default=None, repr=False, compare=False)  # scores compared with the threshold

    def passes(self, score: float) -> bool:
        """Whether an open-set ``score`` reaches the threshold; the one place the threshold is
        compared, so that calibration can list the scores a decision depends on (``probe``)."""
        if self.probe is not None:
            self.probe.append(float(score))
        return score >= self.threshold

    def logits(self, emb: np.ndarray) -> np.ndarray:
        """``(N, E)`` -> ``(N, L)`` label logits (``prototype``: cosine similarities)."""
        return np.asarray(emb, np.float64) @ self.weight.T + self.bias

    def probs(self, emb: np.ndarray) -> np.ndarray:
        """``(N, E)`` -> ``(N, L)`` label probabilities (``prototype``: cosine similarities)."""
        z = self.logits(emb)
        return z if self.method == "prototype" else _softmax(z)

    def _score(self, z: np.ndarray, label: int) -> float:
        """The open-set score (``self.score``) of deciding ``label`` from logits ``z (L,)``."""
        if self.score == "maxlogit":
            return float(z[label])
        p = _softmax(z)
        if self.score == "margin":
            return float(p[label] - np.delete(p, label).max())
        return float(p[label])

    def ground(self, texts: Sequence[str], embed: Embed) -> list[Grounding]:
        """Ground each text; ``embed`` is the (cached) encoder's ``encode``. A negated stop is read
        as "keeps" (:data:`DOUBLE_NEGATION`) and, with a vocabulary, unknown words are corrected
        first; the reason says so (``text`` stays the user's)."""
        texts = [" ".join(t.split()) for t in texts]
        limits = (typos.MIN_LEN_1, typos.MIN_LEN_2, typos.REAL_WORD_ZIPF, DOUBLE_NEGATION)  # settings a grid may change
        for t in texts:  # calibration grounds each text at several thresholds: correct each once
            if (t, limits) not in self.corrected:
                fixed, typo_made = correct_text(restore_apostrophes(t), self.vocab)
                self.corrected[t, limits] = fixed, negated_stops(t) + typo_made
        fixed = [self.corrected[t, limits] for t in texts]
        out = []
        for t, (_, made), g in zip(texts, fixed, self._ground([c for c, _ in fixed], embed)):
            note = ", ".join(f"{a!r} read as {b!r}" for a, b in made)
            out.append(replace(g, text=t, reason=f"{g.reason} ({note})" if note else g.reason))
        return out

    def _ground(self, texts: list[str], embed: Embed) -> list[Grounding]:
        if self.method == "prototype":
            sims = self.probs(embed(list(texts)))
            out = []
            for t, s in zip(texts, sims):
                c = int(np.argmax(s))
                ok = self.passes(s[c])
                out.append(Grounding(t, BOX_CLASSES[c] if ok else None, float(s[c]),
                                     "" if ok else f"similarity {s[c]:.2f} to the nearest class is below {self.threshold:.2f}"))
            return out
        splits = [split_negation(t) if self.method in ("negation-rule", "phrase", "span") else None for t in texts]
        tails = [motion_phrase(t) if self.method == "phrase" and s is None else None for t, s in zip(texts, splits)]
        alts = [scope_alternatives(s[1]) if s and s[1] else None for s in splits]
        # parts read alone when the whole is refused: clauses (phrase), clauses and motion phrases (span)
        reread = {"phrase": clauses_of, "span": motion_phrases}.get(self.method)
        clauses = [reread(t) if reread and s is None else [] for t, s in zip(texts, splits)]
        parts = list(dict.fromkeys([*texts, *(p for s in splits if s for p in s if p), *(t for t in tails if t),
                                    *(p for a in alts if a for p in a), *(c for cs in clauses for c in cs)]))
        z = dict(zip(parts, self.logits(embed(parts)))) if parts else {}
        out = []
        for t, s, tail, alt, cs in zip(texts, splits, tails, alts, clauses):
            g = self._decide(t, z[t], None if s is None else (z.get(s[0]), z.get(s[1])),
                             None if alt is None else [z[p] for p in alt])
            if g.refused and tail is not None:  # the motion phrase alone ("... that whirls around")
                label, _, conf = r = self._read(z[tail])
                if self._names_box(r):
                    g = Grounding(t, label, conf, f"motion phrase {tail!r} ({label})")
            if g.refused and cs:  # one part names the motion ("The box going in circles, grab it")
                reads = [(r, c) for c in cs if self._names_box(r := self._read(z[c]))]
                if len({r[0] for r, _ in reads}) == 1:  # parts naming two different boxes stay refused
                    (label, _, conf), c = max(reads, key=lambda rc: rc[0][2])
                    g = Grounding(t, label, conf, f"{'clause' if self.method == 'phrase' else 'words'} {c!r} ({label})")
            out.append(g)
        if UNKNOWN_MOTION is not None:
            out = [_unknown_motion(g, s) for g, s in zip(out, splits)]
        if DISJUNCTION:
            out = self._disjunctions(out, splits, embed)
        return out

    def _disjunctions(self, out: list[Grounding], splits: list, embed: Embed) -> list[Grounding]:
        """:data:`DISJUNCTION`: a grounded sentence without negation whose sides around "or" name
        different things (two boxes, or a box and the moving boxes) is refused as ambiguous."""
        cands = [(i, sides) for i, (g, s) in enumerate(zip(out, splits)) if not g.refused and s is None
                 and len(sides := [p.strip(" ,;.?!-") for p in OR.split(g.text)]) >= 2 and all(sides)]
        if not cands:
            return out
        flat = [p for _, sides in cands for p in sides]
        reads = dict(zip(flat, self._ground(flat, embed)))
        out = list(out)
        for i, sides in cands:
            named = {reads[p].cls or "moving" for p in sides
                     if not reads[p].refused or reads[p].reason.startswith("ambiguous")}
            if len(named) >= 2:
                out[i] = Grounding(out[i].text, None, out[i].confidence,
                                   "ambiguous: its sides around 'or' name " + " and ".join(sorted(named)))
        return out

    def _names_box(self, read: tuple[str, float, float]) -> bool:
        """Whether a part read alone (:meth:`_read`: label, probability, score) names a box surely
        enough to stand for a refused sentence: a box label, probability >= PHRASE_MIN and a score
        at the threshold."""
        label, prob, conf = read
        return label in BOX_CLASSES and prob >= PHRASE_MIN and self.passes(conf)

    def _read(self, z: np.ndarray) -> tuple[str, float, float]:
        """Label, probability and open-set score of one part (logits ``z (L,)``), a box class
        winning over a generic ``moving`` when it is at least ``QUALIFIED_RATIO`` as likely."""
        p = _softmax(z)
        i = int(np.argmax(p))
        if LABELS[i] == "moving":
            b = int(np.argmax(p[: len(BOX_CLASSES)]))
            if p[b] >= QUALIFIED_RATIO * p[LABELS.index("moving")]:
                i = b
        return LABELS[i], float(p[i]), self._score(z, i)

    def _decide(self, text: str, whole: np.ndarray, neg: tuple[np.ndarray | None, np.ndarray | None] | None,
                alternatives: list[np.ndarray] | None = None) -> Grounding:
        (label, _, conf), how = self._read(whole), "whole sentence"
        both = [self._read(a) for a in alternatives or ()]
        read = {r[0] for r in both}
        if neg is not None and ({"linear", "circular"} <= read or ("moving" in read and read & {"linear", "circular"})):
            # the scope negates both motions (or a motion and moving at all): the box at rest, as
            # sure as the least sure reading
            return self._decide_label(text, "rest", min(r[2] for r in both), "negation of both motions")
        if neg is not None:
            head, scope = neg
            s_top = int(np.argmax(scope)) if scope is not None else LABELS.index(NONE)
            s_label = LABELS[s_top]
            negated = NEGATE[s_label]
            h_read = self._read(head) if head is not None else (NONE, 0.0, 0.0)
            if MOVING_HEAD is not None and negated in ("linear", "circular") and (
                    head is None or _softmax(head)[[LABELS.index(x) for x in MOTION_LABELS]].sum() < MOVING_HEAD):
                return Grounding(text, None, self._score(scope, s_top), f"ambiguous: not {s_label} fits the {negated} "
                                 "box and the box at rest (say 'the moving one that ...')")
            if negated in BOX_CLASSES:
                label, conf, how = negated, self._score(scope, s_top), f"negation of {s_label}"
            else:
                h_label, _, h_conf = h_read
                if h_label in BOX_CLASSES:
                    label, conf, how = h_label, h_conf, f"words before the negation ({h_label})"
                else:
                    label, how = (negated if negated == "moving" else h_label), f"negation of {s_label}"
                    conf = self._score(scope, s_top) if scope is not None else 0.0
        return self._decide_label(text, label, conf, how)

    def _decide_label(self, text: str, label: str, conf: float, how: str) -> Grounding:
        """The grounding of a decided label: refused for ``moving``, ``none`` or a score below
        the threshold."""
        if label == "moving":
            return Grounding(text, None, conf, "ambiguous: it fits both moving boxes (" + how + ")")
        if label == NONE:
            return Grounding(text, None, conf, "it names no box by a motion this robot knows (" + how + ")")
        if not self.passes(conf):
            return Grounding(text, None, conf, f"unsure: {self.score} {conf:.2f} for {label} is below the "
                                               f"validated threshold {self.threshold:.2f}")
        return Grounding(text, label, conf, how)

    def to_dict(self) -> dict:
        d = {"method": self.method, "weight": self.weight.tolist(), "bias": self.bias.tolist(),
             "threshold": self.threshold, "l2": self.l2, "info": self.info}
        if self.vocab:
            d["vocab"] = dict(sorted(self.vocab.items()))
        if self.score != "confidence":
            d["score"] = self.score
        return d

    @classmethod
    def from_dict(cls, d: dict) -> Grounder:
        try:
            return cls(d["method"], np.asarray(d["weight"], np.float64), np.asarray(d["bias"], np.float64),
                       float(d["threshold"]), float(d.get("l2", 0.0)), dict(d.get("info", {})),
                       {str(k): int(v) for k, v in d.get("vocab", {}).items()}, str(d.get("score", "confidence")))
        except (KeyError, TypeError, ValueError) as e:
            raise LadybotError(f"malformed grounder ({e})") from None


def fit_grounder(train: Sequence[Sentence], embed: Embed, method: str = "negation-rule", l2: float = 1e-3,
                 typos: bool = False, score: str = "confidence") -> Grounder:
    """Fit a grounder (threshold 0) on training sentences; see the module docstring. ``typos``:
    keep the training vocabulary and correct unknown words before grounding; ``score``: the
    open-set score the threshold is on (:data:`SCORES`)."""
    if score not in SCORES:
        raise LadybotError(f"unknown open-set score {score!r} (choose from {', '.join(SCORES)})")
    g = _fit(train, embed, method, l2)
    g.score = score
    if typos:
        g.vocab = vocabulary(s.text for s in train)
    return g


def _fit(train: Sequence[Sentence], embed: Embed, method: str, l2: float) -> Grounder:
    if method not in METHODS:
        raise LadybotError(f"unknown grounding method {method!r} (choose from {', '.join(METHODS)})")
    if method == "prototype":
        rows = [s for s in train if s.cls in BOX_CLASSES and s.kind not in ("negation",)]
        emb = embed([s.text for s in rows])
        proto = np.stack([emb[[i for i, s in enumerate(rows) if s.cls == c]].mean(axis=0) for c in BOX_CLASSES])
        proto /= np.linalg.norm(proto, axis=1, keepdims=True)
        return Grounder(method, proto.astype(np.float64), np.zeros(len(BOX_CLASSES)), 0.0, 0.0)
    # negation-rule and phrase learn only positive readings; negated sentences are left to the rule
    rows = [s for s in train if method == "classifier" or not (s.kind == "negation" or NEGATION.search(s.text))]
    emb = embed([s.text for s in rows])
    w, b = _fit_softmax(emb, np.array([LABELS.index(s.label) for s in rows]), len(LABELS), l2)
    return Grounder(method, w, b, 0.0, l2)


def grounding_metrics(groundings: Sequence[Grounding], sentences: Sequence[Sentence]) -> dict:
    """Accuracy per class and kind on labelled sentences: a box sentence is right when grounded
    to its class, a ``none`` sentence when refused; plus the share of valid sentences refused."""
    ok = np.array([(g.cls is None) if s.cls == NONE else (g.cls == s.cls) for g, s in zip(groundings, sentences)])
    ref = np.array([g.refused for g in groundings])
    cls = np.array([s.cls for s in sentences])
    kind = np.array([s.kind for s in sentences])
    valid = cls != NONE
    out = {c: float(ok[cls == c].mean()) for c in CLASSES if (cls == c).any()}
    if (valid & (kind == "negation")).any():
        out["negation"] = float(ok[valid & (kind == "negation")].mean())
    if valid.any():
        out["valid_refused"] = float(ref[valid].mean())
    out["overall"] = float(ok.mean())
    out["n"] = len(sentences)
    return out


def threshold_outcomes(grounder: Grounder, texts: Sequence[str], embed: Embed) -> list[tuple[np.ndarray, list]]:
    """Each text's decision as a step function of the threshold: ``(breaks (m,), classes (m+1))``
    where the class decided at threshold ``t`` is ``classes[k]`` for the first break ``breaks[k] >= t``,
    and ``classes[m]`` above every break (``None``: refused).

    A decision compares scores with the threshold only as ``score >= t`` (:meth:`Grounder.passes`),
    so it is constant between consecutive compared scores: the text is grounded once at each score
    its decisions compare (found by probing, until no new one appears) and once above them all."""
    out = []
    for text in texts:
        breaks: set[float] = set()
        classes: dict[float, str | None] = {}
        pending = [-np.inf, np.inf]
        while pending:
            t = pending.pop()
            probe: list[float] = []
            g = replace(grounder, threshold=t, probe=probe).ground([text], embed)[0]
            classes[t] = g.cls
            for score in set(probe) - breaks:
                breaks.add(score)
                pending.append(score)
        b = np.array(sorted(breaks))
        out.append((b, [classes[x] for x in b] + [classes[np.inf]]))
    return out


def calibrate_threshold(grounder: Grounder, val: Sequence[Sentence], embed: Embed, max_valid_refused: float = 0.01,
                        step: float | None = None) -> float:
    """The threshold that makes the most validation decisions right, among those refusing at
    most ``max_valid_refused`` of the valid validation sentences; the lowest such on ties.
    Candidates: every validation score (exact), or with ``step`` a grid in those steps from 0 (or
    the lowest score) to the highest. Exact at every candidate, without re-grounding every
    sentence at every candidate: each sentence's decision is a step function of the threshold
    (:func:`threshold_outcomes`), summed over candidates by a difference array."""
    memo: dict[str, np.ndarray] = {}

    def cached(texts: list[str]) -> np.ndarray:
        new = [t for t in dict.fromkeys(texts) if t not in memo]
        if new:
            memo.update(zip(new, embed(new)))
        return np.stack([memo[t] for t in texts])

    texts = [s.text for s in val]
    gs = replace(grounder, threshold=-np.inf).ground(texts, cached)  # one batch embeds every text and part
    conf = np.array([g.confidence for g in gs])
    lowest = 0.0 if grounder.method != "prototype" and grounder.score == "confidence" else -np.inf
    if step is None:
        cands = np.unique(np.concatenate([[lowest], conf]))
    else:
        cands = np.arange(min(0.0, conf.min()), conf.max() + step, step)
    n_ok = np.zeros(len(cands) + 1, np.int64)  # difference arrays over candidate indices
    n_extra = np.zeros(len(cands) + 1, np.int64)
    valid = np.array([s.cls != NONE for s in val])
    for s, g0, (breaks, classes) in zip(val, gs, threshold_outcomes(grounder, texts, cached)):
        # candidate j takes classes[k] for the first break >= cands[j]: k changes where cands passes a break
        edges = np.concatenate([[0], np.searchsorted(cands, breaks, side="right"), [len(cands)]])
        for k, cls in enumerate(classes):
            lo, hi = edges[k], edges[k + 1]
            if lo >= hi:
                continue
            if (cls is None) if s.cls == NONE else (cls == s.cls):
                n_ok[lo] += 1
                n_ok[hi] -= 1
            if s.cls != NONE and cls is None and not g0.refused:  # a refusal the threshold caused
                n_extra[lo] += 1
                n_extra[hi] -= 1
    ok_share = np.cumsum(n_ok)[:-1] / len(val)
    extra_share = np.cumsum(n_extra)[:-1] / valid.sum() if valid.any() else np.zeros(len(cands))
    best, best_score = cands[0], -1.0
    for t, ok, extra in zip(cands, ok_share, extra_share):
        if valid.any() and extra > max_valid_refused:
            continue
        if ok > best_score + 1e-12:
            best, best_score = t, float(ok)
    return float(best)


def save_grounder(path: str | Path, grounder: Grounder) -> None:
    from ladybot.io import write_text

    write_text(Path(path), json.dumps(grounder.to_dict()))


def load_grounder(path: str | Path) -> Grounder:
    p = Path(path)
    try:
        return Grounder.from_dict(json.loads(p.read_text("utf-8")))
    except FileNotFoundError:
        raise LadybotError(f"{path}: grounder file not found") from None
    except json.JSONDecodeError as e:
        raise LadybotError(f"{path}: unreadable grounder ({e})") from None
