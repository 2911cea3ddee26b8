"""The hand-action task composed from its stages: F-PHAB tree -> windows -> LOSO training ->
evaluation -> Table 7 and Figure 4.

Windows (``decisions.md``, "Hand actions"). For a sequence of ``T`` frames and current frame
``k`` (0-based), the input is the 20 poses ``joints[k-19..k]`` relative to the reference
``ref = joints[k, wrist]`` (metres), shape ``(N=1, W=20, D=63)``; the look-ahead is ``L`` frames
(1..31, fed as ``L / 30`` s); the target is ``joints[k+L] - ref`` (63,). ``k >= 19`` and
``k + L <= T - 1``. Sequences shorter than ``window + lookahead_max`` (51) frames are skipped
and counted. A window comes with its own action's instruction only: ``valid[b, c]`` is true for
the window's action, ``label[:, c] = c`` (the selection head scores the C = 2 action classes),
``anchor (B, 1, 63)`` is the reference wrist tiled over the 21 joints so that the absolute pose
is ``anchor + offset``. The windows already hold positions (not increments), so the hand task
trains with ``input_transform="none"`` (:func:`hand_config` sets it; ``integrate`` is refused).

Training windows: every current frame (or every ``train_stride``-th, random phase) of every
training sequence, each with a look-ahead ``L ~ U{1..min(31, T-1-k)}`` drawn afresh every
epoch. Test windows: every current frame of every test sequence with ``L`` drawn once from
:data:`EVAL_SEED`.

Protocol: leave one subject out over the subjects present (6 for F-PHAB): fold ``s`` trains on
every other subject and is tested on subject ``s``. ``RUN/`` holds :data:`RUN_FILE` (data hash,
window geometry, training config, trained folds) and one ordinary resumable run per fold in
``RUN/fold-<s>/``.

Metrics: recognition = share of test windows of the instruction's class whose top-scoring
class is that class; pose error = MPJPE (mean over the 21 joints of the Euclidean distance
between ``anchor + predicted offset`` and the true pose at ``k + L``), mean over windows;
computed in metres and written in millimetres. Figures are per fold, then the mean and the
sample standard deviation over folds. Table 7's cells average the two classes' rows (and, for
"noncanonical", the NI rows) within a fold first.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from ladybot import __version__
from ladybot.data.hands import (
    ACTIONS,
    FPS,
    LOOKAHEAD_MAX,
    LOOKAHEAD_MIN,
    PARENTS,
    POSE_DIM,
    WINDOW,
    HandDataset,
    HandSequence,
    hand_window_batch,
    leave_one_subject_out,
    load_fphab,
    window_pairs,
)
from ladybot.errors import LadybotError
from ladybot.evaluation.metrics import constant_velocity, pose_errors, predict, score
from ladybot.io import write_json
from ladybot.language.encoders import make_encoder
from ladybot.language.instructions import Instruction, load_bags, read_instruction_file
from ladybot.report import paper
from ladybot.training.loop import TrainConfig, resolve_config, train, train_record
from ladybot.training.runs import CONFIG, LOG, Run, load_run, run_encoder
from ladybot.windows.base import Windows

EVAL_SEED = 20_240_607
"""Seed of the fixed test look-aheads."""

RUN_FILE = "hands.json"
"""Leave-one-subject-out config at the RUN level (the fold runs hold their own config.json)."""

QUICK_OVERRIDES: dict = {}
"""Hand-task changes to ``train.PROFILES['hands']['quick']`` (none needed so far)."""

PARAPHRASES: dict[str, tuple[str, ...]] = {
    "high_five": (
        "Give me five up high",
        "Put your hand up and slap mine",
        "Come on, high five!",
        "Smack my palm",
    ),
    "toast_wine": (
        "Let's toast with our wine",
        "Lift your wine glass to mine",
        "Bottoms up, cheers!",
        "Let's drink to that",
    ),
}
"""Paraphrases in neither of Table 6's columns, written before any result was seen (never used
for tuning); ids ``P1..P4``."""

FIGURE_FRAMES = (20, 30, 40, 50)
"""Frames Figure 4 predicts from the window of frames 0-19."""


# --------------------------------------------------------------------------- windows


@dataclass(frozen=True)
class HandWindowConfig:
    """Window geometry of the hand task (frames at ``fps``)."""

    window: int = WINDOW
    lookahead_min: int = LOOKAHEAD_MIN
    lookahead_max: int = LOOKAHEAD_MAX
    fps: float = float(FPS)
    train_stride: int = 1  # training: every train_stride-th current frame, random phase

    def __post_init__(self) -> None:
        if self.window < 2 or self.lookahead_min < 1 or self.lookahead_max < self.lookahead_min:
            raise LadybotError(f"bad hand window geometry: {self}")
        if self.train_stride < 1 or self.fps <= 0:
            raise LadybotError(f"bad hand window settings: {self}")

    @property
    def min_frames(self) -> int:
        """Fewest frames a sequence needs (one window with the longest look-ahead)."""
        return self.window + self.lookahead_max


def usable_sequences(
    sequences: Sequence[HandSequence], wcfg: HandWindowConfig
) -> tuple[list[HandSequence], list[HandSequence]]:
    """(kept, skipped): sequences with at least ``wcfg.min_frames`` frames, and the others.

    Raises LadybotError on NaN or infinite joints or a joints array not shaped (T, 21, 3).
    """
    kept, skipped = [], []
    for s in sequences:
        j = np.asarray(s.joints)
        if j.ndim != 3 or j.shape[1:] != (21, 3):
            raise LadybotError(f"{s.path or s.name}: joints must be (T, 21, 3), got {j.shape}")
        if not np.all(np.isfinite(j)):
            row = int(np.argwhere(~np.isfinite(j))[0][0])
            raise LadybotError(
                f"{s.path or f'subject {s.subject} {s.action}/{s.name}'}: NaN or infinite joint "
                f"coordinates (first at frame {row})"
            )
        (kept if j.shape[0] >= wcfg.min_frames else skipped).append(s)
    return kept, skipped


def _assemble(
    x: np.ndarray, target: np.ndarray, ref: np.ndarray, cls: np.ndarray, n_classes: int,
    episode: np.ndarray, k: np.ndarray, L: np.ndarray, fps: float,
) -> Windows:
    """Windows from ``x (B, W, 63)``, ``target (B, 63)`` (both relative), ``ref (B, 3)``,
    ``cls (B,)`` (class of each window)."""
    b = x.shape[0]
    anchor = np.tile(ref, (1, POSE_DIM // 3))[:, None, :]  # (B, 1, 63)
    future = (target + anchor[:, 0])[:, None, :].repeat(n_classes, axis=1)  # (B, C, 63)
    return Windows(
        x=x[:, None].astype(np.float32),
        lookahead_s=(L / fps).astype(np.float32),
        valid=np.arange(n_classes)[None, :] == cls[:, None],
        label=np.tile(np.arange(n_classes, dtype=np.int64), (b, 1)),
        target=target[:, None, :].repeat(n_classes, axis=1).astype(np.float32),
        future=future.astype(np.float64),
        anchor=anchor.astype(np.float64),
        episode=episode.astype(np.int64),
        frame=k.astype(np.int64),
        lookahead=L.astype(np.int64),
    )


def hand_windows(
    sequences: Sequence[HandSequence],
    classes: Sequence[str],
    rng: np.random.Generator | None,
    wcfg: HandWindowConfig | None = None,
    mode: str = "sample",
    stride: int = 1,
) -> tuple[Windows, int]:
    """Windows of the sequences and the number of sequences skipped as too short.

    mode ``sample``: every ``stride``-th current frame k (phase drawn from ``rng`` when
    ``stride > 1``) with one look-ahead ``L ~ U{lo..min(hi, T-1-k)}`` from ``rng``; mode
    ``all``: every valid (k, L) pair. Returns Windows with x ``(B, 1, W, 63)``,
    lookahead_s ``(B,)``, valid/label ``(B, C)``, target/future ``(B, C, 63)``,
    anchor ``(B, 1, 63)``; ``episode`` indexes ``sequences``.
    """
    wcfg = wcfg or HandWindowConfig()
    classes = tuple(classes)
    lo, hi = wcfg.lookahead_min, wcfg.lookahead_max
    kept, skipped = usable_sequences(sequences, wcfg)
    if not kept:
        raise LadybotError(
            f"no hand sequence has the {wcfg.min_frames} frames a window needs "
            f"({len(skipped)} too short)"
        )
    if mode == "sample" and rng is None:
        raise LadybotError("hand_windows: mode 'sample' needs an rng")
    index = {id(s): i for i, s in enumerate(sequences)}
    parts = []
    for s in kept:
        if s.action not in classes:
            raise LadybotError(f"sequence {s.name} of subject {s.subject}: action {s.action!r} is "
                               f"not one of the classes {', '.join(classes)}")
        T = s.joints.shape[0]
        if mode == "sample":
            phase = int(rng.integers(0, stride)) if stride > 1 else 0
            ks = np.arange(wcfg.window - 1 + phase, T - lo, stride, dtype=np.int64)
            lmax = np.minimum(hi, T - 1 - ks)
            Ls = lo + np.floor(rng.random(ks.size) * (lmax - lo + 1)).astype(np.int64)
        elif mode == "all":
            ks, Ls = window_pairs(T, wcfg.window, (lo, hi))
        else:
            raise LadybotError(f"unknown window mode {mode!r} (sample or all)")
        x, target, ref = hand_window_batch(s.joints, ks, Ls, wcfg.window)
        parts.append((x, target, ref, np.full(ks.size, classes.index(s.action)),
                      np.full(ks.size, index[id(s)]), ks, Ls))
    cat = [np.concatenate(p) for p in zip(*parts, strict=True)]
    return _assemble(*cat[:4], len(classes), *cat[4:], wcfg.fps), len(skipped)


# --------------------------------------------------------------------------- data and config


def dataset_hash(ds: HandDataset) -> str:
    """SHA-256 over every sequence's subject, action, name and joint values."""
    h = hashlib.sha256()
    for s in ds.sequences:
        h.update(f"{s.subject}|{s.action}|{s.name}|{s.joints.shape}|".encode())
        h.update(np.ascontiguousarray(s.joints, dtype="<f8").tobytes())
    return h.hexdigest()


