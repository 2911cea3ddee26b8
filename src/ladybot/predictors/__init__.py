"""Predict: loaded runs and the closed-loop predictors (network, ground truth, filters)."""

from __future__ import annotations

from typing import Any

from ladybot.errors import LadybotError
from ladybot.predictors.base import PREDICTORS, ClosedLoopPredictor, register_predictor

__all__ = ["PREDICTORS", "ClosedLoopPredictor", "make_predictor", "register_predictor"]


def make_predictor(name: str, loaded_run: Any, instruction: Any, **options) -> ClosedLoopPredictor:
    """The registered predictor ``name`` for a run and one instruction."""
    import ladybot.predictors.ladynet  # noqa: F401  (registers the built-in predictors)
    import ladybot.predictors.tabletop_filters  # noqa: F401  (kalman_cv, imm, imm_language)

    if name not in PREDICTORS:
        raise LadybotError(f"unknown predictor {name!r} (choose from {', '.join(PREDICTORS)})")
    return PREDICTORS[name](loaded_run, instruction, **options)
