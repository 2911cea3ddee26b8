"""The closed-loop predictor protocol and the ``PREDICTORS`` registry.

Two protocols with distinct names live in this package's neighbourhood:

- the *network* (:class:`ladybot.model.ladynet.Network`): ``forward(batch) -> (loss, info)``
  for training and ``predict(pose, lookahead_s, embedding) -> (logits, offset)`` on tensors;
- the *closed-loop predictor* (:class:`ClosedLoopPredictor`, here): what the grasp loop asks at
  every control step, ``predict(observed, lookahead_s) -> (scores, position)`` on one observed
  window, with ``reset()`` between episodes. A network run, a filter or a scripted oracle can
  each be one; register a factory in :data:`PREDICTORS` to make it selectable by name
(:func:`ladybot.predictors.make_predictor` builds one).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class ClosedLoopPredictor(Protocol):
    """Scores over the boxes and the chosen box's future position from one observed window."""

    def reset(self) -> None:
        """Forget any state of the previous episode."""

    def predict(self, observed: np.ndarray, lookahead_s: float) -> tuple[np.ndarray, np.ndarray]:
        """observed: (N, W+1, 3) observed box positions of frames k-W..k [m]; lookahead_s [s].
        Returns scores (N,) summing to 1 and the chosen box's predicted position (3,) [m]."""


PredictorFactory = Callable[..., ClosedLoopPredictor]

PREDICTORS: dict[str, PredictorFactory] = {}
"""Closed-loop predictors by name; a factory takes ``(loaded_run, instruction, **options)``."""


def register_predictor(name: str, factory: PredictorFactory) -> PredictorFactory:
    """Add a closed-loop predictor factory (a name already taken is an error)."""
    if name in PREDICTORS and PREDICTORS[name] is not factory:
        raise ValueError(f"predictor {name!r} is already registered")
    PREDICTORS[name] = factory
    return factory
