"""The refusal threshold's calibration is exact: it picks what re-grounding at every candidate picks."""

from __future__ import annotations

import hashlib
from dataclasses import replace

import numpy as np
import pytest

from ladybot.language.grounding import NONE, calibrate_threshold, fit_grounder, load_sentences, normalise


def _bag_of_words(texts: list[str]) -> np.ndarray:
    """A cheap encoder with some meaning: each word hashed into one of 48 dimensions."""
    out = np.zeros((len(texts), 48))
    for i, t in enumerate(texts):
        for w in normalise(t).split():
            out[i, int(hashlib.sha256(w.encode()).hexdigest(), 16) % 48] += 1.0
    return out / np.maximum(np.linalg.norm(out, axis=1, keepdims=True), 1e-12)


def _by_regrounding(grounder, val, max_valid_refused: float) -> tuple[float, int]:
    """The definition, computed the slow way: ground every sentence at every candidate threshold;
    also how many different accuracies the candidates give."""
    texts = [s.text for s in val]
    base = replace(grounder, threshold=-np.inf).ground(texts, _bag_of_words)
    conf = np.array([g.confidence for g in base])
    lowest = 0.0 if grounder.method != "prototype" and grounder.score == "confidence" else -np.inf
    valid = np.array([s.cls != NONE for s in val])
    best, best_score, scores = None, -1.0, set()
    for t in np.unique(np.concatenate([[lowest], conf])):
        gs = replace(grounder, threshold=t).ground(texts, _bag_of_words)
        ok = np.array([(g.cls is None) if s.cls == NONE else (g.cls == s.cls) for g, s in zip(gs, val)])
        extra = np.array([g.cls is None and not b.refused for g, b in zip(gs, base)])
        scores.add(float(ok.mean()))
        if extra[valid].mean() > max_valid_refused:
            continue
        if ok.mean() > best_score + 1e-12:
            best, best_score = t, float(ok.mean())
    return float(best), len(scores)


@pytest.fixture(scope="module")
def sentences():
    sents = load_sentences()
    train = [s for s in sents if s.set == "train"][::4]
    val = [s for s in sents if s.set == "val"][::20]
    return train, val


@pytest.mark.parametrize("method,score,budget", [("span", "margin", 0.01), ("span", "confidence", 0.2),
                                                 ("phrase", "maxlogit", 0.05), ("prototype", "confidence", 0.1)])
def test_calibration_equals_regrounding_at_every_candidate(sentences, method, score, budget):
    train, val = sentences
    g = fit_grounder(train, _bag_of_words, method, 1e-3, typos=True, score=score)
    expected, n_scores = _by_regrounding(g, val, budget)
    assert n_scores > 3  # the threshold matters here: the candidates differ in accuracy
    assert calibrate_threshold(g, val, _bag_of_words, max_valid_refused=budget) == expected