def hand_config(profile: str = "quick", **overrides) -> TrainConfig:
    """The hand profile (``train.PROFILES['hands']``) with the hand task's input transform
    (``none``: windows are positions relative to the reference) and ``overrides`` on top."""
    extra = dict(QUICK_OVERRIDES) if profile == "quick" else {}
    return resolve_config("hands", profile, **{"input_transform": "none", **extra, **overrides})


def fold_dir(run_dir: str | Path, subject: int) -> Path:
    """``RUN/fold-<subject>``: the run tested on ``subject``."""
    return Path(run_dir) / f"fold-{subject}"


def _parse_folds(folds: str | int | Sequence[int], subjects: list[int]) -> list[int]:
    if len(subjects) < 2:
        raise LadybotError(f"leave-one-subject-out needs at least 2 subjects, found {subjects}")
    if folds == "all":
        return list(subjects)
    chosen = [int(folds)] if isinstance(folds, (int, str)) else [int(f) for f in folds]
    for f in chosen:
        if f not in subjects:
            raise LadybotError(f"fold {f}: subject {f} is not in the hand data (subjects: "
                               f"{', '.join(map(str, subjects))})")
    return chosen


def _comparable(train_cfg: dict) -> dict:
    """The training settings that must match to resume (JSON-normalised: tuples -> lists)."""
    d = json.loads(json.dumps(train_cfg))
    return {k: v for k, v in d.items() if k not in ("epochs", "device", "threads")}


