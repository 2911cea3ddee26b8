"""The filters of :mod:`ladybot.predictors.filters` as references on the table-top test windows.

:func:`evaluate_filters` fits them on the training split (:func:`ladybot.predictors.tabletop_filters.fit_on_training`)
and measures each filter's pose error on the true target of the fixed test windows; there the
language IMM is primed with the named class (in the grasp loop it is grounded from the words).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ladybot.evaluation.metrics import pose_errors
from ladybot.predictors.filters import FILTERS, FilterParams, filter_predict
from ladybot.predictors.tabletop_filters import fit_on_training
from ladybot.windows.base import Windows, WindowSpec


def filter_references(
    w: Windows, params: FilterParams, classes: tuple[str, ...], grounded: dict[str, str],
) -> dict[str, dict[str, float]]:
    """Mean pose error (m) of every filter on the named box of each class, ``{cls: {f"{name}_m"}}``.

    ``grounded[c]``: the class the language IMM is primed with when class ``c`` is named.
    """
    out: dict[str, dict[str, float]] = {}
    rows = np.arange(len(w))
    for ci, c in enumerate(classes):
        m = w.valid[:, ci]
        obs = w.observed[rows[m], w.label[m, ci]]
        out[c] = {
            f"{name}_m": float(pose_errors(filter_predict(name, obs, w.lookahead[m], params, grounded.get(c)),
                                           w.future[m, ci]).mean())
            for name in FILTERS
        }
    return out



def evaluate_filters(
    data_dir: str | Path, w: Windows, spec: WindowSpec, noise_sigma: float, classes: tuple[str, ...],
) -> dict:
    """Fit the filters on the training split and measure them on the test windows ``w`` (the
    named box, like the other references). The language IMM is primed with the class each
    row names (the evaluation set gives it; in the grasp loop it is grounded from the words).

    Returns ``{"reference": {cls: {f"{name}_m"}}, "params": {...}, "fit": {...}, "grounded": {cls: cls}}``.
    """
    params, record = fit_on_training(data_dir, spec, noise_sigma)
    grounded = {c: c for c in classes}
    return {"reference": filter_references(w, params, classes, grounded), "params": params.to_dict(),
            "fit": record, "grounded": grounded}
