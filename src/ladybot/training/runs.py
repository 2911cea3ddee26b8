"""A run directory: resolved config, checkpoint (safetensors), optimiser state and loss log.

Layout of ``RUN/``: ``config.json`` (everything needed to rebuild the model and its inputs),
``model.safetensors`` (weights and the fitted input normaliser), ``train_state.pt`` (optimiser
state and the number of finished epochs, for resuming), ``log.jsonl`` (one line per epoch).
All writes are atomic.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file

from ladybot.errors import LadybotError
from ladybot.io import atomic_write
from ladybot.model.ladynet import ModelSpec, build_model

CONFIG, WEIGHTS, STATE, LOG = "config.json", "model.safetensors", "train_state.pt", "log.jsonl"
RUN_INDEX = "run.json"
"""A task with several folds: the run-level index (data hash, windows, training config, trained folds)."""


def pick_device(name: str = "auto") -> torch.device:
    """``auto`` -> CUDA when available, else CPU; ``cuda`` without a GPU is a clear error."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name.startswith("cuda") and not torch.cuda.is_available():
        raise LadybotError("--device cuda asked for, but no CUDA device is available")
    if name != "cpu" and not name.startswith("cuda"):
        raise LadybotError(f"unknown device {name!r} (cpu, cuda or auto)")
    return torch.device(name)


def save_checkpoint(run_dir: Path, model: torch.nn.Module, optimiser: torch.optim.Optimizer, epoch: int) -> None:
    """Weights (safetensors) and optimiser state, each written atomically."""
    tensors = {k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()}
    atomic_write(run_dir / WEIGHTS, lambda p: save_file(tensors, str(p)))
    state = {"epoch": epoch, "optimiser": optimiser.state_dict()}
    atomic_write(run_dir / STATE, lambda p: torch.save(state, p))


def read_config(run_dir: str | Path, name: str = CONFIG) -> dict:
    """``RUN/config.json`` (or another JSON file of the run, e.g. :data:`RUN_INDEX`)."""
    path = Path(run_dir) / name
    if not path.is_file():
        raise LadybotError(f"{run_dir}: not a run directory (no {name}); train one with 'ladybot train'")
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise LadybotError(f"{path}: malformed JSON ({e.msg})") from None


def load_weights(run_dir: Path, model: torch.nn.Module) -> None:
    """Load ``model.safetensors`` into ``model``, refusing a file that does not fit it."""
    path = run_dir / WEIGHTS
    if not path.is_file():
        raise LadybotError(f"{run_dir}: no checkpoint ({WEIGHTS}); is training finished or started?")
    try:
        tensors = load_file(str(path))
    except (SafetensorError, OSError, ValueError) as e:
        raise LadybotError(f"{path}: corrupt checkpoint ({e})") from None
    expected = model.state_dict()
    if set(tensors) != set(expected):
        raise LadybotError(f"{path}: checkpoint does not match the model in {CONFIG} (different tensors)")
    for k, v in tensors.items():
        if v.shape != expected[k].shape:
            raise LadybotError(
                f"{path}: checkpoint tensor {k} has shape {tuple(v.shape)}, the config needs "
                f"{tuple(expected[k].shape)} (trained with another encoder or data shape?)"
            )
    model.load_state_dict(tensors)


@dataclass
class Run:
    """A trained run loaded for inference."""

    path: Path
    config: dict
    model: torch.nn.Module
    device: torch.device

    @property
    def spec(self) -> ModelSpec:
        return self.model.spec  # type: ignore[return-value]


def load_run(run_dir: str | Path, device: str = "auto") -> Run:
    """Config and weights of a run, the model in eval mode on ``device``."""
    run_dir = Path(run_dir)
    cfg = read_config(run_dir)
    try:
        spec = ModelSpec.from_dict(cfg["model"])
    except (KeyError, TypeError) as e:
        raise LadybotError(f"{run_dir / CONFIG}: no valid model section ({e})") from None
    model = build_model(spec)
    load_weights(run_dir, model)
    if float(model.fitted) != 1.0:
        raise LadybotError(f"{run_dir}: checkpoint has no fitted input normaliser")
    dev = pick_device(device)
    return Run(run_dir, cfg, model.to(dev).eval(), dev)
