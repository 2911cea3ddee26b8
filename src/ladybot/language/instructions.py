"""Instruction bags (the paper's Tables 1 and 6) and user instruction files.

The package data file ``language/instructions.tsv`` holds, per task and class, the canonical
instruction, the rest of the training bag and the held-out noncanonical instructions NI 1..n
in the paper's order. A user file is TSV ``class<TAB>text`` with ``#`` comments.
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib import resources
from pathlib import Path

from ladybot.errors import LadybotError


@dataclass(frozen=True)
class Instruction:
    """One instruction naming class ``cls``; ``id`` is ``canonical``, ``NI<i>`` or ``file:LINE``."""

    cls: str
    text: str
    id: str


@dataclass(frozen=True)
class InstructionBags:
    """A task's bags: ``train[c]`` starts with the canonical instruction of class ``c``."""

    task: str
    classes: tuple[str, ...]
    canonical: dict[str, str]
    train: dict[str, tuple[str, ...]]
    test: dict[str, tuple[str, ...]]

    def evaluation_set(self) -> list[Instruction]:
        """Canonical then NI 1..n, class by class (the columns of Tables 2, 4, 7); "NI" is the
        paper's name for a held-out *noncanonical instruction* (role ``test``, id ``NI<i>``)."""
        out = []
        for c in self.classes:
            out.append(Instruction(c, self.canonical[c], "canonical"))
            out += [Instruction(c, t, f"NI{i}") for i, t in enumerate(self.test[c], start=1)]
        return out

    def all_texts(self) -> list[str]:
        seen: dict[str, None] = {}
        for c in self.classes:
            for t in (*self.train[c], *self.test[c]):
                seen.setdefault(t, None)
        return list(seen)


def _clean(text: str, where: str) -> str:
    text = " ".join(text.split())
    if not text:
        raise LadybotError(f"{where}: empty instruction")
    return text


def load_bags(task: str, path: str | Path | None = None) -> InstructionBags:
    """The bags of ``task`` (``tabletop`` or ``hands``) from the packaged table or ``path``.

    ``path`` is a TSV ``task<TAB>class<TAB>role<TAB>text`` with role canonical/train/test.
    """
    if path is None:
        raw = resources.files("ladybot").joinpath("language/instructions.tsv").read_text("utf-8")
        where = "ladybot/language/instructions.tsv"
    else:
        raw, where = _read(path), str(path)
    classes: list[str] = []
    canonical: dict[str, str] = {}
    train: dict[str, list[str]] = {}
    test: dict[str, list[str]] = {}
    for n, line in enumerate(raw.splitlines(), start=1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        parts = line.split("\t")
        if len(parts) != 4:
            raise LadybotError(f"{where}:{n}: expected task<TAB>class<TAB>role<TAB>text, got {len(parts)} fields")
        t, c, role, text = (p.strip() for p in parts)
        if t != task:
            continue
        text = _clean(text, f"{where}:{n}")
        if c not in classes:
            classes.append(c)
            train[c], test[c] = [], []
        if role == "canonical":
            if c in canonical:
                raise LadybotError(f"{where}:{n}: class {c!r} has two canonical instructions")
            canonical[c] = text
        elif role == "train":
            train[c].append(text)
        elif role == "test":
            test[c].append(text)
        else:
            raise LadybotError(f"{where}:{n}: unknown role {role!r} (canonical, train or test)")
    if not classes:
        raise LadybotError(f"{where}: no instructions for task {task!r}")
    for c in classes:
        if c not in canonical:
            raise LadybotError(f"{where}: class {c!r} has no canonical instruction")
    return InstructionBags(
        task=task,
        classes=tuple(classes),
        canonical=canonical,
        train={c: (canonical[c], *train[c]) for c in classes},
        test={c: tuple(test[c]) for c in classes},
    )


def _read(path: str | Path) -> str:
    p = Path(path)
    if not p.is_file():
        raise LadybotError(f"{path}: instruction file not found")
    try:
        return p.read_bytes().decode("utf-8-sig")  # a BOM (Windows editors) is not part of the first class
    except UnicodeDecodeError:
        raise LadybotError(f"{path}: not UTF-8 text") from None


def read_instruction_file(path: str | Path, classes: tuple[str, ...]) -> list[Instruction]:
    """A user's TSV ``class<TAB>text`` (``#`` comments); ids are ``file:LINE``."""
    out = []
    for n, line in enumerate(_read(path).splitlines(), start=1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        if "\t" not in line:
            raise LadybotError(f"{path}:{n}: expected class<TAB>text")
        c, text = (p.strip() for p in line.split("\t", 1))
        if c not in classes:
            raise LadybotError(f"{path}:{n}: unknown class {c!r} (expected one of {', '.join(classes)})")
        out.append(Instruction(c, _clean(text, f"{path}:{n}"), f"file:{n}"))
    if not out:
        raise LadybotError(f"{path}: no instructions in file")
    return out


def read_bag_file(path: str | Path, base: InstructionBags) -> InstructionBags:
    """A user's training bag (TSV ``class<TAB>text``), replacing the packaged bag.

    The first line of each class is taken as that class's canonical instruction.
    """
    lines = read_instruction_file(path, base.classes)
    train: dict[str, list[str]] = {c: [] for c in base.classes}
    for ins in lines:
        train[ins.cls].append(ins.text)
    missing = [c for c, v in train.items() if not v]
    if missing:
        raise LadybotError(f"{path}: no training instruction for class(es) {', '.join(missing)}")
    return InstructionBags(
        task=base.task,
        classes=base.classes,
        canonical={c: v[0] for c, v in train.items()},
        train={c: tuple(v) for c, v in train.items()},
        test=base.test,
    )
