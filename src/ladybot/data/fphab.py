"""F-PHAB hand poses on disk: joint order, the loader, the in-memory data set, folds.

The F-PHAB hand pose annotations live in
``ROOT/Hand_pose_annotation_v1/Subject_N/<action>/<seq>/skeleton.txt``; each row is
``t x1 y1 z1 ... x21 y21 z21`` (64 columns, millimetres, world frame, t = row index) and some
files are empty. :func:`load_fphab` reads a user's copy (the dataset may not be redistributed;
the project ships none of it); :mod:`ladybot.data.handgen` writes generated sequences in exactly
that layout, so that everything downstream runs the same on both. Inside the package joints
are in metres, shape ``(T, 21, 3)``, in the order of :data:`JOINTS`.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from ladybot.errors import LadybotError

# --------------------------------------------------------------------------- constants

JOINTS: tuple[str, ...] = (
    "Wrist", "TMCP", "IMCP", "MMCP", "RMCP", "PMCP",
    "TPIP", "TDIP", "TTIP",
    "IPIP", "IDIP", "ITIP",
    "MPIP", "MDIP", "MTIP",
    "RPIP", "RDIP", "RTIP",
    "PPIP", "PDIP", "PTIP",
)  # fmt: skip
"""F-PHAB joint order (index 0-20)."""

N_JOINTS = 21
POSE_DIM = 3 * N_JOINTS  # 63

PARENTS: tuple[int, ...] = (
    -1, 0, 0, 0, 0, 0,
    1, 6, 7,
    2, 9, 10,
    3, 12, 13,
    4, 15, 16,
    5, 18, 19,
)  # fmt: skip
"""Parent of each joint in the kinematic tree (-1 for the wrist, the root)."""

BONES: tuple[tuple[int, int], ...] = tuple((p, c) for c, p in enumerate(PARENTS) if p >= 0)
"""The 20 bones as (parent, child) joint indices."""

FINGERS: tuple[str, ...] = ("thumb", "index", "middle", "ring", "pinky")
FINGER_CHAINS: tuple[tuple[int, int, int, int], ...] = tuple(
    (1 + f, 6 + 3 * f, 7 + 3 * f, 8 + 3 * f) for f in range(5)
)
"""Per finger: (MCP, PIP, DIP, TIP) joint indices (for the thumb: CMC/TMCP, MCP, IP, tip)."""

ACTIONS: tuple[str, ...] = ("high_five", "toast_wine")
"""The actions the hand task uses, as F-PHAB names them."""

DISTRACTOR_ACTIONS: tuple[str, ...] = ("open_juice_bottle", "pour_milk")
"""Other F-PHAB actions the generator writes so that the loader's filtering is exercised."""


FPS = 30
ANNOTATION_DIR = "Hand_pose_annotation_v1"
SKELETON_FILE = "skeleton.txt"
N_COLUMNS = 1 + POSE_DIM  # 64


_SUBJECT_RE = re.compile(r"Subject_(\d+)")

# --------------------------------------------------------------------------- dataset


@dataclass(frozen=True, eq=False)
class HandSequence:
    """One hand sequence.

    joints: (T, 21, 3) float64, metres, world frame, F-PHAB joint order.
    """

    subject: int
    action: str
    name: str
    joints: np.ndarray
    path: str = ""

    @property
    def n_frames(self) -> int:
        return int(self.joints.shape[0])


@dataclass(frozen=True)
class HandSummary:
    """What a read (or a generation) holds: subjects, sequences and frames per action."""

    root: str
    subjects: tuple[int, ...]
    sequences: dict[str, int]
    frames: dict[str, int]
    sequences_per_subject: dict[int, int]
    skipped_empty: int = 0
    skipped_short: int = 0
    min_frames: int = 0

    def as_dict(self) -> dict:
        """JSON-ready dict (subject keys as strings)."""
        d = asdict(self)
        d["subjects"] = list(self.subjects)
        d["sequences_per_subject"] = {str(k): v for k, v in self.sequences_per_subject.items()}
        return d

    def __str__(self) -> str:
        subj = ", ".join(str(s) for s in self.subjects)
        lines = [f"hands at {self.root}: {len(self.subjects)} subjects ({subj})"]
        for a in self.sequences:
            lines.append(f"  {a}: {self.sequences[a]} sequences, {self.frames[a]} frames")
        short = f"shorter than {self.min_frames} frames" if self.min_frames else "too short"
        lines.append(f"  skipped: {self.skipped_empty} empty files, {self.skipped_short} {short}")
        return "\n".join(lines)


