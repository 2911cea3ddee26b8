"""LaDyNet's MLP: a network that picks the named slot and predicts its future pose.

Input features per window: the flattened relative pose window ``(N*W*D,)``, the look-ahead
time ``(1,)`` and the instruction embedding ``(E,)`` (absent for ``no-language``). Outputs:
selection logits over the ``N`` slots (boxes, or action classes for hands) and a pose offset
``(D,)`` in metres relative to the anchor of the chosen slot.

The input normaliser (mean/std of pose and look-ahead features) and the output scale are
fitted on training windows and kept as buffers, so they are saved inside the checkpoint.

Any ``nn.Module`` with the same ``forward``/``predict`` (the :class:`Predictor` protocol) can
stand in for the MLP: register it in :data:`ladybot.model.ladynet.ARCHITECTURES`.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Protocol

import torch
from torch import nn
from torch.nn import functional as F


@dataclass(frozen=True)
class ModelSpec:
    """Sizes of a predictor, stored in a run's config and checked on load."""

    pose_features: int  # N * W * D
    embed_dim: int  # 0 when no language is used
    n_select: int  # selection-head outputs (N boxes, or C action classes)
    out_dim: int  # D
    hidden: tuple[int, ...] = (256, 256)
    arch: str = "mlp"
    window: int = 1  # W: frames per slot in the pose input (for the input transform)
    frame_dim: int = 3  # D: pose components per frame
    # "integrate": turn the frame-to-frame increments into positions relative to the window's
    # last frame (a fixed, invertible linear map, applied before the normaliser); "none" feeds
    # the increments as they are (the paper's literal input).
    input_transform: str = "integrate"
    lam: float = 50.0  # loss = lam * MSE + CE

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> ModelSpec:
        d = dict(d)
        d["hidden"] = tuple(d["hidden"])
        return cls(**d)


class Predictor(Protocol):
    """What the trainer, the evaluator and the controller need from a model."""

    spec: ModelSpec

    def forward(self, batch: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, float]]: ...

    def predict(
        self, pose: torch.Tensor, lookahead_s: torch.Tensor, embedding: torch.Tensor | None
    ) -> tuple[torch.Tensor, torch.Tensor]: ...


class LaDyNetMLP(nn.Module):
    """The paper's network: ``hidden`` fully connected ReLU layers, two linear heads."""

    def __init__(self, spec: ModelSpec) -> None:
        super().__init__()
        self.spec = spec
        n_in = spec.pose_features + 1 + spec.embed_dim
        layers: list[nn.Module] = []
        width = n_in
        for h in spec.hidden:
            layers += [nn.Linear(width, h), nn.ReLU()]
            width = h
        self.trunk = nn.Sequential(*layers)
        self.select_head = nn.Linear(width, spec.n_select)
        self.pose_head = nn.Linear(width, spec.out_dim)
        # Normaliser: identity until fit_normaliser() is called on training data.
        self.register_buffer("in_mean", torch.zeros(spec.pose_features + 1))
        self.register_buffer("in_std", torch.ones(spec.pose_features + 1))
        self.register_buffer("out_scale", torch.ones(spec.out_dim))
        self.register_buffer("fitted", torch.zeros(()))

    @torch.no_grad()
    def fit_normaliser(self, pose: torch.Tensor, lookahead_s: torch.Tensor, target: torch.Tensor) -> None:
        """``pose: (B, F)``, ``lookahead_s: (B,)``, ``target: (B, D)`` from training windows."""
        feats = torch.cat([self.transform(pose), lookahead_s[:, None]], dim=1).double()
        self.in_mean.copy_(feats.mean(0).float())
        self.in_std.copy_(feats.std(0).clamp(min=1e-6).float())
        self.out_scale.copy_(target.double().std(0).clamp(min=1e-6).float())
        self.fitted.fill_(1.0)

    def transform(self, pose: torch.Tensor) -> torch.Tensor:
        """``(B, N*W*D)`` increments -> the features the trunk sees (same shape).

        With ``integrate``, feature ``i`` of a slot is ``p[k-W+i] - p[k]``: the position of
        frame ``k-W+i`` relative to the current frame, summed from the increments.
        """
        if self.spec.input_transform == "none":
            return pose
        b = pose.shape[0]
        x = pose.view(b, -1, self.spec.window, self.spec.frame_dim)  # (B, N, W, D)
        return -x.flip(2).cumsum(2).flip(2).reshape(b, -1)

    def predict(
        self, pose: torch.Tensor, lookahead_s: torch.Tensor, embedding: torch.Tensor | None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """``(B, F), (B,), (B, E)`` -> selection logits ``(B, n_select)``, offset ``(B, D)`` in m."""
        feats = torch.cat([self.transform(pose), lookahead_s[:, None]], dim=1)
        feats = (feats - self.in_mean) / self.in_std
        if self.spec.embed_dim:
            if embedding is None:
                raise ValueError("this model was trained with language: an embedding is required")
            feats = torch.cat([feats, embedding], dim=1)
        h = self.trunk(feats)
        return self.select_head(h), self.pose_head(h) * self.out_scale

    def forward(self, batch: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, float]]:
        """Loss ``lam * MSE + CE`` on a batch with keys pose, lookahead_s, embedding, label, target.

        MSE is the mean over the pose components of the un-normalised offset (metres).
        """
        logits, offset = self.predict(batch["pose"], batch["lookahead_s"], batch.get("embedding"))
        mse = F.mse_loss(offset, batch["target"])
        ce = F.cross_entropy(logits, batch["label"])
        loss = self.spec.lam * mse + ce
        acc = (logits.argmax(1) == batch["label"]).float().mean()
        info = {"loss": float(loss.detach()), "mse": float(mse.detach()), "ce": float(ce.detach()), "acc": float(acc)}
        return loss, info
