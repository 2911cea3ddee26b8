"""The language side of training: which instructions a variant sees, and their augmentation."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ladybot.language.instructions import InstructionBags


@dataclass
class TextTable:
    """The training texts of a variant and their embeddings.

    ``texts[c]`` are class ``c``'s training instructions (canonical first); ``embeddings[c]``
    is ``(len(texts[c]), E)``. Empty for ``no-language``.
    """

    classes: tuple[str, ...]
    texts: dict[str, tuple[str, ...]]
    embeddings: dict[str, np.ndarray]

    @property
    def dim(self) -> int:
        return 0 if not self.embeddings else next(iter(self.embeddings.values())).shape[1]


def text_table(variant: str, bags: InstructionBags, encoder) -> TextTable:
    """Which instructions a variant trains on, embedded by ``encoder``."""
    if variant == "no-language":
        return TextTable(bags.classes, {c: () for c in bags.classes}, {})
    texts = {c: (bags.train[c] if variant == "bag" else (bags.canonical[c],)) for c in bags.classes}
    return TextTable(bags.classes, texts, {c: encoder.encode(list(t)) for c, t in texts.items()})


def sample_embeddings(
    table: TextTable, cls: np.ndarray, rng: np.random.Generator, mix: float, noise: float
) -> np.ndarray | None:
    """``(B, E)`` training embeddings for windows naming classes ``cls: (B,)``."""
    if not table.embeddings:
        return None
    out = np.empty((cls.size, table.dim), np.float32)
    for ci, c in enumerate(table.classes):
        rows = np.flatnonzero(cls == ci)
        emb = table.embeddings[c]  # (K, E)
        weights = np.zeros((rows.size, emb.shape[0]))
        weights[np.arange(rows.size), rng.integers(0, emb.shape[0], rows.size)] = 1.0
        if mix > 0 and emb.shape[0] > 1:
            mixed = rng.random(rows.size) < mix
            g = rng.gamma(1.0, size=(int(mixed.sum()), emb.shape[0]))
            weights[mixed] = g / g.sum(axis=1, keepdims=True)
        out[rows] = (weights @ emb).astype(np.float32)
    if noise > 0:
        out += noise * rng.standard_normal(out.shape).astype(np.float32)
    if mix > 0 or noise > 0:
        out /= np.maximum(np.linalg.norm(out, axis=1, keepdims=True), 1e-12)
    return out
