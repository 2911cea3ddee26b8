"""Training: profiles, variants, the language table and the (resumable) training loop.

The loop only sees :class:`~ladybot.windows.Windows` and a model whose ``forward`` returns
``(loss, info)``; tasks differ only in how their windows are made.

Variants: ``bag`` (per data point an instruction of the named class drawn from the training
bag), ``no-bag`` (canonical instruction only: the paper's baseline), ``no-language`` (poses and
look-ahead only); table-top only: ``grounded`` (the three boxes, each named by its class's
canonical instruction; a text-side grounder, :mod:`ladybot.language.grounding`, maps any
instruction to one of them or refuses it, see :mod:`ladybot.tasks.grounded`).

Only the bag variant is augmented (``text_mix``, ``text_noise``); the other variants' run
configs do not record those fields.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from ladybot import __version__
from ladybot.errors import LadybotError
from ladybot.io import write_json, write_text
from ladybot.language.instructions import InstructionBags
from ladybot.model.ladynet import ModelSpec, build_model
from ladybot.training.runs import CONFIG, LOG, STATE, load_weights, pick_device, read_config, save_checkpoint
from ladybot.windows.base import Windows

VARIANTS = ("bag", "no-bag", "no-language")
"""The paper's variants, trained by both tasks."""
TASK_VARIANTS = {"tabletop": (*VARIANTS, "grounded"), "hands": VARIANTS}
AUGMENTATION = ("text_mix", "text_noise")
"""TrainConfig fields used by the bag variant only."""


@dataclass(frozen=True)
class TrainConfig:
    """Training hyper-parameters; defaults are the paper's table-top profile."""

    variant: str = "bag"
    profile: str = "paper"
    encoder: str = "minilm"
    encoder_path: str | None = None
    epochs: int = 200
    batch_size: int = 512
    lr: float = 1e-4
    lam: float = 50.0
    hidden: tuple[int, ...] = (256, 256)
    seed: int = 0
    device: str = "auto"
    threads: int = 0  # torch CPU threads; 0 keeps torch's default
    input_transform: str = "integrate"  # or "none": see ladybot.model.ModelSpec
    # Language augmentation for the bag variant (not in the paper; see README): with
    # probability text_mix a data point's embedding is a random convex mix (Dirichlet(1)) of its
    # class's bag embeddings instead of one of them; then N(0, text_noise) per dimension is
    # added and the vector re-normalised. It widens each class's region in embedding space so
    # that unseen paraphrases land inside it.
    text_mix: float = 0.5
    text_noise: float = 0.05


PROFILES: dict[str, dict[str, dict]] = {
    "tabletop": {
        "paper": {},
        "quick": {"epochs": 15, "lr": 1e-3},
    },
    "hands": {
        "paper": {"lam": 20.0, "lr": 1e-5, "epochs": 100},
        "quick": {"lam": 20.0, "lr": 1e-3, "epochs": 15},
    },
}


def resolve_config(task: str, profile: str = "paper", **overrides) -> TrainConfig:
    """The profile's values with ``overrides`` (``None`` values are ignored) on top."""
    if task not in PROFILES:
        raise LadybotError(f"unknown task {task!r}")
    if profile not in PROFILES[task]:
        raise LadybotError(f"unknown profile {profile!r} (choose from {', '.join(PROFILES[task])})")
    known = {f.name for f in fields(TrainConfig)}
    bad = set(overrides) - known
    if bad:
        raise LadybotError(f"unknown training option(s): {', '.join(sorted(bad))}")
    values = {**PROFILES[task][profile], **{k: v for k, v in overrides.items() if v is not None}}
    cfg = replace(TrainConfig(), profile=profile, **values)
    if cfg.variant not in TASK_VARIANTS[task]:
        raise LadybotError(f"unknown variant {cfg.variant!r} for {task} (choose from {', '.join(TASK_VARIANTS[task])})")
    used = [k for k in AUGMENTATION if overrides.get(k) is not None]
    if used and cfg.variant != "bag":
        raise LadybotError(f"{', '.join(used)} apply to the bag variant only (the {cfg.variant} variant is not augmented)")
    if cfg.epochs < 1 or cfg.batch_size < 1 or cfg.lr <= 0:
        raise LadybotError("epochs, batch size and learning rate must be positive")
    return cfg


