"""Metrics on fixed test windows: selection success, pose error, switch rate, fold statistics.

- success: share of windows (where the named class is valid) whose top-scoring slot is the
  named one;
- pose error (eq. 8): mean over windows of the per-joint Euclidean distance between the
  predicted absolute pose (anchor of the chosen slot + predicted offset) and the true future
  pose of the named thing (metres; one joint for a box, 21 for a hand);
- switch rate: share of windows whose pick follows the words for a pair of instructions, i.e.
  each instruction's pick is its own class's slot;
- :func:`score_decision`: one instruction's row, a refusal included (grounded runs).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ladybot.language.decisions import Decision
from ladybot.predictors.network import Prediction
from ladybot.windows.base import Windows


def pose_errors(pred_abs: np.ndarray, true_abs: np.ndarray) -> np.ndarray:
    """``(B, D), (B, D)`` -> ``(B,)`` mean per-joint Euclidean distance (D = 3 * joints)."""
    b = pred_abs.shape[0]
    return np.linalg.norm((pred_abs - true_abs).reshape(b, -1, 3), axis=2).mean(axis=1)


def score(windows: Windows, cls: int, pred: Prediction) -> dict:
    """Success rate and pose error of one instruction of class ``cls``."""
    m = windows.valid[:, cls]
    w, choice, off = windows.take(m), pred.choice[m], pred.offset[m]
    pred_abs = w.anchor_for(choice) + off
    err = pose_errors(pred_abs, w.future[:, cls])
    return {"success": float(np.mean(choice == w.label[:, cls])), "pose_error_m": float(err.mean()), "n": int(m.sum())}


def switch_rate(windows: Windows, preds: dict[int, Prediction]) -> float:
    """Share of windows (valid for every class) where each class's pick is its own slot."""
    m = windows.valid.all(axis=1)
    ok = np.ones(int(m.sum()), bool)
    for cls, p in preds.items():
        ok &= p.choice[m] == windows.label[m, cls]
    return float(ok.mean())


def mean_std(values: Sequence[float]) -> tuple[float, float]:
    """Mean and sample standard deviation (0 for a single value) of per-fold or per-seed figures."""
    v = np.asarray(values, float)
    return float(v.mean()), float(v.std(ddof=1)) if v.size > 1 else 0.0


def score_decision(lr, w: Windows, ci: int | None, d: Decision) -> tuple[dict, Prediction | None]:
    """One evaluation row for an instruction naming class index ``ci`` of ``w`` (None: ``none``).

    A refused valid instruction fails every window (``success`` 0, no pose); a ``none``
    instruction succeeds exactly when refused. Returns ``(row, prediction or None)``.
    """
    n = int(len(w)) if ci is None else int(w.valid[:, ci].sum())
    if d.refused:
        return {"success": float(ci is None), "pose_error_m": None, "n": n, "refused": 1.0,
                "refusal_reason": d.reason}, None
    p = lr.predict(w, d.embedding)
    if ci is None:
        return {"success": 0.0, "pose_error_m": None, "n": n, "refused": 0.0}, p
    row = {**score(w, ci, p), "refused": 0.0}
    if d.grounded_as is not None:
        row["grounded_as"] = d.grounded_as
    return row, p