@dataclass(frozen=True)
class HandDataset:
    """Hand sequences read from an F-PHAB tree.

    ``skipped_empty`` / ``skipped_short`` count what the read that produced this dataset
    skipped (subsets made by :meth:`subset` keep the counts of that read).
    """

    sequences: list[HandSequence]
    actions: tuple[str, ...] = ACTIONS
    root: str = ""
    skipped_empty: int = 0
    skipped_short: int = 0
    min_frames: int = 0

    def __len__(self) -> int:
        return len(self.sequences)

    def subjects(self) -> list[int]:
        """Sorted subject ids present."""
        return sorted({s.subject for s in self.sequences})

    def subset(self, subjects: list[int] | tuple[int, ...] | set[int]) -> HandDataset:
        """The sequences of the given subjects (same order as here)."""
        keep = set(subjects)
        return HandDataset(
            sequences=[s for s in self.sequences if s.subject in keep],
            actions=self.actions,
            root=self.root,
            skipped_empty=self.skipped_empty,
            skipped_short=self.skipped_short,
            min_frames=self.min_frames,
        )

    def summary(self) -> HandSummary:
        seqs = {a: 0 for a in self.actions}
        frames = {a: 0 for a in self.actions}
        per_subject: dict[int, int] = {}
        for s in self.sequences:
            seqs[s.action] = seqs.get(s.action, 0) + 1
            frames[s.action] = frames.get(s.action, 0) + s.n_frames
            per_subject[s.subject] = per_subject.get(s.subject, 0) + 1
        return HandSummary(
            root=self.root,
            subjects=tuple(self.subjects()),
            sequences=seqs,
            frames=frames,
            sequences_per_subject=dict(sorted(per_subject.items())),
            skipped_empty=self.skipped_empty,
            skipped_short=self.skipped_short,
            min_frames=self.min_frames,
        )


def _natural_key(name: str) -> tuple:
    return tuple(int(p) if p.isdigit() else p for p in re.split(r"(\d+)", name))


def find_fphab_tree(root: str | Path) -> Path:
    """The ``Hand_pose_annotation_v1`` folder for ``root`` (that folder or its parent)."""
    p = Path(root)
    if not p.exists():
        raise LadybotError(f"hand data path does not exist: {p}")
    if not p.is_dir():
        raise LadybotError(f"hand data path is not a folder: {p}")
    tree = p / ANNOTATION_DIR if (p / ANNOTATION_DIR).is_dir() else p
    if not any(d.is_dir() and _SUBJECT_RE.fullmatch(d.name) for d in tree.iterdir()):
        raise LadybotError(
            f"not an F-PHAB tree: {p} (expected {ANNOTATION_DIR}/Subject_N/<action>/<seq>/"
            f"{SKELETON_FILE})"
        )
    return tree


MAX_JOINT_MM = 10_000.0  # 10 m from the camera: far beyond any hand F-PHAB could record


def read_skeleton(path: str | Path) -> np.ndarray:
    """Parse one ``skeleton.txt``: (T, 21, 3) float64 in metres; T = 0 for an empty file.

    Raises LadybotError on a row without 64 columns, text that is not a number, NaN or inf, or
    a coordinate beyond :data:`MAX_JOINT_MM` (not a hand seen by a camera: a unit mistake or a
    damaged file, which would train to NaN).
    """
    path = Path(path)
    try:
        text = path.read_bytes().decode("utf-8-sig", errors="replace")
    except OSError as e:
        raise LadybotError(f"{path}: cannot read ({e.strerror or e})") from None
    lines = [ln for ln in text.splitlines() if ln.strip()]
    if not lines:
        return np.zeros((0, N_JOINTS, 3))
    for i, ln in enumerate(lines):
        n = len(ln.split())
        if n != N_COLUMNS:
            raise LadybotError(
                f"{path}: row {i + 1} has {n} columns, expected {N_COLUMNS} (t and 21 x y z)"
            )
    try:
        values = np.array(" ".join(lines).split(), dtype=np.float64).reshape(-1, N_COLUMNS)
    except ValueError as e:
        raise LadybotError(f"{path}: not a table of numbers ({e})") from e
    joints = values[:, 1:].reshape(-1, N_JOINTS, 3)
    bad = ~np.isfinite(joints)
    if bad.any():
        row = int(np.argwhere(bad)[0][0])
        raise LadybotError(f"{path}: NaN or infinite joint coordinates (first at row {row + 1})")
    big = np.abs(joints) > MAX_JOINT_MM
    if big.any():
        row = int(np.argwhere(big)[0][0])
        raise LadybotError(f"{path}: joint coordinate beyond {MAX_JOINT_MM:g} mm at row {row + 1} "
                           "(not physically plausible; F-PHAB stores millimetres)")
    return joints / 1000.0


