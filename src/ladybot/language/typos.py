"""Typo tolerance for grounding: a word the training sentences never use is read as the training
word it is one (long words: two) edits away from, before the sentence is embedded.

An edit is an insertion, deletion, substitution or swap of two adjacent letters (optimal string
alignment, the restricted Damerau-Levenshtein distance): "striaght" -> "straight" (a swap),
"cirlce" -> "circle", "rset" -> "rest". Short words are never changed (too many
real words are one edit apart), and a word with no training word close enough stays as it is.
A real English word is never "corrected" either ("swaying" is not a typo of "staying"): a word
whose Zipf frequency in English (``wordfreq``, offline data shipped in the package; 3 = once per
million words) is at least :data:`REAL_WORD_ZIPF` is kept as written.
The word-length limits and the Zipf threshold were chosen on the validation sentences for the
earlier grounder (their grids are in git history) and kept for the learned one
(``benchmarks/bench_grounder.py``: with and without typo correction).
"""

from __future__ import annotations

import re
from collections import Counter
from collections.abc import Iterable

WORD = re.compile(r"[A-Za-z]+")
MIN_LEN_1 = 4
"""Words of at least this many letters may be corrected by one edit (4 reads "rset" and "stil" as
"rest" and "still"; chosen on val with the real-word guard)."""
MIN_LEN_2 = 8
"""Words of at least this many letters may be corrected by two edits (val: ties with never)."""
REAL_WORD_ZIPF: float | None = 2.0
"""A word at least this frequent in English (Zipf scale, ``wordfreq``) is a real word and is never
corrected; None: no guard. Chosen on val (the real-word grid, commit 0eab067): misspellings have
Zipf below 1.5 ("stright" 1.5, "straigth" 0), the real words they were mistaken for do not
("swaying" 3.1, "slanting" 2.25, "burning" 4.5)."""


def zipf(word: str) -> float:
    """Zipf frequency of ``word`` in English (log10 of occurrences per billion words; 0: unseen)."""
    from wordfreq import zipf_frequency  # offline: the frequency lists ship inside the package

    return float(zipf_frequency(word, "en"))


def osa_distance(a: str, b: str, limit: int = 2) -> int:
    """Optimal-string-alignment edit distance of ``a`` and ``b``, or ``limit + 1`` when it is
    larger than ``limit`` (early exit)."""
    if abs(len(a) - len(b)) > limit:
        return limit + 1
    prev2: list[int] = []
    prev = list(range(len(b) + 1))
    for i in range(1, len(a) + 1):
        cur = [i] + [0] * len(b)
        for j in range(1, len(b) + 1):
            cost = a[i - 1] != b[j - 1]
            cur[j] = min(prev[j] + 1, cur[j - 1] + 1, prev[j - 1] + cost)
            if i > 1 and j > 1 and a[i - 1] == b[j - 2] and a[i - 2] == b[j - 1]:
                cur[j] = min(cur[j], prev2[j - 2] + 1)
        if min(cur) > limit:
            return limit + 1
        prev2, prev = prev, cur
    return prev[-1]


def vocabulary(texts: Iterable[str]) -> dict[str, int]:
    """Lower-case word counts of ``texts`` (letters only)."""
    return dict(Counter(w.lower() for t in texts for w in WORD.findall(t)))


def max_edits(word: str, min_len_1: int | None = None, min_len_2: int | None = None) -> int:
    """How many edits a word of this length may be corrected by (0, 1 or 2); the limits default
    to :data:`MIN_LEN_1` and :data:`MIN_LEN_2`."""
    min_len_1 = MIN_LEN_1 if min_len_1 is None else min_len_1
    min_len_2 = MIN_LEN_2 if min_len_2 is None else min_len_2
    n = len(word)
    return 2 if n >= min_len_2 else 1 if n >= min_len_1 else 0


def correct_word(word: str, vocab: dict[str, int], min_len_1: int | None = None, min_len_2: int | None = None) -> str | None:
    """The training word nearest ``word`` (lower case) within its edit budget, the most frequent
    on ties (then alphabetical); None when ``word`` is a training word, a real English word
    (:data:`REAL_WORD_ZIPF`) or none is close enough."""
    w = word.lower()
    k = max_edits(w, min_len_1, min_len_2)
    if w in vocab or k == 0:
        return None
    if REAL_WORD_ZIPF is not None and zipf(w) >= REAL_WORD_ZIPF:
        return None  # a real word, not a typo
    best: tuple[int, int, str] | None = None
    for v, n in vocab.items():
        if len(v) < (MIN_LEN_1 if min_len_1 is None else min_len_1):
            continue
        d = osa_distance(w, v, k)
        if d <= k and (best is None or (d, -n, v) < best):
            best = (d, -n, v)
    return None if best is None else best[2]


def correct_text(text: str, vocab: dict[str, int], min_len_1: int | None = None,
                 min_len_2: int | None = None) -> tuple[str, list[tuple[str, str]]]:
    """``text`` with each unknown word replaced by its correction (the first letter's case kept)
    and the ``(word, correction)`` pairs made."""
    if not vocab:
        return text, []
    made: list[tuple[str, str]] = []

    def sub(m: re.Match) -> str:
        word = m.group(0)
        c = correct_word(word, vocab, min_len_1, min_len_2)
        if c is None:
            return word
        c = c.capitalize() if word[0].isupper() else c
        made.append((word, c))
        return c

    return WORD.sub(sub, text), made
