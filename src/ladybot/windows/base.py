"""The task-neutral window batch and the one window spec every task fills in.

A :class:`Windows` batch is task-neutral, so the table-top and the hand task share the model,
the trainer and the metrics. ``B`` windows, ``N`` input slots (boxes, or 1 hand), ``W`` frames,
``D`` pose components (3 for a box, 63 for a hand), ``C`` classes an instruction can name.
How a task cuts its windows lives beside it: :mod:`ladybot.windows.tabletop`,
:mod:`ladybot.windows.hands`.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields

import numpy as np

from ladybot.errors import LadybotError


@dataclass
class Windows:
    """A batch of windows; see the module docstring for the letters."""

    x: np.ndarray  # (B, N, W, D) float32 relative pose input
    lookahead_s: np.ndarray  # (B,) float32 look-ahead time in seconds
    valid: np.ndarray  # (B, C) bool: class c may be named for this window
    label: np.ndarray  # (B, C) int64: input slot the selection head must pick when c is named
    target: np.ndarray  # (B, C, D) float32: pose-head target (metres, relative to anchor)
    future: np.ndarray  # (B, C, D) float64: true absolute future pose of the named thing
    anchor: np.ndarray  # (B, A, D) float64: absolute = anchor[slot] + predicted offset
    episode: np.ndarray  # (B,) int64 index into the source split
    frame: np.ndarray  # (B,) int64 current frame k
    lookahead: np.ndarray  # (B,) int64 look-ahead L in frames
    observed: np.ndarray | None = None  # (B, N, W+1, 3) observed positions (references)

    def __len__(self) -> int:
        return int(self.x.shape[0])

    @property
    def n_classes(self) -> int:
        return int(self.valid.shape[1])

    def take(self, idx: np.ndarray) -> Windows:
        """Sub-batch (all per-window arrays indexed by ``idx``)."""
        kw = {}
        for f in fields(self):
            v = getattr(self, f.name)
            kw[f.name] = None if v is None else v[idx]
        return Windows(**kw)

    def anchor_for(self, slot: np.ndarray) -> np.ndarray:
        """``(B, D)`` anchor of the chosen input slot (the only one when A == 1)."""
        if self.anchor.shape[1] == 1:
            return self.anchor[:, 0]
        return self.anchor[np.arange(len(self)), slot]


@dataclass(frozen=True)
class WindowSpec:
    """Window geometry and noise of a task (frames at ``fps``); the presets below are the paper's.

    window: input frames per slot (``W``); lookahead_min/max: look-ahead range ``L`` in frames,
    inclusive; noise_sigma: training pose noise [m, standard deviation per axis and frame];
    train_stride: training windows at every ``train_stride``-th current frame (random phase);
    lookahead_sampling: how the table-top draws ``(k, L)`` (:func:`ladybot.windows.tabletop.sample_frames`):
    ``uniform`` (default, ``L`` uniform for every window) or ``capped`` (the older protocol,
    ``L`` capped by the frames left after ``k``); the hand windows do not read it;
    train_noise_levels: when given, each training window's noise sigma [m] is drawn uniformly from
    these levels instead of ``noise_sigma`` (evaluation keeps ``noise_sigma`` as its default), so
    a model meets clean and noisy observations alike; empty (the paper's protocol) by default.
    """

    window: int
    lookahead_min: int
    lookahead_max: int
    fps: float
    noise_sigma: float = 0.0
    train_stride: int = 1
    lookahead_sampling: str = "uniform"
    train_noise_levels: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "train_noise_levels", tuple(float(x) for x in self.train_noise_levels))
        if not all(np.isfinite(x) and x >= 0 for x in self.train_noise_levels):
            raise LadybotError(f"training noise levels must be finite sigmas >= 0, got {self.train_noise_levels}")
        if self.window < 1 or self.lookahead_min < 1 or self.lookahead_max < self.lookahead_min:
            raise LadybotError(f"bad window geometry: {self}")
        if self.train_stride < 1 or not self.fps > 0 or not self.noise_sigma >= 0:
            raise LadybotError(f"bad window settings: {self}")
        if self.lookahead_sampling not in LOOKAHEAD_SAMPLING:
            raise LadybotError(f"look-ahead sampling must be one of {', '.join(LOOKAHEAD_SAMPLING)}, "
                               f"got {self.lookahead_sampling!r}")

    def to_dict(self) -> dict:
        """The spec as JSON values; ``train_noise_levels`` only when set, so the runs of the
        paper's protocol record (and resume from) the same window as before it existed."""
        d = asdict(self)
        d["train_noise_levels"] = list(self.train_noise_levels)
        if not self.train_noise_levels:
            del d["train_noise_levels"]
        return d

    @property
    def max_lookahead_s(self) -> float:
        """The longest trained look-ahead [s]."""
        return self.lookahead_max / self.fps

    @property
    def min_lookahead_s(self) -> float:
        """The shortest trained look-ahead [s]."""
        return self.lookahead_min / self.fps


LOOKAHEAD_SAMPLING = ("uniform", "capped")
"""Table-top look-ahead protocols (see :class:`WindowSpec`)."""

TABLETOP_WINDOW = WindowSpec(window=50, lookahead_min=1, lookahead_max=150, fps=240.0, noise_sigma=0.01)
"""Table-top: 50 increments (51 observed frames, 0.21 s at 240 Hz), L in 1..150 frames, sigma 1 cm."""
HANDS_WINDOW = WindowSpec(window=20, lookahead_min=1, lookahead_max=31, fps=30.0)
"""Hands: 20 poses (2/3 s at 30 fps), L in 1..31 frames, no added noise."""


NOISE_LEVELS = {"none": 0.0, "low": 0.001, "high": 0.01}
"""The paper's pose-noise conditions: standard deviation per axis and frame [m]."""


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
