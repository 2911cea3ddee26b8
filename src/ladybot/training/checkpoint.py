"""Checksummed checkpoints: a run folder is valid or it is refused.

Each finished epoch ``e`` writes, in this order,

1. ``weights-<e>.safetensors`` (model weights and the fitted input normaliser),
2. ``optimiser-<e>.pt`` (Adam state),
3. ``log.jsonl`` (one line per finished epoch; a view of the manifest's ``log``),
4. ``checkpoint.json``, the manifest, committed last by atomic rename: the epoch, the names
   and SHA-256 of both files, the SHA-256 of ``config.json`` and of the normaliser tensors,
   and the loss log,

then deletes the files of earlier epochs. Nothing is ever overwritten in place before the
manifest moves, so an interrupt at any instant leaves the previous consistent state (the old
manifest and the files it names) or the new one. Every load verifies the checksums, the
config the weights belong to, that the normaliser is fitted and that every weight is finite.
"""

from __future__ import annotations

import json
import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file

from ladybot.errors import LadybotError
from ladybot.io import atomic_write, file_sha256, read_json, write_json, write_text

MANIFEST = "checkpoint.json"
FORMAT = "ladybot-checkpoint"
FORMAT_VERSION = 1
CONFIG, LOG, RUN_INDEX = "config.json", "log.jsonl", "run.json"
NORMALISER = ("in_mean", "in_std", "out_scale", "fitted")
_EPOCH_FILE = re.compile(r"(weights|optimiser)-(\d+)\.(safetensors|pt)")
# Files a run folder may hold before its first checkpoint (see check_run_folder).
_HOUSEKEEPING = {".lock", ".key", CONFIG, LOG, "error.txt", "progress.json",
                "grounder.safetensors"}  # the grounded variant's grounder (language.decisions.GROUNDER_FILE)

# Called with the name of each write point ("weights", "optimiser", "log", "manifest",
# "cleanup") just after it; the fault-injection tests raise there to simulate a kill.
WriteHook = Callable[[str], None]
write_hook: WriteHook | None = None


def _point(name: str) -> None:
    if write_hook is not None:
        write_hook(name)


@dataclass
class Checkpoint:
    """A verified checkpoint: ``epoch`` finished epochs; ``log`` their rows."""

    epoch: int
    weights: Path
    optimiser: Path | None
    log: list[dict]


def normaliser_sha256(tensors: dict[str, torch.Tensor]) -> str:
    """SHA-256 over the normaliser buffers (names, shapes, float32 bytes)."""
    import hashlib

    h = hashlib.sha256()
    for k in NORMALISER:
        if k in tensors:
            t = tensors[k].detach().cpu().contiguous().float()
            h.update(f"{k}|{tuple(t.shape)}|".encode())
            h.update(t.numpy().tobytes())
    return h.hexdigest()


def check_finite(tensors: dict[str, torch.Tensor], where: str) -> None:
    """Refuse NaN or infinite weights."""
    for k, v in tensors.items():
        if v.is_floating_point() and not bool(torch.isfinite(v).all()):
            raise LadybotError(f"{where}: tensor {k} holds NaN or infinite values (diverged or damaged checkpoint); "
                               "retrain, or restore the run folder from a backup")


def log_text(rows: list[dict]) -> str:
    return "".join(json.dumps(r, allow_nan=False) + "\n" for r in rows)


def network_setup(config: dict) -> dict:
    """A run config without what may change between re-runs of the same network (epochs,
    device, threads, package version) and without the grounded variant's grounder record
    (``task.grounding``: the network does not depend on the grounder, which ``config.json``
    pins by its SHA-256 and the grounder's own config)."""
    from ladybot.training.config import setup_key

    c = json.loads(json.dumps(config, default=str))
    if isinstance(c.get("train"), dict):
        c["train"] = setup_key(c["train"])
    c.pop("ladybot_version", None)
    if isinstance(c.get("task"), dict):
        c["task"].pop("grounding", None)
    for name in ("grounding_encoder", "grounding_epsilon"):  # the grounder's settings, pinned by its own record
        c.get("train", {}).get("language", {}).pop(name, None)
    return c


