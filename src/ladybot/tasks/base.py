"""The Task protocol and the ``TASKS`` registry: what the trainer, evaluator, CLI, pipeline and
report need to know about a learning task, and nothing more.

A task turns a data folder into folds of training and evaluation windows, names the classes an
instruction can mean, owns its window spec, profiles and model defaults, knows its reference
predictors and writes its report section. Everything else (the training loop, checkpoints,
inference, metrics, the job graph) is shared. Adding a task is one module with a
:class:`TaskBase` subclass and one :func:`register_task` call (see ``docs/architecture.md``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np

from ladybot.data.folds import Fold
from ladybot.errors import LadybotError
from ladybot.evaluation.evaluate import FoldEval
from ladybot.language.instructions import Instruction, InstructionBags, load_bags, read_instruction_file
from ladybot.windows.base import Windows, WindowSpec

__all__ = ["TASKS", "Fold", "FoldEval", "Task", "TaskBase", "get_task", "register_task"]


@runtime_checkable
class Task(Protocol):
    """What a learning task supplies (see :class:`TaskBase` for the defaults)."""

    name: str
    classes: tuple[str, ...]
    window: WindowSpec
    eval_seed: int
    profiles: dict[str, dict]
    model_defaults: dict

    def load(self, data: str | Path) -> Any: ...

    def data_hash(self, dataset: Any) -> str: ...

    def folds(self, dataset: Any, which: str | int | list[int] = "all") -> list[Fold]: ...

    def train_windows(self, dataset: Any, fold: Fold, rng: np.random.Generator, spec: WindowSpec) -> Windows: ...

    def eval_windows(self, dataset: Any, fold: Fold, spec: WindowSpec, sigma: float) -> tuple[Windows, dict]: ...

    def n_select(self, probe: Windows) -> int: ...

    def references(self, windows: Windows, spec: WindowSpec) -> dict: ...

    def summarise(self, evals: list[FoldEval], context: dict) -> dict: ...

    def report_section(self, results_by_variant: dict[str, dict], figure: str | None = None) -> str: ...


class TaskBase:
    """Defaults for a task: one fold, selection over input slots, bags from the package table."""

    name: str = ""
    title: str = ""
    classes: tuple[str, ...] = ()
    window: WindowSpec
    eval_seed: int = 0
    profiles: dict[str, dict] = {"paper": {}, "quick": {}}
    model_defaults: dict = {}
    variants: tuple[str, ...] = ("bag", "no-bag", "no-language")
    """Training variants the task offers (the paper's three by default)."""
    default_variant: str = "bag"
    recommended_arch: dict[str, str] = {}
    """Variant -> the network a plain ``ladybot train`` uses for it when ``--predictor`` is not
    given (variants not listed get the config's default, the paper's ``mlp``)."""

    def for_variant(self, variant: str) -> TaskBase:
        """The task as a variant sees it (default: the same for every variant)."""
        return self

    def prepare_run(self, run_dir: Path, encoder, language=None) -> dict:
        """Anything a variant fits beside the network before training (saved in the run folder);
        returns what the run's ``config.json`` records of it under ``task``. ``language``: the
        run's ``LanguageConfig`` (None: its defaults)."""
        return {}

    # ------------------------------------------------------------------ data and folds
    def load(self, data: str | Path) -> Any:
        raise NotImplementedError

    def data_hash(self, dataset: Any) -> str:
        return dataset.hash

    def check_hash(self, dataset: Any, expected: str, data: str | Path) -> None:
        """The one data guard: refuse data that differs from the data a run was trained on."""
        got = self.data_hash(dataset)
        if got != expected:
            raise LadybotError(
                f"{data}: data content hash {got[:12]} differs from the data the run was trained on "
                f"({expected[:12]}); its test split may hold the run's training episodes"
            )

    def folds(self, dataset: Any, which: str | int | list[int] = "all") -> list[Fold]:
        if which not in ("all", None):
            raise LadybotError(f"the {self.name} task has a single train/test split (no --fold)")
        return [Fold(None)]

    def data_summary(self, dataset: Any) -> dict:
        """What a run index records about the data set (counts, subjects, ...)."""
        return {}

    def fold_dir(self, run_dir: str | Path, fold: Fold) -> Path:
        return Path(run_dir) if fold.name is None else Path(run_dir) / f"fold-{fold.name}"

    # ------------------------------------------------------------------ windows and model
    def train_windows(self, dataset: Any, fold: Fold, rng: np.random.Generator, spec: WindowSpec) -> Windows:
        raise NotImplementedError

    def eval_windows(self, dataset: Any, fold: Fold, spec: WindowSpec, sigma: float) -> tuple[Windows, dict]:
        raise NotImplementedError

    def n_select(self, probe: Windows) -> int:
        """Selection-head outputs: one per input slot (override to score classes instead)."""
        return int(probe.x.shape[1])

    # ------------------------------------------------------------------ language
    def bags(self, bag_file: str | Path | None = None) -> InstructionBags:
        from ladybot.language.instructions import read_bag_file

        bags = load_bags(self.name)
        return read_bag_file(bag_file, bags) if bag_file is not None else bags

    def eval_instructions(self, instructions: str | Path | list[Instruction] | None = None, **options) -> list[Instruction]:
        """``None``: the task's evaluation set; a TSV path; or a list of instructions."""
        if instructions is None:
            return self.bags().evaluation_set()
        if isinstance(instructions, (str, Path)):
            return read_instruction_file(instructions, getattr(self, "instruction_classes", self.classes))
        return list(instructions)

    # ------------------------------------------------------------------ command line
    def add_cli_args(self, command: str, parser) -> None:
        """The task's own flags of ``ladybot data|train|eval TASK`` (``command`` says which)."""

    def cli_data(self, args) -> str:
        """Run ``ladybot data TASK``; returns the line to print."""
        raise LadybotError(f"the {self.name} task has no data generator")

    def cli_train_options(self, args) -> dict:
        """Keyword arguments of :func:`ladybot.training.loop.train` from the task's flags."""
        return {}

    def cli_eval_options(self, args) -> dict:
        """Keyword arguments of :func:`ladybot.evaluation.evaluate.evaluate` from the task's flags."""
        return {}

    def cli_eval_figure(self, args, result: dict) -> str | None:
        """Draw the figure the eval flags ask for (path for the report, or ``None``)."""
        return None

    def summary_text(self, result: dict, report: str) -> str:
        """What ``ladybot eval TASK`` prints without ``--json``."""
        return report

    # ------------------------------------------------------------------ reproduction
    reproduce_eval_options: dict = {}
    """Extra options of the reproduction's evaluation stage (hands: ``paraphrases``)."""

    def reproduce_data_options(self, cfg: Any) -> dict:
        """The data stage's options from a :class:`~ladybot.pipeline.stages.ReproduceConfig`."""
        return {}

    def user_data(self, options: dict) -> str | None:
        """A user's data folder the options name instead of generated data (``None``: generate)."""
        return None

    def generate(self, out_dir: Path, seed: int, options: dict) -> dict:
        """Write the data set of ``seed`` into ``out_dir`` (the reproduction's data stage);
        returns a plain-JSON summary. ``options`` come from the reproduction's config."""
        raise NotImplementedError(f"the {self.name} task cannot generate data")

    def eval_figure(self, run_dir: Path, data: str | Path, out_png: Path, device: str) -> str | None:
        """Draw the task's figure of a run into ``out_png`` (``None``: the task has none)."""
        return None

    def aggregate(self, results: list[dict]) -> dict:
        """One variant's evaluation results over seeds (the first when there is one)."""
        return results[0]

    # ------------------------------------------------------------------ evaluation and report
    def references(self, windows: Windows, spec: WindowSpec) -> dict:
        return {}

    def summarise(self, evals: list[FoldEval], context: dict) -> dict:
        """Default: the rows of a single fold with the context as ``config``."""
        e = evals[0]
        return {"rows": e.rows, "reference": e.references, "config": context}

    def report_section(self, results_by_variant: dict[str, dict], figure: str | None = None) -> str:
        return ""


TASKS: dict[str, Task] = {}
"""Registered tasks by name (``ladybot.tasks`` registers the table-top and hand tasks)."""


def register_task(task: Task) -> Task:
    """Add ``task`` to :data:`TASKS` (a name already taken is an error, not a silent swap)."""
    if not task.name:
        raise ValueError("a task needs a name")
    if task.name in TASKS and TASKS[task.name] is not task:
        raise ValueError(f"task {task.name!r} is already registered")
    TASKS[task.name] = task
    return task


def get_task(name: str | Task) -> Task:
    """The registered task ``name`` (a task object passes through)."""
    if not isinstance(name, str):
        return name
    if name not in TASKS:
        raise LadybotError(f"unknown task {name!r} (choose from {', '.join(TASKS)})")
    return TASKS[name]