@dataclass
class TextTable:
    """The training texts of a variant and their embeddings.

    ``texts[c]`` are class ``c``'s training instructions (canonical first); ``embeddings[c]``
    is ``(len(texts[c]), E)``. Empty for ``no-language``.
    """

    classes: tuple[str, ...]
    texts: dict[str, tuple[str, ...]]
    embeddings: dict[str, np.ndarray]

    @property
    def dim(self) -> int:
        return 0 if not self.embeddings else next(iter(self.embeddings.values())).shape[1]


def text_table(variant: str, bags: InstructionBags, encoder) -> TextTable:
    """Which instructions a variant trains on, embedded by ``encoder``."""
    if variant == "no-language":
        return TextTable(bags.classes, {c: () for c in bags.classes}, {})
    texts = {c: (bags.train[c] if variant == "bag" else (bags.canonical[c],)) for c in bags.classes}
    return TextTable(bags.classes, texts, {c: encoder.encode(list(t)) for c, t in texts.items()})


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


def sample_embeddings(
    table: TextTable, cls: np.ndarray, rng: np.random.Generator, mix: float, noise: float
) -> np.ndarray | None:
    """``(B, E)`` training embeddings for windows naming classes ``cls: (B,)``."""
    if not table.embeddings:
        return None
    out = np.empty((cls.size, table.dim), np.float32)
    for ci, c in enumerate(table.classes):
        rows = np.flatnonzero(cls == ci)
        emb = table.embeddings[c]  # (K, E)
        weights = np.zeros((rows.size, emb.shape[0]))
        weights[np.arange(rows.size), rng.integers(0, emb.shape[0], rows.size)] = 1.0
        if mix > 0 and emb.shape[0] > 1:
            mixed = rng.random(rows.size) < mix
            g = rng.gamma(1.0, size=(int(mixed.sum()), emb.shape[0]))
            weights[mixed] = g / g.sum(axis=1, keepdims=True)
        out[rows] = (weights @ emb).astype(np.float32)
    if noise > 0:
        out += noise * rng.standard_normal(out.shape).astype(np.float32)
    if mix > 0 or noise > 0:
        out /= np.maximum(np.linalg.norm(out, axis=1, keepdims=True), 1e-12)
    return out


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


def _epoch_data(
    make_windows: Callable[[np.random.Generator], Windows], table: TextTable, cfg: TrainConfig, epoch: int,
    device: torch.device,
) -> dict[str, torch.Tensor]:
    rng = np.random.default_rng([cfg.seed, 1, epoch])
    w = make_windows(rng)
    w, cls = expand_classes(w)
    mix, noise = (cfg.text_mix, cfg.text_noise) if cfg.variant == "bag" else (0.0, 0.0)
    return to_batch(w, cls, sample_embeddings(table, cls, rng, mix, noise), device)


def train_record(cfg: TrainConfig) -> dict:
    """The config as recorded in ``config.json``: augmentation fields only where they were used."""
    d = asdict(cfg)
    if cfg.variant != "bag":
        for k in AUGMENTATION:
            d.pop(k)
    return d


def _same_setup(old: dict, new: dict) -> bool:
    """Whether an existing run was made by the same setup (the epoch count may grow)."""
    a, b = dict(old), dict(new)
    for d in (a, b):
        d["train"] = {k: v for k, v in d["train"].items() if k not in ("epochs", "device", "threads")}
        d.pop("ladybot_version", None)
    return json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)


