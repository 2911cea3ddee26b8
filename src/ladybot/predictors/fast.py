"""Fast batch-1 inference of the paper's MLP (``arch = "mlp"``): numpy, with the fixed parts folded.

LaDyNet's first layer is linear in its inputs, and every map before it is linear too: the
frame-to-frame increments (``np.diff`` of the observed positions), the ``integrate`` input
transform and the normaliser. So, for observed positions ``o`` (``(N, W+1, D)``), look-ahead
``l`` (s) and instruction embedding ``e``::

    h1 = relu(A r + a l + c(e)),   c(e) = W_e e + b_1 - W_x (mean / std)

with ``r = o[:, :W] - o[:, W]`` the positions relative to each slot's current frame (the
increments annihilate a constant shift of a slot, so ``A`` needs no column for the current
frame), ``A = (W_x / std) T D`` restricted to those columns (``D``: differences, ``T``:
integrate) and ``a`` the look-ahead column over its std. ``c(e)`` is the instruction's whole
contribution: it is computed once per instruction (:meth:`FastMLP.prime`) and cached.

A step is then one subtraction into a preallocated input vector (``r`` and ``l``), two
matrix-vector products and one for both heads, in float32 (as torch computes; half the memory
of float64, which matters in the grasp loop, where the physics evicts the weights from the
cache between steps): no torch dispatch, no autograd, no allocation beyond the products.
The subtraction is done in float64 before the cast, so the absolute positions' magnitude
(~0.5 m) costs no precision. ``tests/test_export.py`` holds the tolerances against torch.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from ladybot.errors import LadybotError
from ladybot.model.ladynet import ModelSpec

DTYPE = np.float32
"""Precision of the folded weights and of the products."""


def f64(t: torch.Tensor) -> np.ndarray:
    """A tensor's values as a float64 array (exact for float32), converted by numpy, not torch."""
    return t.detach().cpu().numpy().astype(np.float64)


def fold_first_layer(
    w1: np.ndarray, mean: np.ndarray, std: np.ndarray, window: int, frame_dim: int, transform: str,
) -> tuple[np.ndarray, np.ndarray]:
    """The first layer's pose-and-look-ahead part folded onto relative positions (float64).

    ``w1 (H, P + 1)``: the columns acting on the ``P`` pose features and the look-ahead;
    ``mean, std (P + 1,)``: the normaliser. Returns ``A (H, P + 1)``, acting on
    ``[r, l]`` with ``r (P,) = (o[:, :W] - o[:, W]).ravel()`` (slot-, frame-, axis-major) and
    ``l`` in s, and the shift ``(H,)`` to add to the bias (``-(W_x / std) @ mean``).
    """
    p = w1.shape[1] - 1
    wx = w1 / std  # acting on un-normalised features
    n = p // (window * frame_dim)
    w, d = window, frame_dim
    diff = np.zeros((w, w + 1))
    diff[np.arange(w), np.arange(w)], diff[np.arange(w), np.arange(1, w + 1)] = -1.0, 1.0
    integ = -np.triu(np.ones((w, w))) if transform == "integrate" else np.eye(w)
    per_slot = integ @ diff  # (W, W+1) frames -> features, per axis; rows sum to 0
    # A o = A[:, :, :W] (o[:, :W] - o[:, W]): each slot's columns sum to 0 along the frames, so
    # only the map from the first W frames is needed; per slot and axis, features j -> frames t
    # a_rel[h, n, t, d] = sum_j wx[h, n, j, d] M[j, t] with M = per_slot[:, :W], which has at most two
    # nonzeros (+-1) per row: summed over them (the dense product's value, without a BLAS call
    # that would start threads on a shared machine)
    m = per_slot[:, :w]
    rows = wx[:, :p].reshape(-1, n, w, d).transpose(2, 0, 1, 3).reshape(w, -1)  # (W features, H*N*D)
    out = np.zeros_like(rows)  # (W frames, H*N*D)
    for j, t in zip(*np.nonzero(m), strict=True):
        out[t] += rows[j] * m[j, t]
    a_rel = out.reshape(w, -1, n, d).transpose(1, 2, 0, 3).reshape(-1, p)  # (H, P) over frames t
    return np.concatenate([a_rel, wx[:, p : p + 1]], axis=1), -(wx @ mean)


class PrimedFirstLayer:
    """The instruction's share of a folded first layer: ``c = w_emb @ embedding + c0`` (float64
    ``w_emb (H, E)``, ``c0 (H,)``, set by the subclass), computed once per instruction."""

    spec: ModelSpec
    w_emb: np.ndarray
    c0: np.ndarray
    c: np.ndarray | None
    primes: int

    def prime(self, embedding: np.ndarray | None) -> None:
        """Fold one instruction embedding ``(E,)`` into the first layer's bias (once per instruction)."""
        if self.spec.embed_dim:
            if embedding is None:
                raise LadybotError("this model was trained with language: an embedding is required")
            e = np.asarray(embedding, np.float64).reshape(-1)
            if e.size != self.spec.embed_dim:
                raise LadybotError(f"embedding has {e.size} values, the run takes {self.spec.embed_dim}")
            self.c = (self.w_emb @ e + self.c0).astype(DTYPE)
        self.primes += 1


