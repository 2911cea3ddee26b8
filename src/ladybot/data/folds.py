"""A fold: one train/test split of a data set, as the trainer, the evaluator and a task see it."""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class Fold:
    """One train/test split of a data set.

    name: ``None`` for a task with a single split (its run folder is the run itself), else the
    fold's name (its run lives in ``RUN/fold-<name>/``); record: what the fold's run stores in
    its config and what evaluation checks (e.g. the held-out subject).
    """

    name: str | None
    record: dict = field(default_factory=dict)
