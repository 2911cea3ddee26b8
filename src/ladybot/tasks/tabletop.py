"""The table-top task composed from its stages: data -> windows -> train -> evaluate -> predict.

The CLI and the report call these functions; each stage's own logic lives in its module.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from ladybot.data.episodes import TARGET_CLASSES, Episodes, load_split, read_meta
from ladybot.errors import LadybotError
from ladybot.evaluation.metrics import circle_fit, constant_velocity, pose_errors, predict, switch_rate
from ladybot.language.encoders import make_encoder
from ladybot.language.grounding import BOX_CLASSES, CLASSES
from ladybot.language.instructions import Instruction, load_bags, read_bag_file, read_instruction_file
from ladybot.tasks import grounded
from ladybot.training.loop import TrainConfig, train
from ladybot.training.runs import Run, load_run, run_encoder
from ladybot.windows.base import WindowConfig, Windows, observed_to_input, tabletop_windows

EVAL_SEED = 20_240_601  # fixed test windows: look-ahead, noise and box order drawn once
NOISE_LEVELS = {"none": 0.0, "low": 0.001, "high": 0.01}


def parse_noise(value: str | float | None, default: float) -> float:
    """``none``/``low``/``high`` or a standard deviation in metres."""
    if value is None:
        return default
    if isinstance(value, str) and value in NOISE_LEVELS:
        return NOISE_LEVELS[value]
    try:
        sigma = float(value)
    except ValueError:
        raise LadybotError(f"noise must be none, low, high or a sigma in metres, got {value!r}") from None
    if not np.isfinite(sigma) or sigma < 0:
        raise LadybotError(f"noise sigma must be a finite number >= 0, got {value!r}")
    return sigma


def task_config(data_dir: str | Path, wcfg: WindowConfig) -> dict:
    meta = read_meta(data_dir)
    if abs(meta["fps"] - wcfg.fps) > 1e-9:
        raise LadybotError(f"{data_dir}: data at {meta['fps']} fps, windows expect {wcfg.fps}")
    return {"name": "tabletop", "data_dir": str(data_dir), "data_hash": meta["hash"], "window": asdict(wcfg)}


def train_tabletop(
    data_dir: str | Path, run_dir: str | Path, cfg: TrainConfig, bag_file: str | Path | None = None,
    wcfg: WindowConfig | None = None, progress: bool = True,
) -> dict:
    """Train LaDyNet on a data folder's training split; returns the run config."""
    wcfg = wcfg or WindowConfig()
    tcfg = task_config(data_dir, wcfg)
    eps = load_split(data_dir, "train")
    bags = load_bags("tabletop")
    encoder = make_encoder(cfg.encoder, cfg.encoder_path)
    n_classes = len(TARGET_CLASSES)
    if cfg.variant == grounded.VARIANT:
        if bag_file is not None:
            raise LadybotError("--bag goes with the bag and no-bag variants; the grounded variant reads grounding.tsv")
        bags, n_classes = grounded.grounded_bags(), len(BOX_CLASSES)
        tcfg["grounding"] = grounded.prepare_run(run_dir, encoder)
    elif bag_file is not None:
        bags = read_bag_file(bag_file, bags)
        tcfg["bag_file"] = str(bag_file)

    def make_windows(rng: np.random.Generator) -> Windows:
        return tabletop_windows(eps.positions, eps.classes, rng, wcfg, n_classes=n_classes)

    return train(run_dir, make_windows, bags, encoder, cfg, tcfg, progress=progress)


@dataclass
class LoadedRun:
    """A run with its encoder and window geometry, ready to predict."""

    run: Run
    wcfg: WindowConfig
    encoder: object | None
    classes: tuple[str, ...]
    grounder: object | None = None  # the grounded variant's text-side grounder

    def embed(self, texts: list[str]) -> list[np.ndarray | None]:
        if self.encoder is None:
            return [None] * len(texts)
        return list(self.encoder.encode(texts))


