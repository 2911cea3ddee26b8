"""Metrics on fixed test windows: selection success, pose error, switch rate, references.

- success: share of windows (where the named class is valid) whose top-scoring slot is the
  named one;
- pose error (eq. 8): mean over windows of the per-joint Euclidean distance between the
  predicted absolute pose (anchor of the chosen slot + predicted offset) and the true future
  pose of the named thing (metres; one joint for a box, 21 for a hand);
- switch rate: share of windows whose pick follows the words for a pair of instructions, i.e.
  each instruction's pick is its own class's slot;
- references (table-top): constant-velocity least squares, and a fit of the true motion model.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from ladybot.errors import LadybotError
from ladybot.windows.base import Windows


@dataclass
class Prediction:
    """Model outputs on a batch of windows for one instruction."""

    probs: np.ndarray  # (B, S) selection probabilities
    choice: np.ndarray  # (B,) chosen slot
    offset: np.ndarray  # (B, D) predicted offset (m)


@torch.no_grad()
def predict(
    model: torch.nn.Module, windows: Windows, embedding: np.ndarray | None, device: torch.device,
    batch_size: int = 8192,
) -> Prediction:
    """Run ``model`` on all windows with one instruction embedding ``(E,)`` (or none)."""
    model.eval()
    probs, offs = [], []
    flat = windows.x.reshape(len(windows), -1)
    for i in range(0, len(windows), batch_size):
        pose = torch.from_numpy(flat[i : i + batch_size]).to(device)
        look = torch.from_numpy(windows.lookahead_s[i : i + batch_size]).to(device)
        emb = None
        if embedding is not None:
            emb = torch.from_numpy(np.asarray(embedding, np.float32)).to(device).expand(pose.shape[0], -1)
        logits, off = model.predict(pose, look, emb)
        probs.append(torch.softmax(logits, 1).cpu().numpy())
        offs.append(off.cpu().numpy())
    p = np.concatenate(probs)
    off = np.concatenate(offs).astype(np.float64)
    check_finite_output(p, off)
    return Prediction(p, p.argmax(1), off)


def check_finite_output(probs: np.ndarray, offset: np.ndarray) -> None:
    """Refuse NaN or infinite model outputs: they must never reach JSON, a table or the arm."""
    if not (np.all(np.isfinite(probs)) and np.all(np.isfinite(offset))):
        raise LadybotError("the model gave NaN or infinite outputs for these inputs (damaged weights or "
                           "inputs far outside the training data); nothing was written")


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


def constant_velocity(observed: np.ndarray, lookahead: np.ndarray) -> np.ndarray:
    """Least-squares line through each window, extrapolated ``lookahead`` frames past its end.

    ``observed: (B, F, 3)`` positions at frames ``-F+1..0``; ``lookahead: (B,)`` frames.
    Returns ``(B, 3)``.
    """
    f = observed.shape[1]
    t = np.arange(-f + 1, 1, dtype=float)
    tc = t - t.mean()
    mean = observed.mean(axis=1)  # (B, 3)
    slope = np.einsum("f,bfd->bd", tc, observed) / (tc @ tc)
    return mean + slope * (lookahead[:, None] - t.mean())


def circle_fit(
    observed: np.ndarray, lookahead: np.ndarray, fps: float, omega_range: tuple[float, float] = (10.0, 11.0),
    n_omega: int = 41,
) -> np.ndarray:
    """Fit uniform circular motion to each window and extrapolate (``decisions.md``).

    For each signed angular speed on a grid over ``±omega_range`` the model
    ``x = cx + a cos(wt) - b sin(wt)``, ``y = cy + b cos(wt) + a sin(wt)`` is linear in
    ``(cx, cy, a, b)``: solve it by least squares, keep the speed with the smallest residual.
    ``observed: (B, F, 3)``, ``lookahead: (B,)`` frames -> ``(B, 3)``.
    """
    b, f, _ = observed.shape
    t = np.arange(-f + 1, 1, dtype=float) / fps
    xy = observed[:, :, :2].reshape(b, 2 * f)  # x0, y0, x1, y1 ...
    omegas = np.concatenate([np.linspace(*omega_range, n_omega), -np.linspace(*omega_range, n_omega)])
    best_res = np.full(b, np.inf)
    best = np.zeros((b, 2))
    t_future = lookahead / fps
    for w in omegas:
        c, s = np.cos(w * t), np.sin(w * t)
        a = np.zeros((2 * f, 4))
        a[0::2] = np.c_[np.ones(f), np.zeros(f), c, -s]
        a[1::2] = np.c_[np.zeros(f), np.ones(f), s, c]
        pinv = np.linalg.pinv(a)  # (4, 2F)
        params = xy @ pinv.T  # (B, 4)
        res = ((xy - params @ a.T) ** 2).sum(axis=1)
        better = res < best_res
        if np.any(better):
            cf, sf = np.cos(w * t_future[better]), np.sin(w * t_future[better])
            p = params[better]
            best[better] = np.c_[p[:, 0] + p[:, 2] * cf - p[:, 3] * sf, p[:, 1] + p[:, 3] * cf + p[:, 2] * sf]
            best_res[better] = res[better]
    z = observed[:, :, 2].mean(axis=1)
    return np.c_[best, z]
