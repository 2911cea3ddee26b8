"""Refusal for the hand task: does an instruction name one of the two actions at all?

The hand runs keep their network and their words (Table 7 reads the instruction's own
embedding); this classifier only decides whether to refuse. A softmax over the sentence
embedding with labels ``high_five``, ``toast_wine`` and ``none``, fitted on Table 6's training
bag, our ``hands_grounding.tsv`` training sentences and the table-top ``none`` training sentences
(words for another task are words this task does not know); the refusal threshold is chosen on
the ``val`` sentences (at most 1 % of valid ones refused by it). Fitted in a second when a hand
run is opened, cached per encoder in the process; deterministic (L-BFGS, float64).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from importlib import resources

import numpy as np

from ladybot.language.grounding import NONE, Embed, Grounding, _fit_softmax, load_sentences, tsv_rows
from ladybot.language.instructions import load_bags


@dataclass
class ActionRefuser:
    """``weight (L, E)``, ``bias (L,)`` over ``labels`` (the actions, then ``none``)."""

    labels: tuple[str, ...]
    weight: np.ndarray
    bias: np.ndarray
    threshold: float = 0.0
    refuse_only = True
    method = "action-refusal"

    def ground(self, texts: Sequence[str], embed: Embed) -> list[Grounding]:
        z = np.asarray(embed(list(texts)), np.float64) @ self.weight.T + self.bias
        p = np.exp(z - z.max(axis=1, keepdims=True))
        p /= p.sum(axis=1, keepdims=True)
        out = []
        for t, row in zip(texts, p):
            k = int(np.argmax(row))
            if self.labels[k] == NONE:
                out.append(Grounding(t, None, float(row[k]), "it names neither action this task knows"))
            elif row[k] < self.threshold:
                out.append(Grounding(t, None, float(row[k]), f"unsure: confidence {row[k]:.2f} is below the "
                                                             f"validated threshold {self.threshold:.2f}"))
            else:
                out.append(Grounding(t, self.labels[k], float(row[k]), ""))
        return out


def _hand_sentences() -> list[tuple[str, str, str]]:
    raw = resources.files("ladybot").joinpath("language/hands_grounding.tsv").read_text("utf-8")
    rows = tsv_rows(raw, "ladybot/language/hands_grounding.tsv", "set<TAB>class<TAB>kind<TAB>text")
    return [(parts[0], parts[1], parts[3]) for _, parts in rows]


_CACHE: dict[tuple[str, int], ActionRefuser] = {}


def fit_action_refuser(encoder, l2: float = 1e-5) -> ActionRefuser:
    """The hand task's refuser for ``encoder`` (fitted once per encoder key in a process)."""
    if (encoder.key, encoder.dim) in _CACHE:
        return _CACHE[(encoder.key, encoder.dim)]
    bags = load_bags("hands")
    labels = (*bags.classes, NONE)
    rows = [(c, t) for c in bags.classes for t in bags.train[c]]
    rows += [(c, t) for s, c, t in _hand_sentences() if s == "train"]
    rows += [(NONE, s.text) for s in load_sentences(with_paper_bag=False) if s.set == "train" and s.cls == NONE]
    rows += [(NONE, t) for c in load_bags("tabletop").classes for t in load_bags("tabletop").train[c]]
    emb = encoder.encode([t for _, t in rows])
    w, b = _fit_softmax(emb, np.array([labels.index(c) for c, _ in rows]), len(labels), l2)
    r = ActionRefuser(labels, w, b, 0.0)
    val = [(c, t) for s, c, t in _hand_sentences() if s == "val"]
    r.threshold = _calibrate(r, val, encoder.encode)
    _CACHE[(encoder.key, encoder.dim)] = r
    return r


def _calibrate(r: ActionRefuser, val: list[tuple[str, str]], embed: Embed, max_valid_refused: float = 0.01) -> float:
    r0 = ActionRefuser(r.labels, r.weight, r.bias, 0.0)
    gs = r0.ground([t for _, t in val], embed)
    valid = np.array([c != NONE for c, _ in val])
    best, best_score = 0.0, -1.0
    for t in np.unique([0.0, *[g.confidence for g in gs]]):
        refused = np.array([g.cls is None or g.confidence < t for g in gs])
        extra = refused & ~np.array([g.cls is None for g in gs])
        if extra[valid].mean() > max_valid_refused:
            continue
        ok = np.where(valid, ~refused & np.array([g.cls == c for g, (c, _) in zip(gs, val)]), refused)
        if ok.mean() > best_score + 1e-12:
            best, best_score = float(t), float(ok.mean())
    return best