def setup_sha256(config: dict) -> str:
    """SHA-256 of :func:`network_setup`: the identity of the setup the weights belong to."""
    return _sha(json.dumps(network_setup(config), sort_keys=True))


def config_sha256(run_dir: Path) -> str:
    return setup_sha256(read_json(run_dir / CONFIG, "run config"))


def write_checkpoint(
    run_dir: Path, model: torch.nn.Module, optimiser: torch.optim.Optimizer, epoch: int, log: list[dict],
) -> dict:
    """Write epoch ``epoch``'s checkpoint (see the module docstring); returns the manifest."""
    run_dir = Path(run_dir)
    tensors = {k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()}
    check_finite(tensors, str(run_dir))
    weights = f"weights-{epoch:04d}.safetensors"
    optim = f"optimiser-{epoch:04d}.pt"
    atomic_write(run_dir / weights, lambda p: save_file(tensors, str(p)), sync_dir=False)  # the manifest's flush covers it
    _point("weights")
    atomic_write(run_dir / optim, lambda p: torch.save({"epoch": epoch, "optimiser": optimiser.state_dict()}, p),
                 sync_dir=False)
    _point("optimiser")
    text = log_text(log)
    write_text(run_dir / LOG, text, sync_dir=False)
    _point("log")
    manifest = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "epoch": epoch,
        "weights": {"file": weights, "sha256": file_sha256(run_dir / weights)},
        "optimiser": {"file": optim, "sha256": file_sha256(run_dir / optim)},
        "config_sha256": config_sha256(run_dir),
        "normaliser": {"fitted": float(tensors["fitted"]) == 1.0 if "fitted" in tensors else None,
                       "sha256": normaliser_sha256(tensors)},
        "log_lines": len(log),
        "log_sha256": _sha(text),
        "log": log,
    }
    write_json(run_dir / MANIFEST, manifest)
    _point("manifest")
    remove_stale(run_dir, keep={weights, optim})
    _point("cleanup")
    return manifest


def remove_stale(run_dir: Path, keep: set[str]) -> None:
    """Delete epoch files the manifest does not name, and temporary files of killed writes."""
    for p in run_dir.iterdir():
        stale = (_EPOCH_FILE.fullmatch(p.name) and p.name not in keep) or (
            p.name.startswith(".") and p.name.endswith(".tmp"))
        if stale and p.is_file():
            p.unlink(missing_ok=True)


def _sha(text: str) -> str:
    import hashlib

    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def _entry(m: dict, key: str, path: Path, required: bool = True) -> dict | None:
    e = m.get(key)
    if e is None and not required:
        return None
    if not (isinstance(e, dict) and isinstance(e.get("file"), str) and isinstance(e.get("sha256"), str)
            and "/" not in e["file"] and e["file"] not in ("", ".", "..")):
        raise LadybotError(f"{path}: no valid {key!r} entry")
    return e


def read_checkpoint(run_dir: str | Path, need_optimiser: bool = False) -> Checkpoint | None:
    """The run's verified checkpoint; ``None`` when it has none (never trained an epoch).

    Verifies the manifest's checksums of the weights (and the optimiser state when
    ``need_optimiser``) and that it belongs to this folder's ``config.json``.
    """
    run_dir = Path(run_dir)
    path = run_dir / MANIFEST
    if not path.is_file():
        return None
    m = read_json(path, "checkpoint manifest")
    if m.get("format") != FORMAT:
        raise LadybotError(f"{path}: not a ladybot checkpoint manifest (format={m.get('format')!r})")
    epoch, log = m.get("epoch"), m.get("log")
    if not (isinstance(epoch, int) and not isinstance(epoch, bool) and epoch >= 1):
        raise LadybotError(f"{path}: epoch must be a positive integer, got {epoch!r}")
    if not (isinstance(log, list) and len(log) == epoch and all(isinstance(r, dict) for r in log)
            and m.get("log_lines") == epoch and m.get("log_sha256") == _sha(log_text(log))):
        raise LadybotError(f"{path}: loss log does not match the manifest (edited or damaged)")
    if not (run_dir / CONFIG).is_file() or m.get("config_sha256") != config_sha256(run_dir):
        raise LadybotError(f"{run_dir}: {CONFIG} is not the config these weights were trained with "
                           "(edited, or files copied in from another run); restore it or train a new run")
    w = _entry(m, "weights", path)
    weights = _verified(run_dir, w, "weights")
    optim = None
    o = _entry(m, "optimiser", path, required=need_optimiser)
    if need_optimiser and o is not None:
        optim = _verified(run_dir, o, "optimiser state")
    return Checkpoint(epoch, weights, optim, log)