class FastMLP(PrimedFirstLayer):
    """A trained :class:`~ladybot.model.ladynet.LaDyNetMLP` folded for batch-1 numpy inference.

    ``model``: the torch module (``arch = "mlp"``, two or more hidden layers); ``n_slots``: boxes in
    the window. Call :meth:`prime` with the instruction embedding ``(E,)`` (or ``None`` for a
    model without language), then :meth:`predict` per step. One instance holds one input buffer:
    it is not for concurrent use from several threads.
    """

    def __init__(self, model: torch.nn.Module) -> None:
        spec = model.spec
        if spec.arch != "mlp":
            raise LadybotError(f"fast inference folds the 'mlp' architecture, this run is {spec.arch!r}")
        self.spec = spec
        linears = [m for m in model.trunk if isinstance(m, torch.nn.Linear)]
        w1 = f64(linears[0].weight)  # (H, P + 1 + E)
        b1 = f64(linears[0].bias)
        p = spec.pose_features
        a_in, shift = fold_first_layer(
            w1[:, : p + 1], f64(model.in_mean), f64(model.in_std),
            spec.window, spec.frame_dim, spec.input_transform,
        )
        self.a_in = np.ascontiguousarray(a_in, DTYPE)  # (H, P + 1) on [r, l]
        self.w_emb = w1[:, p + 1 :]  # (H, E), float64: used once per instruction
        self.c0 = b1 + shift  # (H,) float64
        self.hidden = [(np.ascontiguousarray(m.weight.detach().numpy(), DTYPE),
                        np.ascontiguousarray(m.bias.detach().numpy(), DTYPE)) for m in linears[1:]]
        scale = f64(model.out_scale)
        # both heads in one product: rows 0..N-1 select, N.. the offset (scaled to metres)
        w_heads = np.concatenate([f64(model.select_head.weight),
                                  f64(model.pose_head.weight) * scale[:, None]])
        b_heads = np.concatenate([f64(model.select_head.bias),
                                  f64(model.pose_head.bias) * scale])
        self.w_heads, self.b_heads = np.ascontiguousarray(w_heads, DTYPE), b_heads.astype(DTYPE)
        self.n_slots = p // (spec.window * spec.frame_dim)
        self.frames, self.dim = spec.window + 1, spec.frame_dim
        self._x = np.zeros(p + 1, DTYPE)  # [r, l], filled in place each step
        self._r = self._x[:p].reshape(self.n_slots, spec.window, spec.frame_dim)
        self.c: np.ndarray | None = None if spec.embed_dim else self.c0.astype(DTYPE)
        self.primes = 0  # how many times an instruction was folded in

    def hidden_state(self, observed: np.ndarray, lookahead_s: float) -> np.ndarray:
        """The last hidden layer ``(H,)`` (float32) for ``observed: (N, W+1, D)`` m, ``lookahead_s`` s."""
        if self.c is None:
            raise LadybotError("call prime(embedding) before predict")
        np.subtract(observed[:, :-1], observed[:, -1:], out=self._r)  # float64 difference, then cast
        self._x[-1] = lookahead_s
        h = self.a_in @ self._x
        h += self.c
        np.maximum(h, 0.0, out=h)
        for w, b in self.hidden:
            h = w @ h
            h += b
            np.maximum(h, 0.0, out=h)
        return h

    def logits_offset(self, observed: np.ndarray, lookahead_s: float) -> tuple[np.ndarray, np.ndarray]:
        """``observed: (N, W+1, D)`` m, ``lookahead_s`` s -> selection logits ``(N,)``, offset ``(D,)`` m (float64)."""
        out = self.w_heads @ self.hidden_state(observed, lookahead_s)
        out += self.b_heads
        out = out.astype(np.float64)
        return out[: self.n_slots], out[self.n_slots :]

    def predict(self, observed: np.ndarray, lookahead_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Softmax scores ``(N,)`` and the top box's absolute position ``(D,)`` at ``k + lookahead``."""
        logits, offset = self.logits_offset(observed, lookahead_s)
        scores, choice = softmax_argmax(logits)
        return scores, observed[choice, -1] + offset


def softmax_argmax(logits: np.ndarray) -> tuple[np.ndarray, int]:
    """Softmax ``(N,)`` (float64) of a few logits and the index of the largest (the first of ties),
    on plain floats: for N = 3 numpy's per-call overhead is most of the cost."""
    values = logits.tolist()
    top = max(values)
    z = [math.exp(v - top) for v in values]
    s = sum(z)
    return np.array([v / s for v in z]), values.index(top)
