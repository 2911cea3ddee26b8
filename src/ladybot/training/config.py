"""Training configs, split by concern, and the profile presets every task fills in.

A :class:`TrainConfig` is four small frozen dataclasses: :class:`ModelConfig` (the network),
:class:`OptimConfig` (the optimiser and its schedule), :class:`LanguageConfig` (which words the
model sees and how they are augmented), :class:`RuntimeConfig` (seed, device, threads: how it
runs, never what it learns, apart from the seed). Each field name is unique across the four,
so a CLI flag ``--batch-size`` maps to exactly one field (``optim.batch_size``) and
:func:`resolve_config` takes flat overrides. A task object (``ladybot.tasks.get_task(name)``)
supplies its profiles (``paper``, ``quick``) and its model defaults (input transform, loss weight).

Variants: ``bag`` (per data point an instruction of the named class drawn from the training
bag), ``no-bag`` (canonical instruction only: the paper's baseline), ``no-language`` (poses and
look-ahead only); table-top only: ``grounded`` (three boxes, each named by its canonical
instruction; a text-side grounder maps any instruction to one of them or refuses it, see
:mod:`ladybot.language.decisions`). Only ``bag`` is augmented: the other variants' configs do not
carry ``text_mix`` / ``text_noise`` (:meth:`TrainConfig.to_dict`).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields
from typing import TYPE_CHECKING, Any

import numpy as np

from ladybot.errors import LadybotError

if TYPE_CHECKING:  # the protocol only types arguments: tasks sit above training
    from ladybot.tasks.base import Task

VARIANTS = ("bag", "no-bag", "no-language")
"""The paper's variants, which every task trains (a task may add its own: ``Task.variants``)."""
ALL_VARIANTS = (*VARIANTS, "grounded")
AUGMENTATION = ("text_mix", "text_noise")
"""LanguageConfig fields that only the bag variant uses."""


@dataclass(frozen=True)
class ModelConfig:
    """The network: architecture name (``model.ARCHITECTURES``), trunk widths, input transform,
    loss weight ``lam`` (loss = lam * MSE + CE)."""

    arch: str = "mlp"
    hidden: tuple[int, ...] = (256, 256)
    # "integrate": increments -> positions relative to the window's last frame before the
    # normaliser (see ladybot.model.ladynet.ModelSpec); "none": the input as it is.
    input_transform: str = "integrate"
    lam: float = 50.0


@dataclass(frozen=True)
class OptimConfig:
    """Adam with a constant learning rate; ``epochs`` full passes over fresh training windows."""

    epochs: int = 200
    batch_size: int = 512
    lr: float = 1e-4


@dataclass(frozen=True)
class LanguageConfig:
    """Which instructions the model trains on, and the encoder that embeds them.

    text_mix / text_noise: language augmentation of the bag variant (not in the paper; see
    README): with probability ``text_mix`` a data point's embedding is a random convex mix
    (Dirichlet(1)) of its class's bag embeddings instead of one of them; then N(0, text_noise)
    per dimension is added and the vector re-normalised.
    """

    variant: str = "bag"
    encoder: str = "minilm"
    encoder_path: str | None = None
    text_mix: float = 0.5
    text_noise: float = 0.05
    grounding_encoder: str = "minilm"
    """The grounded variant's grounder's token encoder (chosen on val, ``docs/instructions.md``);
    the network keeps ``encoder``'s canonical embeddings. Recorded for the grounded variant only."""
    grounding_epsilon: float = 0.02
    """The grounder's miscoverage: the calibrated set holds the meant box with probability at
    least ``1 - grounding_epsilon``. Recorded for the grounded variant only."""


@dataclass(frozen=True)
class RuntimeConfig:
    """How a run executes: the seed (data draws, initialisation, batch order), the device and
    the torch CPU threads (0 keeps torch's default)."""

    seed: int = 0
    device: str = "auto"
    threads: int = 0


