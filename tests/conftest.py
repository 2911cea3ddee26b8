"""Shared fixtures: a small data set on disk and a deterministic fake encoder."""

from __future__ import annotations

import hashlib

import numpy as np
import pytest

from ladybot.data.episodes import TabletopDataConfig, write_dataset


class FakeEncoder:
    """Deterministic pseudo-embeddings from a text hash (unit tests only; the CLI never uses it)."""

    name = "fake"
    key = "fake-0"

    def __init__(self, dim: int = 8) -> None:
        self.dim = dim
        self.calls: list[list[str]] = []

    def encode(self, texts: list[str]) -> np.ndarray:
        self.calls.append(list(texts))
        out = []
        for t in texts:
            seed = int.from_bytes(hashlib.sha256(t.encode()).digest()[:8], "little")
            v = np.random.default_rng(seed).standard_normal(self.dim)
            out.append(v / np.linalg.norm(v))
        return np.asarray(out, np.float32)


@pytest.fixture
def fake_encoder() -> FakeEncoder:
    return FakeEncoder()


@pytest.fixture(scope="session")
def small_data(tmp_path_factory) -> tuple:
    """10 episodes (8 train, 2 test) written to disk."""
    d = tmp_path_factory.mktemp("data")
    cfg = TabletopDataConfig(episodes=10, seed=3)
    meta = write_dataset(d, cfg, progress=False)
    return d, cfg, meta
