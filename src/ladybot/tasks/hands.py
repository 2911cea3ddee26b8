"""The hand-action task: which action the words mean, and where the hand will be.

Windows (``docs/windows.md``, "Hands"). For a sequence of ``T`` frames and current frame
``k`` (0-based), the input is the 20 poses ``joints[k-19..k]`` relative to the reference
``ref = joints[k, wrist]`` (metres), shape ``(N=1, W=20, D=63)``; the look-ahead is ``L`` frames
(1..31, fed as ``L / 30`` s); the target is ``joints[k+L] - ref`` (63,). ``k >= 19`` and
``k + L <= T - 1``. Sequences shorter than ``window + lookahead_max`` (51) frames are skipped
and counted. A window comes with its own action's instruction only: ``valid[b, c]`` is true for
the window's action, ``label[:, c] = c`` (the selection head scores the C = 2 action classes),
``anchor (B, 1, 63)`` is the reference wrist tiled over the 21 joints so that the absolute pose
is ``anchor + offset``. The windows already hold positions (not increments), so the hand task
trains with ``input_transform="none"`` (the task's model default; ``integrate`` is refused).

Training windows: every current frame (or every ``train_stride``-th, random phase) of every
training sequence, each with a look-ahead ``L ~ U{1..min(31, T-1-k)}`` drawn afresh every
epoch. Test windows: every current frame of every test sequence with ``L`` drawn once from
:data:`EVAL_SEED`.

Protocol: leave one subject out over the subjects present (6 for F-PHAB): fold ``s`` trains on
every other subject and is tested on subject ``s``. ``RUN/`` holds ``run.json`` (data hash,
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
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ladybot.data.fphab import ACTIONS, HandDataset, leave_one_subject_out, load_fphab, missing_actions
from ladybot.errors import LadybotError
from ladybot.evaluation.metrics import mean_std, pose_errors
from ladybot.evaluation.references import constant_velocity
from ladybot.language.instructions import Instruction
from ladybot.tasks.base import Fold, FoldEval, TaskBase
from ladybot.windows.base import HANDS_WINDOW, Windows, WindowSpec
from ladybot.windows.hands import hand_windows, usable_sequences

EVAL_SEED = 20_240_607
"""Seed of the fixed test look-aheads."""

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


def dataset_hash(ds: HandDataset) -> str:
    """SHA-256 over every sequence's subject, action, name and joint values."""
    h = hashlib.sha256()
    for s in ds.sequences:
        h.update(f"{s.subject}|{s.action}|{s.name}|{s.joints.shape}|".encode())
        h.update(np.ascontiguousarray(s.joints, dtype="<f8").tobytes())
    return h.hexdigest()


def paraphrase_instructions() -> list[Instruction]:
    """:data:`PARAPHRASES` as instructions with ids ``P1..P4``."""
    return [Instruction(c, t, f"P{i}") for c in ACTIONS
            for i, t in enumerate(PARAPHRASES[c], start=1)]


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


def _mean_posed(values: Sequence[float | None]) -> float | None:
    """Mean of the pose errors of rows that were not refused (None when all were)."""
    v = [x for x in values if x is not None]
    return float(np.mean(v)) if v else None


def _mean_std_posed(values: Sequence[float | None]) -> tuple[float | None, float | None]:
    v = [x for x in values if x is not None]
    return mean_std(v) if v else (None, None)


CONTROL = "control: other action's words"
"""Table 7 control row: each test window scored under the OTHER action's canonical instruction."""


def other_words_control(e: FoldEval, classes: Sequence[str]) -> tuple[float, float] | None:
    """One fold's control: recognition = share of windows of action ``a`` whose pick is ``a``
    when the words name the other action (0 when the words alone decide), and the pose error
    (mm) of the window's own hand under those words; means over the actions. None without the
    canonical predictions of every class."""
    recs, errs = [], []
    for ai in range(len(classes)):
        other = [c for c in classes if c != classes[ai]]
        p = e.predictions.get(("canonical", other[0])) if len(other) == 1 else None
        if p is None:
            return None
        m = e.windows.valid[:, ai]
        w = e.windows.take(m)
        recs.append(float(np.mean(p.choice[m] == w.label[:, ai])))
        errs.append(1000.0 * float(pose_errors(w.anchor_for(p.choice[m]) + p.offset[m], w.future[:, ai]).mean()))
    return float(np.mean(recs)), float(np.mean(errs))