def read_run_file(run_dir: str | Path) -> dict:
    """The RUN-level :data:`RUN_FILE` of a hand run."""
    p = Path(run_dir) / RUN_FILE
    if not p.is_file():
        raise LadybotError(f"{run_dir}: not a hand run (no {RUN_FILE}); train one with "
                           "'ladybot train hands'")
    try:
        return json.loads(p.read_text())
    except json.JSONDecodeError as e:
        raise LadybotError(f"{p}: malformed JSON ({e.msg})") from None


def train_hands(
    data: str | Path,
    run_dir: str | Path,
    cfg: TrainConfig,
    folds: str | int | Sequence[int] = "all",
    wcfg: HandWindowConfig | None = None,
    encoder=None,
    progress: bool = True,
) -> dict:
    """Leave-one-subject-out training: one resumable run per fold in ``RUN/fold-<s>/``.

    data: an F-PHAB tree (real or generated). folds: ``"all"`` (every subject present), a
    subject id, or a list of them. encoder: defaults to ``make_encoder(cfg.encoder)`` (unused
    for ``no-language``). Returns the RUN-level config written to ``RUN/hands.json``.
    """
    wcfg = wcfg or HandWindowConfig()
    if cfg.input_transform != "none":
        raise LadybotError("hand windows are poses relative to the reference wrist, not "
                           "increments: train with input_transform='none' (see hand_config)")
    ds = load_fphab(data, ACTIONS)
    subjects = ds.subjects()
    chosen = _parse_folds(folds, subjects)
    _, skipped = usable_sequences(ds.sequences, wcfg)
    run_dir = Path(run_dir)
    info = {
        "task": "hands",
        "ladybot_version": __version__,
        "data_dir": str(data),
        "data_hash": dataset_hash(ds),
        "actions": list(ACTIONS),
        "subjects": subjects,
        "window": asdict(wcfg),
        "train": train_record(cfg),
        "data_summary": ds.summary().as_dict(),
        "skipped_short": len(skipped),
        "folds": [],
    }
    if (run_dir / RUN_FILE).exists():
        old = read_run_file(run_dir)
        same = (old.get("data_hash") == info["data_hash"] and old.get("window") == info["window"]
                and _comparable(old.get("train", {})) == _comparable(info["train"]))
        if not same:
            raise LadybotError(f"{run_dir}: holds a hand run with other data, windows or "
                               "hyper-parameters; choose a new --out or delete it")
        info["folds"] = list(old.get("folds", []))
    if encoder is None and cfg.variant != "no-language":
        encoder = make_encoder(cfg.encoder, cfg.encoder_path)
    bags = load_bags("hands")
    if tuple(bags.classes) != tuple(ACTIONS):
        raise LadybotError(f"hand instruction classes {bags.classes} differ from {ACTIONS}")
    run_dir.mkdir(parents=True, exist_ok=True)
    for s in chosen:
        train_ds, _ = leave_one_subject_out(ds, s)
        seqs, _ = usable_sequences(train_ds.sequences, wcfg)
        if not seqs:
            raise LadybotError(f"fold {s}: no training sequence of {wcfg.min_frames}+ frames")
        tcfg = {
            "name": "hands",
            "data_dir": str(data),
            "data_hash": info["data_hash"],
            "test_subject": s,
            "train_subjects": [t for t in subjects if t != s],
            "window": asdict(wcfg),
        }

        def make_windows(rng: np.random.Generator, seqs=seqs) -> Windows:
            return hand_windows(seqs, ACTIONS, rng, wcfg, "sample", wcfg.train_stride)[0]

        train(fold_dir(run_dir, s), make_windows, bags, encoder, cfg, tcfg, progress=progress)
        info["folds"] = sorted(set(info["folds"]) | {s})
        write_json(run_dir / RUN_FILE, info)
    return info