def open_run(run_dir: str | Path, device: str = "auto", encoder_path: str | None = None) -> LoadedRun:
    """Load a table-top run and the encoder it was trained with (checked by key and size)."""
    run = load_run(run_dir, device)
    cfg = run.config
    if cfg.get("task", {}).get("name") != "tabletop":
        raise LadybotError(f"{run_dir}: not a table-top run (task {cfg.get('task', {}).get('name')!r})")
    wcfg = WindowConfig(**cfg["task"]["window"])
    enc = run_encoder(run, encoder_path)
    return LoadedRun(run, wcfg, enc, tuple(cfg["classes"]), grounded.run_grounder(run.path, cfg))


def test_windows(data_dir: str | Path, wcfg: WindowConfig, noise_sigma: float) -> tuple[Episodes, Windows]:
    """The fixed evaluation windows of the test split; every box class can be named (the draws
    do not depend on the number of classes, so the linear and circular columns are unchanged)."""
    eps = load_split(data_dir, "test")
    w = tabletop_windows(
        eps.positions, eps.classes, np.random.default_rng(EVAL_SEED), wcfg, noise_sigma=noise_sigma,
        n_classes=len(BOX_CLASSES), keep_observed=True,
    )
    return eps, w


def references(w: Windows, wcfg: WindowConfig, classes: tuple[str, ...]) -> dict:
    """Constant-velocity and true-model-fit errors on the named box, per class (metres)."""
    out = {}
    rows = np.arange(len(w))
    for ci, c in enumerate(classes):
        obs = w.observed[rows, w.label[:, ci]]  # (B, W+1, 3)
        cv = constant_velocity(obs, w.lookahead)
        fit = circle_fit(obs, w.lookahead, wcfg.fps) if c == "circular" else cv
        out[c] = {
            "constant_velocity_m": float(pose_errors(cv, w.future[:, ci]).mean()),
            "model_fit_m": float(pose_errors(fit, w.future[:, ci]).mean()),
        }
    return out


def evaluate_tabletop(
    run_dir: str | Path, data_dir: str | Path, instructions: str | Path | None = None,
    noise: str | float | None = None, device: str = "auto", encoder_path: str | None = None,
) -> dict:
    """Tables 2/4 figures of a run on the test split (see ``ladybot eval tabletop --json``)."""
    lr = open_run(run_dir, device, encoder_path)
    meta = read_meta(data_dir)
    if meta["hash"] != lr.run.config["task"]["data_hash"]:
        raise LadybotError(
            f"{data_dir}: data content hash {meta['hash'][:12]} differs from the data the run was "
            f"trained on ({lr.run.config['task']['data_hash'][:12]})"
        )
    sigma = parse_noise(noise, lr.wcfg.noise_sigma)
    bags = grounded.grounded_bags() if lr.grounder is not None else load_bags("tabletop")
    _, w = test_windows(data_dir, lr.wcfg, sigma)
    ins: list[Instruction] = (
        read_instruction_file(instructions, CLASSES) if instructions else bags.evaluation_set()
    )
    rows, preds = [], {}
    for i, d in zip(ins, grounded.decide(lr, [i.text for i in ins])):
        row, p = grounded.score_decision(lr, w, i.cls, d)
        if p is not None and i.cls in BOX_CLASSES:
            preds[(i.id, i.cls)] = p
        rows.append({"class": i.cls, "instruction_id": i.id, "instruction": i.text, **row})
    switch = {}
    for iid in dict.fromkeys(i.id for i in ins):  # the paper's pair: linear and circular
        pair = {BOX_CLASSES.index(c): preds[(iid, c)] for c in TARGET_CLASSES if (iid, c) in preds}
        if len(pair) == len(TARGET_CLASSES):
            switch[iid] = switch_rate(w, pair)
    return {
        "rows": rows,
        "switch_rate": switch,
        "reference": references(w, lr.wcfg, lr.classes),
        "refusal": {"grounded": lr.grounder is not None,
                    "threshold": None if lr.grounder is None else lr.grounder.threshold},
        "config": {
            "run": str(run_dir),
            "data": str(data_dir),
            "data_hash": meta["hash"],
            "variant": lr.run.config["train"]["variant"],
            "profile": lr.run.config["train"]["profile"],
            "seed": lr.run.config["train"]["seed"],
            "encoder": lr.run.config["encoder"],
            "noise_sigma_m": sigma,
            "eval_seed": EVAL_SEED,
            "test_windows": len(w),
            "ladybot_version": lr.run.config["ladybot_version"],
        },
    }


