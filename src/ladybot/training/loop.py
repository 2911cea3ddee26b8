"""Training: one ``train(task, ...)`` for every task, and the resumable loop of one fold.

:func:`train` takes a task object (``ladybot.tasks.get_task(name)``), loads the task's data
(validated, hashed), picks the folds and trains one run per fold with :func:`train_fold`. The
loop only sees :class:`~ladybot.windows.base.Windows` and a model whose ``forward`` returns
``(loss, info)``: tasks differ only in how their windows are made, which the task object says.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import torch
from tqdm import tqdm

from ladybot import __version__
from ladybot.data.folds import Fold
from ladybot.errors import LadybotError
from ladybot.io import write_json
from ladybot.language.instructions import InstructionBags
from ladybot.lock import folder_lock
from ladybot.model.ladynet import ModelSpec, build_model
from ladybot.progress import report as report_progress
from ladybot.training.checkpoint import check_run_folder, network_setup, read_checkpoint, write_checkpoint
from ladybot.training.config import TrainConfig, check_task, setup_key
from ladybot.training.language import TextTable, sample_embeddings, text_table
from ladybot.training.resume import check_epoch, resume_point
from ladybot.training.runs import RUN_INDEX, pick_device, read_config
from ladybot.windows.base import Windows, WindowSpec

if TYPE_CHECKING:  # the protocol only types arguments: tasks sit above training
    from ladybot.tasks.base import Task


def choose_classes(windows: Windows, rng: np.random.Generator) -> np.ndarray:
    """``(B,)`` one class per window, uniform over the classes valid for it."""
    scores = rng.random(windows.valid.shape)
    scores[~windows.valid] = -1.0
    return np.argmax(scores, axis=1)


def expand_classes(windows: Windows) -> tuple[Windows, np.ndarray]:
    """Each window once per class valid for it: ``(windows', cls (B',))``.

    A table-top window holds a box of every class, so it is used with each class's
    instruction, the label following the words: the same poses with different words must
    give different picks, which is what teaches the model to read.
    """
    rows, cls = np.nonzero(windows.valid)
    return windows.take(rows), cls


def to_batch(
    windows: Windows, cls: np.ndarray, embedding: np.ndarray | None, device: torch.device
) -> dict[str, torch.Tensor]:
    """Tensors the model's ``forward`` takes, for windows naming classes ``cls``."""
    rows = np.arange(len(windows))
    batch = {
        "pose": torch.from_numpy(windows.x.reshape(len(windows), -1)).to(device),
        "lookahead_s": torch.from_numpy(windows.lookahead_s).to(device),
        "label": torch.from_numpy(windows.label[rows, cls]).to(device),
        "target": torch.from_numpy(np.ascontiguousarray(windows.target[rows, cls])).to(device),
    }
    if embedding is not None:
        batch["embedding"] = torch.from_numpy(embedding).to(device)
    return batch


def model_spec(task: Task, probe: Windows, cfg: TrainConfig, embed_dim: int) -> ModelSpec:
    """The network sizes for ``task``'s windows; the task says what the selection head scores."""
    m = cfg.model
    return ModelSpec(
        pose_features=int(np.prod(probe.x.shape[1:])),
        embed_dim=embed_dim,
        n_select=task.n_select(probe),
        out_dim=int(probe.target.shape[2]),
        hidden=tuple(m.hidden),
        arch=m.arch,
        lam=m.lam,
        window=int(probe.x.shape[2]),
        frame_dim=int(probe.x.shape[3]),
        input_transform=m.input_transform,
    )


def _epoch_data(
    make_windows: Callable[[np.random.Generator], Windows], table: TextTable, cfg: TrainConfig, epoch: int,
    device: torch.device,
) -> dict[str, torch.Tensor]:
    rng = np.random.default_rng([cfg.seed, 1, epoch])
    w = make_windows(rng)
    w, cls = expand_classes(w)
    lang = cfg.language
    mix, noise = (lang.text_mix, lang.text_noise) if lang.variant == "bag" else (0.0, 0.0)
    return to_batch(w, cls, sample_embeddings(table, cls, rng, mix, noise), device)


def _same_setup(old: dict, new: dict) -> bool:
    """Whether an existing run was made by the same setup (the epoch count may grow; the
    grounder record is checked on its own: see ``network_setup``)."""
    return json.dumps(network_setup(old), sort_keys=True) == json.dumps(network_setup(new), sort_keys=True)