# --------------------------------------------------------------------------- evaluation


def paraphrase_instructions() -> list[Instruction]:
    """:data:`PARAPHRASES` as instructions with ids ``P1..P4``."""
    return [Instruction(c, t, f"P{i}") for c in ACTIONS
            for i, t in enumerate(PARAPHRASES[c], start=1)]


def eval_windows(ds: HandDataset, subject: int, wcfg: HandWindowConfig) -> tuple[Windows, int]:
    """The fixed evaluation windows of one subject (look-aheads from :data:`EVAL_SEED`)."""
    _, test = leave_one_subject_out(ds, subject)
    return hand_windows(test.sequences, ACTIONS, np.random.default_rng([EVAL_SEED, subject]),
                        wcfg, "sample")


def hand_references(w: Windows, classes: Sequence[str]) -> dict[str, dict[str, float]]:
    """Reference pose errors (metres) per class on the same windows.

    constant_velocity: per joint, a least-squares line through the window's 20 positions,
    extrapolated L frames; last_pose: the pose at frame k held still.
    """
    rel = w.x[:, 0].astype(np.float64)  # (B, W, 63) relative to the reference
    anchor = w.anchor[:, 0]
    cv = constant_velocity(rel, w.lookahead.astype(np.float64)) + anchor
    still = rel[:, -1] + anchor
    out = {}
    for ci, c in enumerate(classes):
        m = w.valid[:, ci]
        out[c] = {
            "constant_velocity_m": float(pose_errors(cv[m], w.future[m, ci]).mean()),
            "last_pose_m": float(pose_errors(still[m], w.future[m, ci]).mean()),
            "n": int(m.sum()),
        }
    return out


def _open_fold(run_dir: Path, s: int, device: str) -> Run:
    d = fold_dir(run_dir, s)
    run = load_run(d, device)
    task = run.config.get("task", {})
    if task.get("name") != "hands" or task.get("test_subject") != s:
        raise LadybotError(f"{d}: not the hand run of fold {s}")
    if s in task.get("train_subjects", []):
        raise LadybotError(f"{d}: test subject {s} was in training")
    return run


