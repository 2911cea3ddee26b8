"""A run directory: resolved config, checkpoint (safetensors), optimiser state and loss log.

Layout of ``RUN/``: ``config.json`` (everything needed to rebuild the model and its inputs),
``checkpoint.json`` (the manifest of the last finished epoch, see
:mod:`ladybot.training.checkpoint`), ``weights-<epoch>.safetensors`` (weights and the fitted
input normaliser), ``optimiser-<epoch>.pt`` (optimiser state, for resuming), ``log.jsonl``
(one line per epoch). All writes are atomic; every load verifies the manifest's checksums.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import torch

from ladybot.errors import LadybotError
from ladybot.io import read_json
from ladybot.model.ladynet import ModelSpec, build_model
from ladybot.training.checkpoint import CONFIG, LOG, RUN_INDEX, check_normaliser, load_tensors, read_checkpoint

__all__ = ["CONFIG", "LOG", "RUN_INDEX", "Run", "load_run", "load_weights", "pick_device", "read_config",
           "weights_path"]
# RUN_INDEX (run.json): a task with several folds: the run-level index (data hash, windows, training config,
# trained folds).


def pick_device(name: str = "auto") -> torch.device:
    """``auto`` -> CUDA when available, else CPU; ``cuda`` without a GPU is a clear error."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name.startswith("cuda") and not torch.cuda.is_available():
        raise LadybotError("--device cuda asked for, but no CUDA device is available")
    if name != "cpu" and not name.startswith("cuda"):
        raise LadybotError(f"unknown device {name!r} (cpu, cuda or auto)")
    return torch.device(name)


def read_config(run_dir: str | Path, name: str = CONFIG) -> dict:
    """``RUN/config.json`` (or another JSON file of the run, e.g. :data:`RUN_INDEX`), validated."""
    path = Path(run_dir) / name
    if not path.is_file():
        raise LadybotError(f"{run_dir}: not a run directory (no {name}); train one with 'ladybot train'")
    return read_json(path, "run config")


def weights_path(run_dir: str | Path) -> Path:
    """The verified weights file of a run's last checkpoint."""
    ckpt = read_checkpoint(run_dir)
    if ckpt is None:
        raise LadybotError(f"{run_dir}: no checkpoint yet (interrupted before its first epoch finished?); "
                           "run the same 'ladybot train' again to train it")
    return ckpt.weights


def load_weights(run_dir: Path, model: torch.nn.Module) -> None:
    """Load the run's verified checkpoint into ``model``, refusing a file that does not fit it."""
    path = weights_path(run_dir)
    tensors = load_tensors(path)
    expected = model.state_dict()
    if set(tensors) != set(expected):
        raise LadybotError(f"{path}: checkpoint does not match the model in {CONFIG} (different tensors)")
    for k, v in tensors.items():
        if v.shape != expected[k].shape or v.dtype != expected[k].dtype:
            raise LadybotError(
                f"{path}: checkpoint tensor {k} has shape {tuple(v.shape)}, the config needs "
                f"{tuple(expected[k].shape)} (trained with another encoder or data shape?)"
            )
    check_normaliser(tensors, Path(run_dir))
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
    except (KeyError, TypeError, ValueError, AttributeError) as e:
        raise LadybotError(f"{run_dir / CONFIG}: no valid model section ({type(e).__name__}: {e})") from None
    try:
        model = build_model(spec)
    except (TypeError, ValueError, RuntimeError, OverflowError, LadybotError) as e:
        raise LadybotError(f"{run_dir / CONFIG}: model section cannot be built ({e})") from None
    load_weights(run_dir, model)
    dev = pick_device(device)
    return Run(run_dir, cfg, model.to(dev).eval(), dev)
