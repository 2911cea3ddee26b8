"""Write the shape / size / colour rows of grounding.tsv (lang3 session), once, seed 0.

A shape is not a motion: "the round box" names no box (class none). Each word of a systematic
list of shape, size and colour words (and of shape features: "with round corners") in a few
frames; rows already in grounding.tsv or sharing a word trigram with any val or test sentence are
dropped, so neither held-out set is near-copied. Re-run now, it would drop its own rows (they are
in grounding.tsv, under their comment); it prints what it would write.

    PYTHONPATH=src python benchmarks/grounding_shapes.py
"""

from __future__ import annotations

import random

from ladybot.language.grounding import load_sentences, normalise

SHAPES = ("round", "rounded", "square", "rectangular", "oval", "spherical", "cylindrical", "curved", "flat",
          "triangular", "cubic", "hexagonal", "straight-sided", "pointed", "long", "narrow", "wide", "thin",
          "big", "large", "little", "red", "yellow", "grey", "brown", "pink")
FEATURES = ("round corners", "a round hole", "a circular label", "a curved lid", "square corners",
            "straight edges", "a flat top", "a ring painted on it", "a round sticker", "sharp corners")
VERBS = ("Pick", "Grab", "Take", "Get", "Fetch", "Hand me", "Select", "Bring me")
OBJECTS = ("box", "cube", "block", "crate", "object", "one", "package", "thing", "carton")


def _trigrams(text: str) -> set[tuple[str, ...]]:
    w = normalise(text).split()
    return {tuple(w[i:i + 3]) for i in range(len(w) - 2)}


def generate(seed: int = 0) -> list[str]:
    """The rows' texts (class none, kind unknown), guarded as the module docstring says."""
    sents = load_sentences()
    held = set().union(*(_trigrams(s.text) for s in sents if s.set in ("val", "test")))
    taken = {normalise(s.text) for s in sents}
    rng = random.Random(seed)
    rows = [f"{rng.choice(VERBS)} the {s} {rng.choice(OBJECTS)}" for s in SHAPES for _ in range(2)]
    rows += [f"{rng.choice(VERBS)} the {rng.choice(OBJECTS)} with {f}" for f in FEATURES for _ in range(2)]
    out: list[str] = []
    for r in rows:
        k = normalise(r)
        if k not in taken and not _trigrams(r) & held:
            taken.add(k)
            out.append(r)
    return out


if __name__ == "__main__":
    for text in generate():
        print(f"train\tnone\tunknown\t{text}")