def _epochs_done(d: Path) -> int:
    p = d / LOG
    return len(p.read_text().splitlines()) if p.is_file() else 0


def _mean_std(values: Sequence[float]) -> tuple[float, float]:
    v = np.asarray(values, float)
    return float(v.mean()), float(v.std(ddof=1)) if v.size > 1 else 0.0


def _group(iid: str) -> str:
    if iid == "canonical":
        return "canonical"
    if iid.startswith("NI"):
        return "noncanonical"
    if iid.startswith("P"):
        return "paraphrase"
    return "file"


def evaluate_hands(
    run_dir: str | Path,
    data: str | Path,
    instructions: str | Path | list[Instruction] | None = None,
    paraphrases: bool = False,
    device: str = "auto",
    encoder_path: str | None = None,
    encoder=None,
) -> dict:
    """Each trained fold's model on its held-out subject; figures as means over folds.

    instructions: a TSV ``class<TAB>text`` (ids ``file:LINE``), a list of instructions, or
    ``None`` for canonical + NI 1..3 per class; ``paraphrases`` adds :data:`PARAPHRASES`
    (ids ``P1..``). encoder: overrides the run's (must have the same key). Returns
    ``{"rows", "folds", "table7", "reference", "config"}``: rows with
    variant, instruction_id, class, instruction, recognition, pose_error_mm, n (means over
    folds; ``*_std`` the sample std over folds; n summed), ``folds`` the per-fold rows.
    """
    run_dir = Path(run_dir)
    info = read_run_file(run_dir)
    wcfg = HandWindowConfig(**info["window"])
    ds = load_fphab(data, tuple(info["actions"]))
    if dataset_hash(ds) != info["data_hash"]:
        raise LadybotError(f"{data}: hand data differs from the data {run_dir} was trained on "
                           f"(hash {dataset_hash(ds)[:12]} vs {info['data_hash'][:12]})")
    folds = [s for s in info["folds"] if (fold_dir(run_dir, s) / CONFIG).is_file()]
    if not folds:
        raise LadybotError(f"{run_dir}: no trained fold")
    classes = tuple(info["actions"])
    bags = load_bags("hands")
    if instructions is None:
        ins = bags.evaluation_set()
    elif isinstance(instructions, (str, Path)):
        ins = read_instruction_file(instructions, classes)
    else:
        ins = list(instructions)
    if paraphrases:
        ins = ins + paraphrase_instructions()
    variant = info["train"]["variant"]
    fold_rows: list[dict] = []
    refs: dict[int, dict] = {}
    fold_meta = []
    enc = None
    embs: list[np.ndarray | None] = [None] * len(ins)
    for s in folds:
        run = _open_fold(run_dir, s, device)
        if enc is None and run.config["encoder"] is not None:
            enc = run_encoder(run, encoder_path, encoder)
            embs = list(enc.encode([i.text for i in ins]))
        w, n_short = eval_windows(ds, s, wcfg)
        for i, emb in zip(ins, embs, strict=True):
            r = score(w, classes.index(i.cls), predict(run.model, w, emb, run.device))
            fold_rows.append({
                "fold": s, "variant": variant, "instruction_id": i.id, "class": i.cls,
                "instruction": i.text, "recognition": r["success"],
                "pose_error_mm": 1000.0 * r["pose_error_m"], "n": r["n"],
            })
        refs[s] = hand_references(w, classes)
        fold_meta.append({"fold": s, "test_windows": len(w), "skipped_short": n_short,
                          "epochs": _epochs_done(fold_dir(run_dir, s))})
    rows = []
    for i in ins:
        mine = [r for r in fold_rows if r["instruction_id"] == i.id and r["class"] == i.cls]
        rec, rec_sd = _mean_std([r["recognition"] for r in mine])
        err, err_sd = _mean_std([r["pose_error_mm"] for r in mine])
        rows.append({"variant": variant, "instruction_id": i.id, "class": i.cls,
                     "instruction": i.text, "recognition": rec, "pose_error_mm": err,
                     "n": sum(r["n"] for r in mine), "recognition_std": rec_sd,
                     "pose_error_mm_std": err_sd, "folds": len(mine)})
    table7 = {}
    for g in dict.fromkeys(_group(i.id) for i in ins):
        per_fold = [[r for r in fold_rows if r["fold"] == s and _group(r["instruction_id"]) == g]
                    for s in folds]
        rec, rec_sd = _mean_std([np.mean([r["recognition"] for r in f]) for f in per_fold])
        err, err_sd = _mean_std([np.mean([r["pose_error_mm"] for r in f]) for f in per_fold])
        table7[g] = {"recognition": rec, "recognition_std": rec_sd, "pose_error_mm": err,
                     "pose_error_mm_std": err_sd, "rows_per_fold": len(per_fold[0])}
    reference = {}
    for key in ("constant_velocity", "last_pose"):
        per_fold = [1000.0 * np.mean([refs[s][c][f"{key}_m"] for c in classes]) for s in folds]
        m, sd = _mean_std(per_fold)
        reference[key] = {"pose_error_mm": m, "pose_error_mm_std": sd, "per_class_mm": {
            c: float(np.mean([1000.0 * refs[s][c][f"{key}_m"] for s in folds])) for c in classes}}
    return {
        "rows": rows,
        "folds": fold_rows,
        "table7": table7,
        "reference": reference,
        "config": {
            "run": str(run_dir),
            "data": str(data),
            "data_hash": info["data_hash"],
            "variant": variant,
            "profile": info["train"]["profile"],
            "epochs": info["train"]["epochs"],
            "lr": info["train"]["lr"],
            "lam": info["train"]["lam"],
            "seed": info["train"]["seed"],
            "encoder": info["train"]["encoder"] if variant != "no-language" else None,
            "eval_seed": EVAL_SEED,
            "window": info["window"],
            "subjects": info["subjects"],
            "folds": fold_meta,
            "ladybot_version": __version__,
        },
    }


