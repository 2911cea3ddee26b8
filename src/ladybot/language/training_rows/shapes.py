"""Shape, size and colour rows of ``grounding.tsv``: words that name no motion, so no box.

A shape is not a motion: "the round box" names no box (class none). Each word of a systematic
list of shape, size and colour words (and of shape features: "with round corners") in a few
frames, seed 0; a row is dropped when it is another sentence of the data after normalising, or
shares a word trigram with a held-out (val or test) sentence, so no held-out set is near-copied.
The rows are a section of ``grounding.tsv`` under the comment :data:`SECTION`.

The held-out sentences the guard reads are those the file held when the rows were written: its
first :data:`HELD_OUT_ROWS` val/test rows (held-out sets are only ever added after them, so a
later set does not change the rows). ``tests/test_training_rows.py`` checks that this writes the
committed section byte for byte.

    python -m ladybot.language.training_rows.shapes
"""

from __future__ import annotations

import random
import sys
from importlib import resources

from ladybot.language.grounding import load_sentences, normalise
from ladybot.language.training_rows import trigrams

SEED = 0
SECTION = "# shapes, sizes and colours without a motion"
"""The start of the comment above the rows in ``grounding.tsv``."""
HELD_OUT_ROWS = 694
"""Val/test rows ``grounding.tsv`` held, in file order, when the rows were written."""
SHAPES = ("round", "rounded", "square", "rectangular", "oval", "spherical", "cylindrical", "curved", "flat",
          "triangular", "cubic", "hexagonal", "straight-sided", "pointed", "long", "narrow", "wide", "thin",
          "big", "large", "little", "red", "yellow", "grey", "brown", "pink")
FEATURES = ("round corners", "a round hole", "a circular label", "a curved lid", "square corners",
            "straight edges", "a flat top", "a ring painted on it", "a round sticker", "sharp corners")
VERBS = ("Pick", "Grab", "Take", "Get", "Fetch", "Hand me", "Select", "Bring me")
OBJECTS = ("box", "cube", "block", "crate", "object", "one", "package", "thing", "carton")


def _grounding_lines() -> list[str]:
    return resources.files("ladybot").joinpath("language/grounding.tsv").read_text("utf-8").split("\n")


def committed_rows() -> list[str]:
    """The section's rows as ``grounding.tsv`` holds them (the lines after its comment)."""
    lines = _grounding_lines()
    start = next(i for i, line in enumerate(lines) if line.startswith(SECTION))
    while lines[start].startswith("#"):
        start += 1
    end = start
    while end < len(lines) and lines[end] and not lines[end].startswith("#"):
        end += 1
    return lines[start:end]


def generate(seed: int = SEED) -> list[str]:
    """The rows' texts (class none, kind unknown), guarded as the module docstring says."""
    held_rows = [p[3] for p in (line.split("\t") for line in _grounding_lines() if line and not line.startswith("#"))
                 if p[0] in ("val", "test")][:HELD_OUT_ROWS]
    held = set().union(*(trigrams(t) for t in held_rows))
    own = {line.split("\t")[3] for line in committed_rows()}
    taken = {normalise(s.text) for s in load_sentences() if not (s.set == "train" and s.text in own)}
    rng = random.Random(seed)
    rows = [f"{rng.choice(VERBS)} the {s} {rng.choice(OBJECTS)}" for s in SHAPES for _ in range(2)]
    rows += [f"{rng.choice(VERBS)} the {rng.choice(OBJECTS)} with {f}" for f in FEATURES for _ in range(2)]
    out: list[str] = []
    for r in rows:
        k = normalise(r)
        if k not in taken and not trigrams(r) & held:
            taken.add(k)
            out.append(r)
    return out


def render() -> str:
    """The section's rows, one ``train<TAB>none<TAB>unknown<TAB>text`` line each."""
    return "".join(f"train\tnone\tunknown\t{text}\n" for text in generate())


if __name__ == "__main__":
    sys.stdout.write(render())