def train(
    task: Task,
    data: str | Path,
    run_dir: str | Path,
    cfg: TrainConfig,
    *,
    folds: str | int | Sequence[int] = "all",
    bag_file: str | Path | None = None,
    encoder=None,
    spec: WindowSpec | None = None,
    progress: bool = True,
) -> dict:
    """Train (or resume) ``task`` on ``data``: one run per fold; returns the run index.

    folds: ``"all"`` or the folds to train (a task with one split has only ``"all"``).
    encoder: defaults to the one ``cfg.language`` names (none for ``no-language``). A task with
    several folds gets ``RUN/run.json`` listing them; each fold is an ordinary resumable run.
    """
    check_task(task)
    task = task.for_variant(cfg.variant)
    spec = spec or task.window
    if cfg.model.input_transform == "integrate" and task.model_defaults.get("input_transform") == "none":
        raise LadybotError(f"{task.name} windows are positions relative to a reference, not increments: "
                           "train with input_transform='none' (the task's default)")
    dataset = task.load(data)
    chosen = task.folds(dataset, folds)
    lang = cfg.language
    if encoder is None and lang.variant != "no-language":
        from ladybot.language.encoders import make_encoder

        encoder = make_encoder(lang.encoder, lang.encoder_path)
    bags = task.bags(bag_file)
    if tuple(bags.classes) != tuple(task.classes):
        raise LadybotError(f"{task.name} instruction classes {bags.classes} differ from {task.classes}")
    run_dir = Path(run_dir)
    index = {
        "task": task.name,
        "ladybot_version": __version__,
        "data_dir": str(data),
        "data_hash": task.data_hash(dataset),
        "classes": list(task.classes),
        "window": spec.to_dict(),
        "train": cfg.to_dict(),
        "data_summary": task.data_summary(dataset),
        "folds": [],
    }
    multi = chosen[0].name is not None
    check_run_folder(run_dir, "multi" if multi else "run")
    if not multi:
        return _train_folds(task, data, run_dir, cfg, dataset, chosen, bags, encoder, spec, index, bag_file, progress)
    with folder_lock(run_dir, "run folder"):  # the index; each fold's own folder is locked by train_fold
        return _train_folds(task, data, run_dir, cfg, dataset, chosen, bags, encoder, spec, index, bag_file, progress)


def _train_folds(task: Task, data, run_dir: Path, cfg: TrainConfig, dataset, chosen: list[Fold], bags, encoder,
                 spec: WindowSpec, index: dict, bag_file, progress: bool) -> dict:
    multi = chosen[0].name is not None
    if multi and (run_dir / RUN_INDEX).exists():
        old = read_config(run_dir, RUN_INDEX)
        same = (old.get("task") == task.name and old.get("data_hash") == index["data_hash"]
                and old.get("window") == index["window"] and setup_key(old.get("train", {})) == setup_key(index["train"]))
        if not same:
            raise LadybotError(f"{run_dir}: holds a {old.get('task')} run with other data, windows or "
                               "hyper-parameters; choose a new --out or delete it")
        index["folds"] = list(old.get("folds", []))
    for fold in chosen:
        task_config = {"name": task.name, "data_dir": str(data), "data_hash": index["data_hash"],
                       "window": index["window"], **fold.record}
        if bag_file is not None:
            task_config["bag_file"] = str(bag_file)
        task_config.update(task.prepare_run(task.fold_dir(run_dir, fold), encoder, cfg.language))

        def make_windows(rng: np.random.Generator, fold: Fold = fold) -> Windows:
            return task.train_windows(dataset, fold, rng, spec)

        if multi:
            report_progress(fold=fold.name, fold_index=chosen.index(fold) + 1, folds=len(chosen))
        train_fold(task.fold_dir(run_dir, fold), task, make_windows, bags, encoder, cfg, task_config, progress=progress)
        if multi:
            index["folds"] = sorted(set(index["folds"]) | {fold.name}, key=_fold_order)
            write_json(run_dir / RUN_INDEX, index)
    return index


def _fold_order(name: str) -> tuple:
    return (0, int(name)) if str(name).isdigit() else (1, str(name))