@dataclass(frozen=True)
class TrainConfig:
    """Everything a training run needs; the defaults are the paper's table-top profile."""

    profile: str = "paper"
    model: ModelConfig = field(default_factory=ModelConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    language: LanguageConfig = field(default_factory=LanguageConfig)
    runtime: RuntimeConfig = field(default_factory=RuntimeConfig)

    @property
    def variant(self) -> str:
        return self.language.variant

    @property
    def epochs(self) -> int:
        return self.optim.epochs

    @property
    def seed(self) -> int:
        return self.runtime.seed

    def to_dict(self) -> dict:
        """The config as a run records it: augmentation values only where they were used."""
        d = asdict(self)
        if self.language.variant != "bag":
            for k in AUGMENTATION:
                d["language"].pop(k)
        if self.language.variant != "grounded":
            d["language"].pop("grounding_encoder")
            d["language"].pop("grounding_epsilon")
        return d

    @classmethod
    def from_dict(cls, d: dict) -> TrainConfig:
        m = dict(d["model"])
        m["hidden"] = tuple(m["hidden"])
        return cls(d["profile"], ModelConfig(**m), OptimConfig(**d["optim"]), LanguageConfig(**d["language"]),
                   RuntimeConfig(**d["runtime"]))


SECTIONS: dict[str, type] = {"model": ModelConfig, "optim": OptimConfig, "language": LanguageConfig,
                             "runtime": RuntimeConfig}
FLAT_FIELDS: dict[str, str] = {f.name: sec for sec, cls in SECTIONS.items() for f in fields(cls)}
"""Flat option name -> the section that holds it (every CLI training flag is one of these)."""

RUN_ONLY = ("optim.epochs", "runtime.device", "runtime.threads")
"""Settings a resumed run may change: more epochs, another device, other threads."""


def build_config(profile: str, values: dict[str, Any]) -> TrainConfig:
    """A :class:`TrainConfig` from flat ``values`` (unknown names are a clear error)."""
    bad = set(values) - set(FLAT_FIELDS)
    if bad:
        raise LadybotError(f"unknown training option(s): {', '.join(sorted(bad))}")
    parts = {sec: {k: v for k, v in values.items() if FLAT_FIELDS[k] == sec} for sec in SECTIONS}
    if "hidden" in parts["model"]:
        parts["model"]["hidden"] = tuple(parts["model"]["hidden"])
    cfg = TrainConfig(profile, **{sec: cls(**parts[sec]) for sec, cls in SECTIONS.items()})
    _check(cfg)
    return cfg


def check_task(task: Task) -> None:
    """Refuse a task name where a task object is needed (training sits below the task registry)."""
    if isinstance(task, str):
        raise LadybotError(f"pass the task object, not its name: ladybot.tasks.get_task({task!r})")


def resolve_config(task: Task, profile: str = "paper", **overrides) -> TrainConfig:
    """Task ``task``'s model defaults, then its ``profile``, then ``overrides`` (``None`` ignored)."""
    check_task(task)
    t = task
    if profile not in t.profiles:
        raise LadybotError(f"unknown profile {profile!r} (choose from {', '.join(t.profiles)})")
    values = {**t.model_defaults, **t.profiles[profile], **{k: v for k, v in overrides.items() if v is not None}}
    cfg = build_config(profile, values)
    variants = getattr(t, "variants", VARIANTS)
    if cfg.variant not in variants:
        raise LadybotError(f"unknown variant {cfg.variant!r} for {t.name} (choose from {', '.join(variants)})")
    used = [k for k in AUGMENTATION if overrides.get(k) is not None]
    if used and cfg.variant != "bag":
        raise LadybotError(f"{', '.join(used)} apply to the bag variant only (the {cfg.variant} variant is not augmented)")
    return cfg


def with_overrides(cfg: TrainConfig, **overrides) -> TrainConfig:
    """``cfg`` with flat overrides on top (``None`` ignored)."""
    flat = {k: v for sec in SECTIONS for k, v in asdict(getattr(cfg, sec)).items()}
    return build_config(cfg.profile, {**flat, **{k: v for k, v in overrides.items() if v is not None}})


def setup_key(train: dict) -> dict:
    """The part of a stored ``train`` config that must match to resume (JSON-normalised)."""
    import json

    d = json.loads(json.dumps(train))
    for dotted in RUN_ONLY:
        sec, name = dotted.split(".")
        d.get(sec, {}).pop(name, None)
    return d


def _check(cfg: TrainConfig) -> None:
    from ladybot.validate import check_train_config

    if cfg.language.variant not in ALL_VARIANTS:
        raise LadybotError(f"unknown variant {cfg.language.variant!r} (choose from {', '.join(ALL_VARIANTS)})")
    check_train_config(cfg)  # ranges and finiteness of every number (--seed -1, --lr nan, ...)
    o = cfg.optim
    if o.epochs < 1 or o.batch_size < 1 or not (np.isfinite(o.lr) and o.lr > 0):
        raise LadybotError("epochs, batch size and learning rate must be positive")
    from ladybot.model.ladynet import PREDICTORS

    if cfg.language.grounding_encoder not in ("minilm", "mpnet"):
        raise LadybotError(f"unknown grounding encoder {cfg.language.grounding_encoder!r} (choose from minilm, mpnet)")
    if not 0.0 < cfg.language.grounding_epsilon < 1.0:
        raise LadybotError(f"--epsilon must be in (0, 1), got {cfg.language.grounding_epsilon!r}")
    if cfg.model.arch not in PREDICTORS:
        raise LadybotError(f"unknown predictor {cfg.model.arch!r} (choose from {', '.join(PREDICTORS)})")
    if cfg.model.input_transform not in ("integrate", "none"):
        raise LadybotError(f"unknown input transform {cfg.model.input_transform!r} (integrate or none)")