def predict_one(lr: LoadedRun, observed: np.ndarray, lookahead_s: float, instruction: str) -> dict:
    """Scores, chosen box and its predicted absolute position for one window, or the refusal
    (``refused``, ``reason``; grounded runs only) when the instruction names no known box.

    ``observed: (N, W+1, 3)`` observed absolute positions of frames ``k-W..k`` (metres).
    """
    if not instruction or not instruction.strip():
        raise LadybotError("empty instruction")
    x = observed_to_input(np.asarray(observed, dtype=np.float64))
    n, w, _ = x.shape
    spec = lr.run.spec
    if n * w * 3 != spec.pose_features:
        n_boxes = spec.pose_features // 3 // spec.window
        raise LadybotError(f"window {observed.shape} does not fit the run (it takes {n_boxes} boxes x {spec.window + 1} frames)")
    max_s = lr.wcfg.max_lookahead / lr.wcfg.fps
    if not 0 < lookahead_s <= max_s + 1e-9:
        raise LadybotError(f"look-ahead must be in (0, {max_s:.3f}] s (the trained range), got {lookahead_s}")
    win = Windows(
        x=x[None], lookahead_s=np.array([lookahead_s], np.float32), valid=np.ones((1, 1), bool),
        label=np.zeros((1, 1), np.int64), target=np.zeros((1, 1, 3), np.float32),
        future=np.zeros((1, 1, 3)), anchor=observed[None, :, -1], episode=np.zeros(1, np.int64),
        frame=np.zeros(1, np.int64), lookahead=np.zeros(1, np.int64),
    )
    d = grounded.decide(lr, [instruction])[0]
    if d.refused:
        return {"instruction": instruction, "refused": True, "reason": d.reason, "choice": None,
                "lookahead_s": float(lookahead_s)}
    p = predict(lr.run.model, win, d.embedding, lr.run.device)
    choice = int(p.choice[0])
    return {
        "instruction": instruction,
        "refused": False,
        **({"grounded_as": d.grounded_as} if d.grounded_as else {}),
        "scores": p.probs[0].tolist(),
        "choice": choice,
        "position": (observed[choice, -1] + p.offset[0]).tolist(),
        "lookahead_s": float(lookahead_s),
    }


def prediction_samples(
    run_dir: str | Path, data_dir: str | Path, per_class: int = 4, device: str = "auto", seed: int = 0
) -> list[dict]:
    """A few test windows per class with the named box's window, true and predicted future."""
    lr = open_run(run_dir, device)
    bags = grounded.grounded_bags() if lr.grounder is not None else load_bags("tabletop")
    _, w = test_windows(data_dir, lr.wcfg, lr.wcfg.noise_sigma)
    rng = np.random.default_rng(seed)
    pick = rng.choice(len(w), size=per_class, replace=False)
    sub = w.take(pick)
    out = []
    for ci, c in enumerate(lr.classes):
        p = predict(lr.run.model, sub, lr.embed([bags.canonical[c]])[0], lr.run.device)
        pred_abs = sub.anchor_for(p.choice) + p.offset
        for j in range(len(sub)):
            out.append({
                "cls": c, "observed": sub.observed[j, sub.label[j, ci]], "true": sub.future[j, ci],
                "pred": pred_abs[j], "lookahead_s": float(sub.lookahead_s[j]),
                "correct": bool(p.choice[j] == sub.label[j, ci]),
            })
    return out
