"""Where a (re-)run of ``train`` starts: verified state of an existing run folder, or epoch 0.

Everything is checked before anything is written: a folder of another setup, a damaged or
foreign checkpoint, an optimiser state from another model are refused with a message that
says what to do, and the folder is left as it was. A folder interrupted before its first
epoch finished (``config.json`` but no checkpoint) is repaired: nothing finished, so training
starts from scratch, fitting the normaliser.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path

import torch

from ladybot.errors import LadybotError
from ladybot.io import write_json, write_text
from ladybot.training.checkpoint import (
    CONFIG,
    LOG,
    MANIFEST,
    check_normaliser,
    load_optimiser_state,
    load_tensors,
    log_text,
    read_checkpoint,
    remove_stale,
)


def resume_point(
    run_dir: Path, config: dict, model: torch.nn.Module, optimiser: torch.optim.Optimizer,
    same_setup: Callable[[dict, dict], bool], fit_normaliser: Callable[[], None],
) -> tuple[int, list[dict]]:
    """Load the run's last checkpoint into ``model``/``optimiser`` (or fit the normaliser for a
    fresh start), write ``config.json``; returns ``(finished epochs, their log rows)``."""
    from ladybot.training.runs import read_config

    ckpt = None
    if (run_dir / CONFIG).exists():
        old = read_config(run_dir)
        if not isinstance(old.get("train"), dict) or not same_setup(old, config):
            raise LadybotError(
                f"{run_dir}: holds a run with another setup (data, variant, encoder or "
                "hyper-parameters); choose a new --out or delete it"
            )
        ckpt = read_checkpoint(run_dir, need_optimiser=True)
    elif (run_dir / MANIFEST).exists():
        raise LadybotError(f"{run_dir}: has {MANIFEST} but no {CONFIG}; restore {CONFIG} or delete the folder")
    start, rows = 0, []
    if ckpt is None:
        fit_normaliser()
    else:
        tensors = load_tensors(ckpt.weights)
        expected = model.state_dict()
        if set(tensors) != set(expected) or any(tensors[k].shape != expected[k].shape for k in expected):
            raise LadybotError(f"{ckpt.weights}: checkpoint does not fit the model of {CONFIG}")
        check_normaliser(tensors, run_dir)
        state = load_optimiser_state(ckpt.optimiser)  # type: ignore[arg-type]
        if state["epoch"] != ckpt.epoch:
            raise LadybotError(f"{ckpt.optimiser}: optimiser state of epoch {state['epoch']}, weights of "
                               f"epoch {ckpt.epoch}; delete the folder and train again")
        device = next(model.parameters()).device
        model.load_state_dict(tensors)
        model.to(device)
        try:
            optimiser.load_state_dict(state["optimiser"])
        except (ValueError, KeyError, RuntimeError, TypeError) as e:
            raise LadybotError(f"{ckpt.optimiser}: optimiser state of another model ({e}); "
                               "delete the folder and train again") from None
        start, rows = ckpt.epoch, [dict(r) for r in ckpt.log]
    write_json(run_dir / CONFIG, config)  # the grounder record (its SHA-256) is not part of the setup hash
    write_text(run_dir / LOG, log_text(rows))  # the log of exactly the finished epochs
    keep = set() if ckpt is None else {ckpt.weights.name} | ({ckpt.optimiser.name} if ckpt.optimiser else set())
    remove_stale(run_dir, keep=keep)  # epoch files and temporary files of an interrupted epoch
    return start, rows


def check_epoch(run_dir: Path, row: dict, model: torch.nn.Module, epoch: int) -> None:
    """Stop training that diverged (non-finite loss or weights), keeping the last good epoch."""
    bad = [k for k, v in row.items() if isinstance(v, float) and not math.isfinite(v)]
    if not bad:
        bad = [k for k, v in model.state_dict().items() if v.is_floating_point() and not bool(torch.isfinite(v).all())]
    if bad:
        kept = f"epoch {epoch - 1} is kept" if epoch > 1 else "no epoch is kept"
        raise LadybotError(f"{run_dir}: training diverged in epoch {epoch} (non-finite {bad[0]}); {kept}. "
                           "Lower --lr or --lam, or check the data for absurd values")
