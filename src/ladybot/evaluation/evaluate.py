"""One ``evaluate(task, ...)`` for every task: each trained fold on its own test windows.

For every fold of a run: open the fold's run (task and fold checked), cut the task's fixed
evaluation windows, score every instruction (selection success, pose error) and the task's
reference predictors; the task then summarises the folds (a single fold for the table-top,
means ± std over leave-one-subject-out folds for hands).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ladybot import __version__
from ladybot.data.folds import Fold
from ladybot.errors import LadybotError
from ladybot.evaluation.metrics import score_decision
from ladybot.language.decisions import decide
from ladybot.language.grounding import BOX_CLASSES, NONE
from ladybot.language.instructions import Instruction
from ladybot.predictors.network import LoadedRun, open_run
from ladybot.training.config import check_task
from ladybot.training.loop import epochs_done
from ladybot.training.runs import CONFIG, RUN_INDEX, read_config
from ladybot.windows.base import Windows, WindowSpec, parse_noise

if TYPE_CHECKING:  # the protocol only types the argument: tasks sit above evaluation
    from ladybot.tasks.base import Task


@dataclass
class FoldEval:
    """One fold's evaluation: its windows, per-instruction scores and predictions, references."""

    fold: Fold
    windows: Windows
    rows: list[dict]  # one per instruction: class, instruction_id, instruction, success, pose_error_m, n
    predictions: dict[tuple[str, str], Any]  # (instruction id, class) -> Prediction
    references: dict
    meta: dict  # e.g. test windows, skipped sequences, epochs trained


def run_index(task: Task, run_dir: str | Path) -> dict:
    """The run's index: ``run.json`` of a multi-fold run, or what a single run's config says."""
    run_dir = Path(run_dir)
    if (run_dir / RUN_INDEX).is_file():
        index = read_config(run_dir, RUN_INDEX)
    else:
        cfg = read_config(run_dir)
        t = cfg.get("task", {})
        index = {"task": t.get("name"), "data_hash": t.get("data_hash"), "window": t.get("window"),
                 "train": cfg.get("train"), "data_summary": None, "folds": None}
    if index.get("task") != task.name:
        raise LadybotError(f"{run_dir}: not a {task.name} run (task {index.get('task')!r})")
    return index


def trained_folds(task: Task, run_dir: str | Path, dataset, index: dict) -> list[Fold]:
    """The folds of ``index`` whose run exists (all of a single-fold task's one)."""
    if index.get("folds") is None:
        return [Fold(None)]
    folds = [f for f in task.folds(dataset, list(index["folds"])) if (task.fold_dir(run_dir, f) / CONFIG).is_file()]
    if not folds:
        raise LadybotError(f"{run_dir}: no trained fold")
    return folds


def _class_index(task: Task, w, cls: str) -> int | None:
    """Column of ``cls`` in the windows' classes (None for ``none``); a table-top class the run
    cannot name (rest, for the paper's variants) is still a column of the evaluation windows."""
    if cls == NONE:
        return None
    if cls in task.classes:
        return task.classes.index(cls)
    return BOX_CLASSES.index(cls)


def evaluate(
    task: Task,
    run_dir: str | Path,
    data: str | Path,
    instructions: str | Path | list[Instruction] | None = None,
    noise: str | float | None = None,
    device: str = "auto",
    encoder_path: str | None = None,
    encoder=None,
    **options,
) -> dict:
    """The run's figures on its held-out data (``ladybot eval TASK --json`` prints this).

    instructions: a TSV ``class<TAB>text`` (ids ``file:LINE``), a list, or ``None`` for the
    task's evaluation set; noise: ``none``/``low``/``high`` or a sigma in metres (default: the
    training noise); options: task-specific (hands: ``paraphrases``).
    """
    check_task(task)
    run_dir = Path(run_dir)
    index = run_index(task, run_dir)
    task = task.for_variant((index.get("train") or {}).get("language", {}).get("variant", "bag"))
    dataset = task.load(data)
    task.check_hash(dataset, index["data_hash"], data)
    folds = trained_folds(task, run_dir, dataset, index)
    spec = WindowSpec(**index["window"])
    sigma = parse_noise(noise, spec.noise_sigma)
    ins = task.eval_instructions(instructions, **options)
    known = getattr(task, "instruction_classes", task.classes)
    for i in ins:
        if i.cls not in known:
            raise LadybotError(f"instruction {i.id}: unknown class {i.cls!r} (expected one of {', '.join(known)})")
    evals: list[FoldEval] = []
    decisions = None
    first: LoadedRun | None = None
    for fold in folds:
        fdir = task.fold_dir(run_dir, fold)
        lr = open_run(fdir, task.name, device, encoder_path, encoder if first is None else first.encoder,
                      fold_record=fold.record)
        first = first or lr
        if decisions is None:  # grounded and embedded once per instruction (refusal: grounded runs)
            decisions = decide(lr, [i.text for i in ins])
        w, meta = task.eval_windows(dataset, fold, spec, sigma)
        rows, preds = [], {}
        for i, d in zip(ins, decisions, strict=True):
            ci = _class_index(task, w, i.cls)
            row, p = score_decision(lr, w, ci, d)
            if p is not None and ci is not None:
                preds[(i.id, i.cls)] = p
            rows.append({"class": i.cls, "instruction_id": i.id, "instruction": i.text, **row})
        evals.append(FoldEval(fold, w, rows, preds, task.references(w, spec), {**meta, "epochs": epochs_done(fdir)}))
    train = first.config["train"]
    context = {
        "run": str(run_dir),
        "data": str(data),
        "data_hash": index["data_hash"],
        "variant": train["language"]["variant"],
        "profile": train["profile"],
        "seed": train["runtime"]["seed"],
        "encoder": first.config["encoder"],
        "noise_sigma_m": sigma,
        "refusal": None if first.grounder is None else {"method": first.grounder.method,
                                                         "threshold": first.grounder.threshold},
        "eval_seed": task.eval_seed,
        "window": index["window"],
        "train": train,
        "data_summary": index.get("data_summary"),
        "ladybot_version": __version__,
    }
    out = task.summarise(evals, dict(context))
    out["config"].pop("train", None)
    out["config"].pop("data_summary", None)
    return out