def load_fphab(
    root: str | Path,
    actions: tuple[str, ...] | list[str] = ACTIONS,
    min_frames: int = 0,
) -> HandDataset:
    """Read the requested actions of an F-PHAB tree (real or generated).

    root: the folder holding ``Hand_pose_annotation_v1`` or that folder itself. Empty files and
    sequences with fewer than ``min_frames`` frames are skipped and counted. Sequences come
    sorted by subject, then by the order of ``actions``, then by sequence name.
    """
    actions = tuple(dict.fromkeys(actions))
    if not actions or not all(isinstance(a, str) and a for a in actions):
        raise LadybotError(f"no actions requested (got {actions!r})")
    if min_frames < 0:
        raise LadybotError(f"min_frames must be >= 0, got {min_frames}")
    tree = find_fphab_tree(root)
    subject_dirs = sorted(
        (int(m.group(1)), d)
        for d in tree.iterdir()
        if d.is_dir() and (m := _SUBJECT_RE.fullmatch(d.name))
    )
    found: set[str] = set()
    sequences: list[HandSequence] = []
    n_empty = n_short = n_action_dirs = 0
    for subject, sdir in subject_dirs:
        found.update(d.name for d in sdir.iterdir() if d.is_dir())
        for action in actions:
            adir = sdir / action
            if not adir.is_dir():
                continue
            n_action_dirs += 1
            for qdir in sorted((d for d in adir.iterdir() if d.is_dir()),
                               key=lambda d: _natural_key(d.name)):
                f = qdir / SKELETON_FILE
                if not f.is_file():
                    continue
                joints = read_skeleton(f)
                if joints.shape[0] == 0:
                    n_empty += 1
                    continue
                if joints.shape[0] < min_frames:
                    n_short += 1
                    continue
                sequences.append(HandSequence(subject, action, qdir.name, joints, str(f)))
    if n_action_dirs == 0:
        have = ", ".join(sorted(found)[:6]) + (", ..." if len(found) > 6 else "")
        raise LadybotError(
            f"none of the requested actions ({', '.join(actions)}) in {tree} "
            f"(found: {have or 'no action folders'})"
        )
    if not sequences:
        raise LadybotError(
            f"no usable {', '.join(actions)} sequences in {tree}: {n_empty} empty files, "
            f"{n_short} shorter than {min_frames} frames"
        )
    counts = {a: sum(s.action == a for s in sequences) for a in actions}
    missing = [a for a, n in counts.items() if n == 0]
    if missing:  # a task trained on fewer actions than it names would score the missing one as never seen
        raise LadybotError(
            f"{tree}: no usable {' or '.join(missing)} sequence (every requested action needs at least one; "
            f"found {', '.join(f'{a} {n}' for a, n in counts.items())})"
        )
    return HandDataset(sequences, actions, str(tree), n_empty, n_short, min_frames)


def missing_actions(sequences: Sequence[HandSequence], actions: Sequence[str]) -> list[str]:
    """The ``actions`` no sequence of ``sequences`` shows, in their order."""
    have = {s.action for s in sequences}
    return [a for a in actions if a not in have]


def leave_one_subject_out(
    dataset: HandDataset, test_subject: int
) -> tuple[HandDataset, HandDataset]:
    """(train, test): test holds exactly ``test_subject``'s sequences, train all the others."""
    subjects = dataset.subjects()
    if test_subject not in subjects:
        raise LadybotError(
            f"subject {test_subject} is not in the hand data (subjects: "
            f"{', '.join(map(str, subjects))})"
        )
    train = dataset.subset([s for s in subjects if s != test_subject])
    if len(train) == 0:
        raise LadybotError(f"leave-one-subject-out needs another subject than {test_subject}")
    return train, dataset.subset([test_subject])