# --------------------------------------------------------------------------- report

VARIANT_ROWS = (("bag", "w instruction bag"), ("no-bag", "w/o instruction bag"),
                ("no-language", "not using language"))

UNIT_NOTE = (
    "Pose error: MPJPE, the mean over the 21 joints of the Euclidean distance between the "
    "predicted absolute joint (reference wrist at frame k + predicted offset) and the true joint "
    "at frame k + L, averaged over the test windows of a fold (each class's rows, then the two "
    "classes), in millimetres per joint; ± is the sample standard deviation over the "
    "leave-one-subject-out folds. The paper prints its errors as \"m\" (\"about 0.44 m per "
    "joint\"); that cannot be metres for a hand (wrist to middle fingertip is about 0.18 m, "
    "and a 1.03 s look-ahead moves a joint by a few tens of centimetres at most), so the "
    "paper's unit is unknown and its error column is shown as printed, not converted."
)


def _cell(d: dict | None) -> str:
    if d is None:
        return "–"
    return (f"{d['recognition']:.3f} ± {d['recognition_std']:.3f} / "
            f"{d['pose_error_mm']:.1f} ± {d['pose_error_mm_std']:.1f}")


def table7(results_by_variant: dict[str, dict]) -> str:
    """Table 7: recognition ↑ / pose error (mm per joint) ↓, ours beside the paper's."""
    lines = [
        "| | Canonical (ours) | Canonical (paper) | Noncanonical (ours) | Noncanonical (paper) |",
        "|---|---|---|---|---|",
    ]
    for v, name in VARIANT_ROWS:
        res = results_by_variant.get(v)
        ref = paper.TABLE7.get(v, {})
        t7 = res["table7"] if res else {}
        nonc = t7.get("noncanonical") if v != "no-language" else None
        pc = ref.get("canonical")
        pn = ref.get("noncanonical")
        lines.append(
            f"| {name} | {_cell(t7.get('canonical'))} | "
            f"{f'{pc[0]:.4f} / {pc[1]:.4f}' if pc else '–'} | {_cell(nonc)} | "
            f"{f'{pn[0]:.4f} / {pn[1]:.4f}' if pn else '–'} |")
    first = next(iter(results_by_variant.values()), None)
    if first is not None:
        cv, still = first["reference"]["constant_velocity"], first["reference"]["last_pose"]
        lines.append(f"| constant velocity (reference) | – / {cv['pose_error_mm']:.1f} ± "
                     f"{cv['pose_error_mm_std']:.1f} | | | |")
        lines.append(f"| last pose held (reference) | – / {still['pose_error_mm']:.1f} ± "
                     f"{still['pose_error_mm_std']:.1f} | | | |")
    return "\n".join(lines)


