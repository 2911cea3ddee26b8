"""Fast batch-1 inference of the paper's MLP (``arch = "mlp"``): numpy, with the fixed parts folded.

LaDyNet's first layer is linear in its inputs, and every map before it is linear too: the
frame-to-frame increments (``np.diff`` of the observed positions), the ``integrate`` input
transform and the normaliser. So, for observed positions ``o`` (flattened ``(N*(W+1)*3,)``),
look-ahead ``l`` (s) and instruction embedding ``e``::

    h1 = relu(A o + a l + c(e)),   c(e) = W_e e + b_1 - W_x (mean / std)

with ``A = (W_x / std) T D`` (``D``: differences, ``T``: integrate) and ``a`` the look-ahead
column over its std. ``c(e)`` is the instruction's whole contribution: it is computed once per
instruction (:meth:`FastMLP.prime`) and cached. A step is then two matrix-vector products and
the heads, in float64 numpy (:meth:`FastMLP.predict`): no torch dispatch, no autograd.
"""

from __future__ import annotations

import numpy as np
import torch

from ladybot.errors import LadybotError


class FastMLP:
    """A trained :class:`~ladybot.model.ladynet.LaDyNetMLP` folded for batch-1 numpy inference.

    ``model``: the torch module (``arch = "mlp"``, two or more hidden layers); ``n_slots``: boxes in
    the window. Call :meth:`prime` with the instruction embedding ``(E,)`` (or ``None`` for a
    model without language), then :meth:`predict` per step.
    """

    def __init__(self, model: torch.nn.Module) -> None:
        spec = model.spec
        if spec.arch != "mlp":
            raise LadybotError(f"fast inference folds the 'mlp' architecture, this run is {spec.arch!r}")
        self.spec = spec
        linears = [m for m in model.trunk if isinstance(m, torch.nn.Linear)]
        w1 = linears[0].weight.detach().double().numpy()  # (H, P + 1 + E)
        b1 = linears[0].bias.detach().double().numpy()
        p = spec.pose_features
        mean = model.in_mean.detach().double().numpy()
        std = model.in_std.detach().double().numpy()
        wx = w1[:, : p + 1] / std  # (H, P + 1) acting on un-normalised features
        self.w_emb = w1[:, p + 1 :]  # (H, E)
        self.c0 = b1 - wx @ mean  # (H,)
        n = p // (spec.window * spec.frame_dim)
        # features = T D o: D takes differences along frames, T integrates (or is the identity)
        w, d = spec.window, spec.frame_dim
        diff = np.zeros((w, w + 1))
        diff[np.arange(w), np.arange(w)], diff[np.arange(w), np.arange(1, w + 1)] = -1.0, 1.0
        integ = -np.triu(np.ones((w, w))) if spec.input_transform == "integrate" else np.eye(w)
        per_slot = integ @ diff  # (W, W+1) frames -> features, per axis
        a_slot = np.kron(per_slot, np.eye(d))  # (W*D, (W+1)*D)
        big = np.kron(np.eye(n), a_slot)  # (P, N*(W+1)*D)
        self.a_obs = wx[:, :p] @ big  # (H, N*(W+1)*D)
        self.a_look = wx[:, p]  # (H,)
        self.hidden = [(m.weight.detach().double().numpy(), m.bias.detach().double().numpy()) for m in linears[1:]]
        self.w_sel = model.select_head.weight.detach().double().numpy()
        self.b_sel = model.select_head.bias.detach().double().numpy()
        scale = model.out_scale.detach().double().numpy()
        self.w_pose = model.pose_head.weight.detach().double().numpy() * scale[:, None]
        self.b_pose = model.pose_head.bias.detach().double().numpy() * scale
        self.n_slots, self.frames, self.dim = n, w + 1, d
        self.c: np.ndarray | None = None if spec.embed_dim else self.c0
        self.primes = 0  # how many times an instruction was folded in

    def prime(self, embedding: np.ndarray | None) -> None:
        """Fold one instruction embedding ``(E,)`` into the first layer's bias (once per instruction)."""
        if self.spec.embed_dim:
            if embedding is None:
                raise LadybotError("this model was trained with language: an embedding is required")
            e = np.asarray(embedding, np.float64).reshape(-1)
            if e.size != self.spec.embed_dim:
                raise LadybotError(f"embedding has {e.size} values, the run takes {self.spec.embed_dim}")
            self.c = self.w_emb @ e + self.c0
        self.primes += 1

    def logits_offset(self, observed: np.ndarray, lookahead_s: float) -> tuple[np.ndarray, np.ndarray]:
        """``observed: (N, W+1, D)`` m, ``lookahead_s`` s -> selection logits ``(N,)``, offset ``(D,)`` m."""
        if self.c is None:
            raise LadybotError("call prime(embedding) before predict")
        h = self.a_obs @ observed.reshape(-1) + self.a_look * lookahead_s + self.c
        np.maximum(h, 0.0, out=h)
        for w, b in self.hidden:
            h = w @ h + b
            np.maximum(h, 0.0, out=h)
        return self.w_sel @ h + self.b_sel, self.w_pose @ h + self.b_pose

    def predict(self, observed: np.ndarray, lookahead_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Softmax scores ``(N,)`` and the top box's absolute position ``(D,)`` at ``k + lookahead``."""
        logits, offset = self.logits_offset(observed, lookahead_s)
        z = np.exp(logits - logits.max())
        scores = z / z.sum()
        choice = int(np.argmax(scores))
        return scores, observed[choice, -1] + offset