def train_fold(
    run_dir: str | Path,
    task: Task,
    make_windows: Callable[[np.random.Generator], Windows],
    bags: InstructionBags,
    encoder,
    cfg: TrainConfig,
    task_config: dict,
    progress: bool = True,
) -> dict:
    """Train (or resume) one run; returns the run's config dict.

    ``make_windows(rng)`` returns one epoch's training windows with fresh noise, look-ahead
    and order. ``task_config`` (data hash, window geometry, fold, ...) is stored in
    ``config.json`` and must match when resuming. Every finished epoch is checkpointed atomically.
    """
    run_dir = Path(run_dir)
    device = pick_device(cfg.runtime.device)
    if cfg.runtime.threads:
        torch.set_num_threads(cfg.runtime.threads)
    variant = cfg.language.variant
    table = text_table(variant, bags, encoder)
    probe = make_windows(np.random.default_rng([cfg.seed, 0]))
    spec = model_spec(task, probe, cfg, table.dim)
    config = {
        "ladybot_version": __version__,
        "task": task_config,
        "train": cfg.to_dict(),
        "model": spec.to_dict(),
        "encoder": None if variant == "no-language" else {"name": encoder.name, "key": encoder.key, "dim": encoder.dim},
        "classes": list(bags.classes),
        "canonical": bags.canonical,
        "texts": {c: list(t) for c, t in table.texts.items()},
    }
    torch.manual_seed(cfg.seed)
    model = build_model(spec).to(device)
    optimiser = torch.optim.Adam(model.parameters(), lr=cfg.optim.lr)

    def fit_normaliser() -> None:
        fit = to_batch(probe, choose_classes(probe, np.random.default_rng([cfg.seed, 2])), None, device)
        model.fit_normaliser(fit["pose"], fit["lookahead_s"], fit["target"])

    check_run_folder(run_dir, "run")
    with folder_lock(run_dir, "run folder"):
        start, log_lines = resume_point(run_dir, config, model, optimiser, _same_setup, fit_normaliser)
        if start < cfg.optim.epochs:
            _epochs(run_dir, model, optimiser, make_windows, table, cfg, device, start, log_lines, progress)
    return config


def _epochs(run_dir: Path, model, optimiser, make_windows, table: TextTable, cfg: TrainConfig, device: torch.device,
            start: int, log_lines: list[dict], progress_bar: bool) -> None:
    """Epochs ``start .. epochs - 1``, each checkpointed (weights, optimiser, log, manifest)."""
    variant = cfg.language.variant
    epochs, batch_size = cfg.optim.epochs, cfg.optim.batch_size
    t_start = time.perf_counter()
    bar = tqdm(range(start, epochs), desc=f"train {variant}", disable=not progress_bar, initial=start, total=epochs)
    for epoch in bar:
        t0 = time.perf_counter()
        data = _epoch_data(make_windows, table, cfg, epoch, device)
        n = data["label"].shape[0]
        order = torch.randperm(n, generator=torch.Generator().manual_seed(cfg.seed * 100_003 + epoch)).to(device)
        model.train()
        sums: dict[str, float] = {}
        steps = 0
        for i in range(0, n, batch_size):
            idx = order[i : i + batch_size]
            loss, info = model({k: v[idx] for k, v in data.items()})
            optimiser.zero_grad(set_to_none=True)
            loss.backward()
            optimiser.step()
            for k, v in info.items():
                sums[k] = sums.get(k, 0.0) + v
            steps += 1
        row = {"epoch": epoch + 1, **{k: v / steps for k, v in sums.items()}, "seconds": time.perf_counter() - t0}
        check_epoch(run_dir, row, model, epoch + 1)
        log_lines.append(row)
        write_checkpoint(run_dir, model, optimiser, epoch + 1, log_lines)
        report_progress(run=run_dir.name, epoch=epoch + 1, epochs=epochs,
                        eta_s=(time.perf_counter() - t_start) / (epoch + 1 - start) * (epochs - epoch - 1))
        bar.set_postfix(loss=f"{row['loss']:.3f}", acc=f"{row['acc']:.3f}")


def epochs_done(run_dir: Path) -> int:
    """Finished epochs of a run: those its verified checkpoint holds."""
    ckpt = read_checkpoint(run_dir)
    return 0 if ckpt is None else ckpt.epoch
