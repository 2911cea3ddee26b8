"""Generators of the grounding training rows shipped as package data (``language/*.tsv``).

Each writes, once and with a fixed seed, training sentences that widen what the text-side
grounder has seen, guarded so that no held-out sentence is copied:

- :mod:`.vocab`: thesaurus words for each motion, in frames (``grounding_vocab.tsv``);
- :mod:`.frames`: known motions in other request verbs, object nouns and places
  (``grounding_frames.tsv``);
- :mod:`.shapes`: shapes, sizes and colours without a motion (a section of ``grounding.tsv``).

Regenerate with ``python -m ladybot.language.training_rows.vocab > src/ladybot/language/grounding_vocab.tsv``
(``frames`` likewise; ``shapes`` prints its rows). ``tests/test_training_rows.py`` regenerates
each and compares it with the committed file byte for byte.
"""

from __future__ import annotations

from ladybot.language.grounding import normalise


def trigrams(text: str) -> set[tuple[str, ...]]:
    """The word trigrams of ``text`` after normalising (the guards' measure of a near copy)."""
    w = normalise(text).split()
    return {tuple(w[i:i + 3]) for i in range(len(w) - 2)}