def train(
    run_dir: str | Path,
    make_windows: Callable[[np.random.Generator], Windows],
    bags: InstructionBags,
    encoder,
    cfg: TrainConfig,
    task_config: dict,
    progress: bool = True,
) -> dict:
    """Train (or resume) a run; returns the run's config dict.

    ``make_windows(rng)`` returns one epoch's training windows with fresh noise, look-ahead
    and order. ``task_config`` (data hash, window geometry, ...) is stored in ``config.json``
    and must match when resuming. Every finished epoch is checkpointed atomically.
    """
    run_dir = Path(run_dir)
    device = pick_device(cfg.device)
    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    table = text_table(cfg.variant, bags, encoder)
    probe = make_windows(np.random.default_rng([cfg.seed, 0]))
    spec = ModelSpec(
        pose_features=int(np.prod(probe.x.shape[1:])),
        embed_dim=table.dim,
        n_select=int(probe.x.shape[1]) if probe.anchor.shape[1] > 1 else probe.n_classes,
        out_dim=int(probe.target.shape[2]),
        hidden=tuple(cfg.hidden),
        lam=cfg.lam,
        window=int(probe.x.shape[2]),
        frame_dim=int(probe.x.shape[3]),
        input_transform=cfg.input_transform,
    )
    config = {
        "ladybot_version": __version__,
        "task": task_config,
        "train": train_record(cfg),
        "model": spec.to_dict(),
        "encoder": None if cfg.variant == "no-language" else {"name": encoder.name, "key": encoder.key, "dim": encoder.dim},
        "classes": list(bags.classes),
        "canonical": bags.canonical,
        "texts": {c: list(t) for c, t in table.texts.items()},
    }
    torch.manual_seed(cfg.seed)
    model = build_model(spec).to(device)
    optimiser = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    start = 0
    if (run_dir / CONFIG).exists():
        old = read_config(run_dir)
        if not _same_setup(old, config):
            raise LadybotError(
                f"{run_dir}: holds a run with another setup (data, variant, encoder or "
                "hyper-parameters); choose a new --out or delete it"
            )
        if (run_dir / STATE).exists():
            try:
                state = torch.load(run_dir / STATE, map_location=device, weights_only=True)
            except Exception as e:  # torch raises several types for a damaged pickle
                raise LadybotError(f"{run_dir / STATE}: unreadable training state ({e})") from None
            load_weights(run_dir, model)
            model.to(device)
            optimiser.load_state_dict(state["optimiser"])
            start = int(state["epoch"])
    else:
        fit = to_batch(probe, choose_classes(probe, np.random.default_rng([cfg.seed, 2])), None, device)
        model.fit_normaliser(fit["pose"], fit["lookahead_s"], fit["target"])
    run_dir.mkdir(parents=True, exist_ok=True)
    write_json(run_dir / CONFIG, config)
    log_lines = _read_log(run_dir)[:start]
    write_text(run_dir / LOG, "".join(json.dumps(r) + "\n" for r in log_lines))
    if start >= cfg.epochs:
        return config
    bar = tqdm(range(start, cfg.epochs), desc=f"train {cfg.variant}", disable=not progress,
               initial=start, total=cfg.epochs)
    for epoch in bar:
        t0 = time.perf_counter()
        data = _epoch_data(make_windows, table, cfg, epoch, device)
        n = data["label"].shape[0]
        order = torch.randperm(n, generator=torch.Generator().manual_seed(cfg.seed * 100_003 + epoch)).to(device)
        model.train()
        sums: dict[str, float] = {}
        steps = 0
        for i in range(0, n, cfg.batch_size):
            idx = order[i : i + cfg.batch_size]
            loss, info = model({k: v[idx] for k, v in data.items()})
            optimiser.zero_grad(set_to_none=True)
            loss.backward()
            optimiser.step()
            for k, v in info.items():
                sums[k] = sums.get(k, 0.0) + v
            steps += 1
        row = {"epoch": epoch + 1, **{k: v / steps for k, v in sums.items()}, "seconds": time.perf_counter() - t0}
        log_lines.append(row)
        save_checkpoint(run_dir, model, optimiser, epoch + 1)
        with open(run_dir / LOG, "a", encoding="utf-8") as f:
            f.write(json.dumps(row) + "\n")
        bar.set_postfix(loss=f"{row['loss']:.3f}", acc=f"{row['acc']:.3f}")
    return config


def _read_log(run_dir: Path) -> list[dict]:
    path = run_dir / LOG
    if not path.exists():
        return []
    rows = []
    for line in path.read_text().splitlines():
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError:
            break  # a line cut by an interruption: everything after it is redone
    return rows