def rows_table(result: dict) -> str:
    """Every instruction's row of one variant (means ± std over folds)."""
    lines = ["| class | id | instruction | recognition ↑ | pose error (mm) ↓ | n |",
             "|---|---|---|---|---|---|"]
    for r in result["rows"]:
        lines.append(f"| {r['class']} | {r['instruction_id']} | {r['instruction']} | "
                     f"{r['recognition']:.3f} ± {r['recognition_std']:.3f} | "
                     f"{r['pose_error_mm']:.1f} ± {r['pose_error_mm_std']:.1f} | {r['n']} |")
    return "\n".join(lines)


def hands_report(results_by_variant: dict[str, dict], figure: str | None = None) -> str:
    """The hand section of the report: Table 7, the per-instruction rows, references."""
    first = next(iter(results_by_variant.values()))["config"]
    parts = [
        "## Hand actions: recognition and pose prediction (Table 7)",
        "",
        f"Leave-one-subject-out over subjects {', '.join(map(str, first['subjects']))}; data hash "
        f"`{first['data_hash'][:12]}`; window {first['window']['window']} frames, look-ahead "
        f"{first['window']['lookahead_min']}..{first['window']['lookahead_max']} frames at "
        f"{first['window']['fps']:g} fps; evaluation seed {first['eval_seed']}.",
        "",
        "**Table 7.** Action recognition success rate ↑ / pose prediction error (mm per joint) ↓, "
        "mean ± std over folds; the paper's cells as printed (its error unit: see the note).",
        "",
        table7(results_by_variant),
        "",
        UNIT_NOTE,
        "",
    ]
    extra = {g for r in results_by_variant.values() for g in r["table7"]} - {
        "canonical", "noncanonical"}
    if extra:
        parts += ["| variant | " + " | ".join(sorted(extra)) + " |",
                  "|---|" + "---|" * len(extra)]
        for v, r in results_by_variant.items():
            parts.append(f"| {v} | " + " | ".join(_cell(r["table7"].get(g))
                                                  for g in sorted(extra)) + " |")
        parts += ["", "_paraphrase: sentences in neither of Table 6's columns "
                  "(`ladybot.handtask.PARAPHRASES`); file: a user's instruction file._", ""]
    for v, r in results_by_variant.items():
        c = r["config"]
        epochs = ", ".join(f"{f['fold']}: {f['epochs']}" for f in c["folds"])
        parts += [f"### {v}", "",
                  f"_Run `{c['run']}`: profile {c['profile']} (lr {c['lr']:g}, λ {c['lam']:g}, "
                  f"{c['epochs']} epochs; finished epochs per fold {epochs}), seed {c['seed']}, "
                  f"encoder {c['encoder'] or 'none'}._", "", rows_table(r), ""]
    if figure:
        parts += [f"![Figure 4]({figure})", ""]
    return "\n".join(parts)


# --------------------------------------------------------------------------- Figure 4


def _draw_hand(ax, joints: np.ndarray, color: str, alpha: float = 1.0, label: str | None = None,
               lw: float = 1.5) -> None:
    """3-D skeleton of ``joints (21, 3)`` (mm) along :data:`hands.PARENTS`."""
    for c, p in enumerate(PARENTS):
        if p >= 0:
            ax.plot(*joints[[p, c]].T, color=color, alpha=alpha, lw=lw,
                    label=label if c == 1 else None)
    ax.scatter(*joints.T, color=color, alpha=alpha, s=4)