def _check_fold_actions(train: HandDataset, fold: int, actions: Sequence[str]) -> None:
    """Refuse fold ``fold`` unless its training subjects show every action at least once."""
    missing = missing_actions(train.sequences, actions)
    if missing:
        raise LadybotError(f"fold {fold}: the training subjects ({', '.join(map(str, train.subjects()))}) hold no "
                           f"{' or '.join(missing)} sequence; each fold's training set needs at least one per "
                           f"action ({', '.join(actions)})")


def _group(iid: str) -> str:
    if iid == "canonical":
        return "canonical"
    if iid.startswith("NI"):
        return "noncanonical"
    if iid.startswith("P"):
        return "paraphrase"
    return "file"


class HandsTask(TaskBase):
    """Recognise the action the words name (high five or toast) and predict the hand's pose."""

    name = "hands"
    title = "Hand actions (F-PHAB layout)"
    classes = ACTIONS
    instruction_classes = (*ACTIONS, "none")
    """An evaluation file may hold words that name neither action (class none: to be refused)."""
    window = HANDS_WINDOW
    eval_seed = EVAL_SEED
    profiles = {"paper": {"lr": 1e-5, "epochs": 100}, "quick": {"lr": 1e-3, "epochs": 15}}
    model_defaults = {"input_transform": "none", "lam": 20.0}

    def __init__(self) -> None:
        self._hashes: dict[int, tuple[HandDataset, str]] = {}

    def load(self, data: str | Path) -> HandDataset:
        return load_fphab(data, self.classes)

    def data_hash(self, dataset: HandDataset) -> str:
        if id(dataset) not in self._hashes:  # hashing every joint is the slow part of a load
            self._hashes.clear()
            self._hashes[id(dataset)] = (dataset, dataset_hash(dataset))
        return self._hashes[id(dataset)][1]

    def data_summary(self, dataset: HandDataset) -> dict:
        _, skipped = usable_sequences(dataset.sequences, self.window)
        return {**dataset.summary().as_dict(), "subjects": dataset.subjects(), "skipped_short": len(skipped)}

    def folds(self, dataset: HandDataset, which: str | int | list[int] = "all") -> list[Fold]:
        """Leave one subject out: fold ``s`` trains on every other subject, tests on ``s``."""
        subjects = dataset.subjects()
        if len(subjects) < 2:
            raise LadybotError(f"leave-one-subject-out needs at least 2 subjects, found {subjects}")
        if which in ("all", None):
            chosen = list(subjects)
        else:
            chosen = [int(which)] if isinstance(which, (int, str)) else [int(f) for f in which]
        for f in chosen:
            if f not in subjects:
                raise LadybotError(f"fold {f}: subject {f} is not in the hand data (subjects: "
                                   f"{', '.join(map(str, subjects))})")
        for s in chosen:  # every fold trains on every action the task names, or no fold runs
            _check_fold_actions(leave_one_subject_out(dataset, s)[0], s, self.classes)
        return [Fold(str(s), {"test_subject": s, "train_subjects": [t for t in subjects if t != s]}) for s in chosen]

    def train_windows(self, dataset: HandDataset, fold: Fold, rng: np.random.Generator, spec: WindowSpec) -> Windows:
        train, _ = leave_one_subject_out(dataset, fold.record["test_subject"])
        seqs, _ = usable_sequences(train.sequences, spec)
        if not seqs:
            raise LadybotError(f"fold {fold.name}: no training sequence of {spec.window + spec.lookahead_max}+ frames")
        missing = missing_actions(seqs, self.classes)
        if missing:
            raise LadybotError(f"fold {fold.name}: no {' or '.join(missing)} training sequence of "
                               f"{spec.window + spec.lookahead_max}+ frames (each action needs at least one)")
        return hand_windows(seqs, self.classes, rng, spec, "sample", spec.train_stride)[0]

    def eval_windows(self, dataset: HandDataset, fold: Fold, spec: WindowSpec, sigma: float) -> tuple[Windows, dict]:
        """The fixed evaluation windows of the held-out subject (look-aheads from :data:`EVAL_SEED`)."""
        s = fold.record["test_subject"]
        _, test = leave_one_subject_out(dataset, s)
        w, n_short = hand_windows(test.sequences, self.classes, np.random.default_rng([self.eval_seed, s]), spec, "sample")
        return w, {"fold": s, "test_windows": len(w), "skipped_short": n_short}

    def n_select(self, probe: Windows) -> int:
        return probe.n_classes  # one hand: the selection head scores the action classes

    def eval_instructions(self, instructions=None, paraphrases: bool = False, **options) -> list[Instruction]:
        ins = super().eval_instructions(instructions)
        return ins + paraphrase_instructions() if paraphrases else ins

    def references(self, windows: Windows, spec: WindowSpec) -> dict:
        return hand_references(windows, self.classes)

    def summarise(self, evals: list[FoldEval], context: dict) -> dict:
        """Per-fold rows, then means ± std over folds per instruction and per Table 7 group.

        Table 7's cells average the two classes' rows (and, for "noncanonical", the NI rows)
        within a fold first, then over folds.
        """
        variant = context["variant"]
        fold_rows = [{"fold": e.meta["fold"], "variant": variant, "instruction_id": r["instruction_id"],
                      "class": r["class"], "instruction": r["instruction"], "recognition": r["success"],
                      "pose_error_mm": None if r["pose_error_m"] is None else 1000.0 * r["pose_error_m"],
                      "refused": r.get("refused", 0.0), "n": r["n"]} for e in evals for r in e.rows]
        keys = list(dict.fromkeys((r["instruction_id"], r["class"], r["instruction"]) for r in evals[0].rows))
        rows = []
        for iid, cls, text in keys:
            mine = [r for r in fold_rows if r["instruction_id"] == iid and r["class"] == cls]
            rec, rec_sd = mean_std([r["recognition"] for r in mine])
            err, err_sd = _mean_std_posed([r["pose_error_mm"] for r in mine])
            rows.append({"variant": variant, "instruction_id": iid, "class": cls, "instruction": text,
                         "recognition": rec, "pose_error_mm": err, "n": sum(r["n"] for r in mine),
                         "refused": float(np.mean([r["refused"] for r in mine])),
                         "recognition_std": rec_sd, "pose_error_mm_std": err_sd, "folds": len(mine)})
        folds = [e.meta["fold"] for e in evals]
        table7 = {}
        for g in dict.fromkeys(_group(iid) for iid, _, _ in keys):
            per_fold = [[r for r in fold_rows if r["fold"] == s and _group(r["instruction_id"]) == g] for s in folds]
            rec, rec_sd = mean_std([np.mean([r["recognition"] for r in f]) for f in per_fold])
            err, err_sd = _mean_std_posed([_mean_posed([r["pose_error_mm"] for r in f]) for f in per_fold])
            table7[g] = {"recognition": rec, "recognition_std": rec_sd, "pose_error_mm": err,
                         "pose_error_mm_std": err_sd, "rows_per_fold": len(per_fold[0])}
        control = [c for c in (other_words_control(e, self.classes) for e in evals) if c is not None]
        if control:
            rec, rec_sd = mean_std([c[0] for c in control])
            err, err_sd = mean_std([c[1] for c in control])
            table7[CONTROL] = {"recognition": rec, "recognition_std": rec_sd, "pose_error_mm": err,
                               "pose_error_mm_std": err_sd, "rows_per_fold": len(self.classes)}
        reference = {}
        for key in ("constant_velocity", "last_pose"):
            per_fold = [1000.0 * np.mean([e.references[c][f"{key}_m"] for c in self.classes]) for e in evals]
            m, sd = mean_std(per_fold)
            reference[key] = {"pose_error_mm": m, "pose_error_mm_std": sd, "per_class_mm": {
                c: float(np.mean([1000.0 * e.references[c][f"{key}_m"] for e in evals])) for c in self.classes}}
        train = context.pop("train")
        config = {**context, "epochs": train["optim"]["epochs"], "lr": train["optim"]["lr"],
                  "lam": train["model"]["lam"], "subjects": context["data_summary"]["subjects"],
                  "folds": [{k: e.meta[k] for k in ("fold", "test_windows", "skipped_short", "epochs")} for e in evals]}
        config.pop("data_summary")
        config["encoder"] = context["encoder"]["name"] if context["encoder"] else None
        return {"rows": rows, "folds": fold_rows, "table7": table7, "reference": reference, "config": config}

    def add_cli_args(self, command: str, parser) -> None:
        if command == "data":
            parser.add_argument("--subjects", type=int, default=6)
            parser.add_argument("--sequences-per-action", type=int, default=20)
            parser.add_argument("--seed", type=int, default=0)
        elif command == "train":
            parser.add_argument("--fold", default="all", help="test subject 1..6, or all (default)")
        elif command == "eval":
            parser.add_argument("--paraphrases", action="store_true", help="add paraphrases in neither table")
            parser.add_argument("--figure", help="also write Figure 4 to this PNG")

    def cli_data(self, args) -> str:
        from ladybot.data.handgen import HandGenConfig, generate_hands

        cfg = HandGenConfig(subjects=args.subjects, sequences_per_action=args.sequences_per_action, seed=args.seed)
        return str(generate_hands(cfg, args.out))

    def cli_train_options(self, args) -> dict:
        if args.fold != "all" and not (args.fold.isascii() and args.fold.isdigit()):
            raise LadybotError(f"--fold must be a subject number or all, got {args.fold!r}")
        return {"folds": args.fold if args.fold == "all" else int(args.fold)}

    def cli_eval_options(self, args) -> dict:
        if args.figure:  # refused before the evaluation runs: a folder-less, unwritable or wrong-format path
            from ladybot.io import check_output_path, figure_path

            check_output_path(figure_path(args.figure, "figure4.png"), "figure")
        return {"paraphrases": args.paraphrases}

    def cli_eval_figure(self, args, result: dict) -> str | None:
        if not args.figure:
            return None
        from ladybot.io import figure_path
        from ladybot.report.hands import figure4

        path = figure_path(args.figure, "figure4.png")  # a folder gets figure4.png; no suffix gets .png
        result["figure4"] = figure4(args.run, args.data, path, device=args.device)
        return str(path.resolve())

    reproduce_eval_options = {"paraphrases": True}

    def reproduce_data_options(self, cfg) -> dict:
        return {"fphab": cfg.fphab}

    def user_data(self, options: dict) -> str | None:
        return options.get("fphab") or None

    def generate(self, out_dir: Path, seed: int, options: dict) -> dict:
        """Generated hands (or, with ``options["fphab"]``, a summary of the user's copy)."""
        if options.get("fphab"):
            return {"source": "fphab", "path": options["fphab"], "summary": load_fphab(options["fphab"]).summary().as_dict()}
        import shutil

        from ladybot.data.fphab import ANNOTATION_DIR
        from ladybot.data.handgen import HandGenConfig, generate_hands

        tree = Path(out_dir) / ANNOTATION_DIR
        if tree.exists():  # an interrupted generation: start it again (deterministic)
            shutil.rmtree(tree)
        return {"source": "generated", "summary": generate_hands(HandGenConfig(seed=seed), out_dir).as_dict()}

    def eval_figure(self, run_dir: Path, data: str | Path, out_png: Path, device: str) -> str | None:
        from ladybot.report.hands import figure4

        figure4(run_dir, data, out_png, device=device)
        return "Figure 4"

    def aggregate(self, results: list[dict]) -> dict:
        from ladybot.report.aggregate import aggregate_hands

        return aggregate_hands(results)

    def report_section(self, results_by_variant: dict[str, dict], figure: str | None = None) -> str:
        from ladybot.report.hands import hands_report

        return hands_report(results_by_variant, figure)