def _verified(run_dir: Path, entry: dict, what: str) -> Path:
    p = run_dir / entry["file"]
    if not p.is_file():
        raise LadybotError(f"{p}: {what} named by {MANIFEST} is missing; restore the run folder from a backup "
                           "or delete it and train again")
    if file_sha256(p) != entry["sha256"]:
        raise LadybotError(f"{p}: {what} fails its SHA-256 check (damaged or replaced file); restore the run "
                           "folder from a backup or delete it and train again")
    return p


def load_tensors(path: Path) -> dict[str, torch.Tensor]:
    """A safetensors file's tensors, refused when unreadable or not finite."""
    try:
        tensors = load_file(str(path))
    except (SafetensorError, OSError, ValueError) as e:
        raise LadybotError(f"{path}: corrupt checkpoint ({e})") from None
    check_finite(tensors, str(path))
    return tensors


def load_optimiser_state(path: Path) -> dict:
    """``{"epoch": int, "optimiser": dict}`` from an optimiser file, validated."""
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # torch raises several types for a damaged or foreign pickle
        raise LadybotError(f"{path}: unreadable training state ({type(e).__name__})") from None
    if not (isinstance(state, dict) and isinstance(state.get("optimiser"), dict)
            and isinstance(state.get("epoch"), int) and state["epoch"] >= 0):
        raise LadybotError(f"{path}: not a ladybot training state (needs an epoch and an optimiser)")
    return state


def check_normaliser(tensors: dict[str, torch.Tensor], run_dir: Path) -> None:
    """Refuse weights whose normaliser was never fitted or differs from the manifest's hash."""
    fitted = tensors.get("fitted")
    if fitted is None or float(fitted) != 1.0:
        raise LadybotError(f"{run_dir}: checkpoint has no fitted input normaliser; delete the folder and train again")
    path = run_dir / MANIFEST
    if path.is_file():
        want = (read_json(path, "checkpoint manifest").get("normaliser") or {}).get("sha256")
        if want != normaliser_sha256(tensors):
            raise LadybotError(f"{path}: normaliser does not match the manifest")


def check_run_folder(run_dir: Path, kind: str) -> None:
    """Refuse to train into a folder holding something else: ``kind`` is ``run`` (one model's
    folder: a single-split run or one fold), ``multi`` (the folder of a task's folds, with
    its ``run.json`` index) or ``any`` (either: only a file or another program's folder is refused)."""
    if not run_dir.exists():
        return
    if not run_dir.is_dir():
        raise LadybotError(f"{run_dir}: is a file, not a run folder; choose another --out")
    names = {p.name for p in run_dir.iterdir()}
    if kind == "multi" and CONFIG in names:
        raise LadybotError(f"{run_dir}: holds a single-split (table-top) run; choose another --out for a run with folds")
    if kind == "run" and RUN_INDEX in names:
        raise LadybotError(f"{run_dir}: holds a run with folds (hand run); choose another --out for a table-top run")
    multi = {n for n in names if n in _HOUSEKEEPING or n == RUN_INDEX or n.startswith("fold-")
             or n in ("eval.json", "report.md")}
    single = {n for n in names if n in _HOUSEKEEPING or n == MANIFEST
              or _EPOCH_FILE.fullmatch(n) or (n.startswith(".") and n.endswith(".tmp"))
              or n in ("eval.json", "report.md", "manifest.json")}
    known = {"multi": multi, "run": single}.get(kind, multi | single)
    other = sorted(names - known)
    if other and not (names & {CONFIG, RUN_INDEX}):
        raise LadybotError(f"{run_dir}: exists and holds files that are not a ladybot run ({', '.join(other[:3])}); "
                           "choose another --out")