def figure4(
    run_dir: str | Path,
    data: str | Path,
    out_png: str | Path,
    fold: int | None = None,
    action: str = "toast_wine",
    sequence: int = 0,
    instruction: str | None = None,
    device: str = "auto",
    encoder=None,
) -> dict:
    """Figure 4: the input window (frames 0-19) and the predicted hand at frames 20, 30, 40, 50
    beside the true one, for a test sequence of ``fold``'s held-out subject.

    sequence: index among that subject's ``action`` sequences with 51+ frames. instruction:
    defaults to the action's canonical one. Returns the recognised action, its score, the
    per-frame scores and MPJPE (mm) and the PNG path.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    run_dir = Path(run_dir)
    info = read_run_file(run_dir)
    wcfg = HandWindowConfig(**info["window"])
    fold = int(info["folds"][0] if fold is None else fold)
    if fold not in info["folds"]:
        raise LadybotError(f"{run_dir}: fold {fold} is not trained (folds: {info['folds']})")
    if action not in info["actions"]:
        raise LadybotError(f"unknown action {action!r} (choose from {', '.join(info['actions'])})")
    run = _open_fold(run_dir, fold, device)
    ds = load_fphab(data, tuple(info["actions"]))
    _, test = leave_one_subject_out(ds, fold)
    k = wcfg.window - 1
    frames = np.array([f for f in FIGURE_FRAMES if 1 <= f - k <= wcfg.lookahead_max])
    seqs = [s for s in test.sequences if s.action == action and s.joints.shape[0] > frames.max()]
    usable_sequences(seqs, wcfg)
    if not 0 <= sequence < len(seqs):
        raise LadybotError(f"subject {fold} has {len(seqs)} {action} sequences of "
                           f"{frames.max() + 1}+ frames; sequence {sequence} is out of range")
    seq = seqs[sequence]
    classes = tuple(info["actions"])
    ks = np.full(frames.size, k)
    Ls = frames - k
    x, target, ref = hand_window_batch(seq.joints, ks, Ls, wcfg.window)
    w = _assemble(x, target, ref, np.full(frames.size, classes.index(action)), len(classes),
                  np.zeros(frames.size), ks, Ls, wcfg.fps)
    text = instruction or load_bags("hands").canonical[action]
    enc = run_encoder(run, encoder=encoder)
    emb = None if enc is None else enc.encode([text])[0]
    p = predict(run.model, w, emb, run.device)
    pred = (w.anchor[:, 0] + p.offset).reshape(-1, 21, 3) * 1000.0
    true = seq.joints[frames] * 1000.0
    window_mm = seq.joints[: k + 1] * 1000.0
    err = pose_errors(pred.reshape(-1, POSE_DIM), true.reshape(-1, POSE_DIM))
    mean_probs = p.probs.mean(axis=0)
    recognised = classes[int(mean_probs.argmax())]

    pts = np.concatenate([window_mm.reshape(-1, 3), pred.reshape(-1, 3), true.reshape(-1, 3)])
    centre, half = (pts.max(0) + pts.min(0)) / 2, (pts.max(0) - pts.min(0)).max() / 2 + 10
    fig = plt.figure(figsize=(3.2 * (frames.size + 1), 3.6))
    ax = fig.add_subplot(1, frames.size + 1, 1, projection="3d")
    shown = np.linspace(0, k, 5).round().astype(int)
    for j, f in enumerate(shown):
        _draw_hand(ax, window_mm[f], "0.35", alpha=0.25 + 0.75 * j / (len(shown) - 1),
                   label="input" if j == len(shown) - 1 else None, lw=1.0)
    ax.set_title(f"input: frames 0–{k}", fontsize=9)
    axes = [ax]
    for i, f in enumerate(frames):
        ax = fig.add_subplot(1, frames.size + 1, i + 2, projection="3d")
        _draw_hand(ax, true[i], "tab:green", label="true")
        _draw_hand(ax, pred[i], "tab:red", label="predicted")
        ci = int(p.choice[i])
        ax.set_title(f"frame {f}: {classes[ci]} {p.probs[i, ci]:.2f}\nMPJPE {err[i]:.1f} mm",
                     fontsize=9)
        axes.append(ax)
    for ax in axes:
        ax.set_xlim(centre[0] - half, centre[0] + half)
        ax.set_ylim(centre[1] - half, centre[1] + half)
        ax.set_zlim(centre[2] - half, centre[2] + half)
        ax.tick_params(labelsize=5)
        ax.set_xlabel("x (mm)", fontsize=6)
        ax.set_ylabel("y (mm)", fontsize=6)
        ax.set_zlabel("z (mm)", fontsize=6)
    axes[1].legend(fontsize=6, loc="upper left")
    fig.suptitle(f"\"{text}\" → recognised {recognised} (score {mean_probs.max():.2f}); "
                 f"subject {fold}, {action} sequence {seq.name}, {info['train']['variant']}",
                 fontsize=10)
    fig.tight_layout()
    out = Path(out_png)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return {
        "png": str(out), "instruction": text, "recognised": recognised,
        "score": float(mean_probs.max()), "frames": frames.tolist(),
        "scores": p.probs.tolist(), "pose_error_mm": err.tolist(), "fold": fold,
        "sequence": seq.name,
    }

