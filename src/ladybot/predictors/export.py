"""``ladybot export --run RUN --onnx FILE``: a run's network as an ONNX graph (``torch.onnx`` dynamo).

Inputs: ``pose (B, N*W*D)`` float32 frame-to-frame increments (as the run was trained on),
``lookahead_s (B,)`` float32 seconds, and ``embedding (B, E)`` float32 for a run with language.
Outputs: ``logits (B, N)`` selection logits and ``offset (B, D)`` metres from the chosen slot's
current position. ``B`` is dynamic. Needs the optional extra: ``pip install 'ladybot[onnx]'``.
"""

from __future__ import annotations

from pathlib import Path

import torch

from ladybot.errors import LadybotError
from ladybot.io import atomic_write, check_output_path
from ladybot.training.runs import load_run


class _Graph(torch.nn.Module):
    def __init__(self, model: torch.nn.Module, language: bool) -> None:
        super().__init__()
        self.model, self.language = model, language

    def forward(self, pose: torch.Tensor, lookahead_s: torch.Tensor, embedding: torch.Tensor | None = None):
        return self.model.predict(pose, lookahead_s, embedding if self.language else None)


def example_inputs(spec, batch: int = 2, seed: int = 0) -> tuple[torch.Tensor, ...]:
    """Random inputs of the run's shapes (increments of about a centimetre, unit embeddings)."""
    g = torch.Generator().manual_seed(seed)
    pose = 0.003 * torch.randn(batch, spec.pose_features, generator=g)
    look = torch.rand(batch, generator=g) * 0.625
    if not spec.embed_dim:
        return pose, look
    emb = torch.randn(batch, spec.embed_dim, generator=g)
    return pose, look, emb / emb.norm(dim=1, keepdim=True)


def export_onnx(run_dir: str | Path, out: str | Path) -> dict:
    """Write the run's network to ``out`` (ONNX, named ``*.onnx``; checked before the run is
    loaded), through a temporary file renamed onto ``out`` once written; returns the path and
    the input/output names."""
    out = check_output_path(out, "ONNX file", (".onnx",))
    try:
        import onnxscript  # noqa: F401  (the dynamo exporter needs it)
    except ImportError:
        raise LadybotError("ONNX export needs the optional extra: pip install 'ladybot[onnx]'") from None
    run = load_run(run_dir, "cpu")
    spec = run.spec
    graph = _Graph(run.model.eval(), bool(spec.embed_dim))
    args = example_inputs(spec)
    names = ["pose", "lookahead_s", "embedding"][: len(args)]
    batch = torch.export.Dim("batch", min=1)
    dynamic = {"pose": {0: batch}, "lookahead_s": {0: batch}}
    if spec.embed_dim:
        dynamic["embedding"] = {0: batch}
    with torch.no_grad():
        program = torch.onnx.export(graph, args, dynamo=True, input_names=names, output_names=["logits", "offset"],
                                    dynamic_shapes=dynamic, verbose=False)
    atomic_write(out, lambda p: program.save(str(p)), keep_suffix=True)
    return {"path": str(out), "inputs": names, "outputs": ["logits", "offset"], "arch": spec.arch}
