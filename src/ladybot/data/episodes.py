"""Table-top episodes: three pudding boxes, one linear, one circular, one at rest.

On-disk format (readable without this package), one folder per data set:

- ``train.npz`` and ``test.npz`` with arrays
  ``positions (E, N, T, 3)`` float64 true box-centre positions in metres (frame t at t/240 s),
  ``classes (E, N)`` int8 motion class of each box (0 linear, 1 circular, 2 at rest),
  ``target_class (E,)`` int8 the class an episode's grasp targets (0 linear, 1 circular),
  ``episode_index (E,)`` and ``episode_seed (E,)`` int64,
  ``speed (E,)`` m/s of the linear box, ``omega (E,)`` signed rad/s and ``radius (E,)`` m of the
  circular box;
- ``meta.json``: the generating config, class names, units, counts and each split's content hash.

Only the instruction tells which box is meant: every episode holds one box of each kind.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from ladybot import __version__
from ladybot.data.trajectories import (
    Workspace,
    boxes_overlap,
    sample_circular,
    sample_linear,
    sample_static,
    stratified_uniform,
)
from ladybot.errors import LadybotError
from ladybot.io import hash_arrays, read_json, write_json, write_npz

MOTION_CLASSES = ("linear", "circular", "rest")
TARGET_CLASSES = ("linear", "circular")  # the classes an instruction can name
FORMAT_VERSION = 1
ARRAY_KEYS = (
    "positions", "classes", "target_class", "episode_index", "episode_seed", "speed", "omega", "radius",
)
# Physically plausible magnitudes: a table top is about a metre across (Workspace); anything
# beyond these is a unit mistake or a damaged file and would train to NaN, so it is refused.
MAX_POSITION_M = 100.0
MAX_SPEED_M_S = 100.0
MAX_OMEGA_RAD_S = 1000.0


@dataclass(frozen=True)
class TabletopDataConfig:
    """Episode generation; defaults are the paper's values (``docs/episodes.md``)."""

    episodes: int = 120
    seed: int = 0
    n_frames: int = 400
    fps: float = 240.0
    speed_range: tuple[float, float] = (0.3, 0.4)
    omega_range: tuple[float, float] = (10.0, 11.0)
    radius_range: tuple[float, float] = (0.01, 0.05)
    n_strata: int = 10
    test_every: int = 5  # episode pair p goes to test when p % test_every == test_every - 1: 4/1
    box_size: tuple[float, float, float] = (0.089, 0.110, 0.035)  # x, y, z extents (m)
    margin: float = 0.02  # centres keep this far from the workspace edge
    workspace: Workspace = field(default_factory=Workspace)

    @property
    def dt(self) -> float:
        return 1.0 / self.fps


@dataclass
class Episodes:
    """One split of episodes; see the module docstring for the arrays."""

    positions: np.ndarray
    classes: np.ndarray
    target_class: np.ndarray
    episode_index: np.ndarray
    episode_seed: np.ndarray
    speed: np.ndarray
    omega: np.ndarray
    radius: np.ndarray

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: getattr(self, k) for k in ARRAY_KEYS}

    def __len__(self) -> int:
        return int(self.positions.shape[0])

    def select(self, idx: np.ndarray) -> Episodes:
        return Episodes(**{k: v[idx] for k, v in self.arrays().items()})

    def box_of_class(self, cls: int) -> np.ndarray:
        """``(E,)`` index of the box of motion class ``cls`` in each episode."""
        return np.argmax(self.classes == cls, axis=1)


def _episode_seed(seed: int, index: int) -> int:
    return int(np.random.SeedSequence([seed, index]).generate_state(1, dtype=np.uint64)[0] >> 1)


def generate_episodes(cfg: TabletopDataConfig, progress: bool = False) -> Episodes:
    """All ``cfg.episodes`` episodes, in index order (even index: linear target)."""
    if cfg.episodes < 2:
        raise LadybotError(f"need at least 2 episodes, got {cfg.episodes}")
    rng = np.random.default_rng([cfg.seed, 0xEB])
    speeds = stratified_uniform(rng, *cfg.speed_range, cfg.episodes, cfg.n_strata)
    omegas = stratified_uniform(rng, *cfg.omega_range, cfg.episodes, cfg.n_strata)
    n, t = 3, cfg.n_frames
    out = {
        "positions": np.zeros((cfg.episodes, n, t, 3)),
        "classes": np.zeros((cfg.episodes, n), np.int8),
        "target_class": (np.arange(cfg.episodes) % 2).astype(np.int8),
        "episode_index": np.arange(cfg.episodes, dtype=np.int64),
        "episode_seed": np.zeros(cfg.episodes, np.int64),
        "speed": speeds,
        "omega": np.zeros(cfg.episodes),
        "radius": np.zeros(cfg.episodes),
    }
    for i in tqdm(range(cfg.episodes), desc="episodes", disable=not progress, leave=False):
        es = _episode_seed(cfg.seed, i)
        erng = np.random.default_rng(es)
        radius = erng.uniform(*cfg.radius_range)
        for _ in range(10_000):
            lin = sample_linear(erng, speeds[i], t, cfg.dt, cfg.workspace, cfg.margin)
            circ, omega = sample_circular(erng, omegas[i], radius, t, cfg.dt, cfg.workspace, cfg.margin)
            rest = sample_static(erng, t, cfg.workspace, cfg.margin)
            order = erng.permutation(3)  # storage order of (linear, circular, rest)
            boxes = np.empty((n, t, 3))
            boxes[order] = np.stack([lin, circ, rest])
            if not boxes_overlap(boxes, cfg.box_size[:2]):
                break
        else:
            raise LadybotError(f"episode {i}: could not place three non-overlapping boxes")
        classes = np.empty(n, np.int8)
        classes[order] = np.arange(3)
        out["positions"][i] = boxes
        out["classes"][i] = classes
        out["episode_seed"][i] = es
        out["omega"][i] = omega
        out["radius"][i] = radius
    return Episodes(**out)


def split_indices(cfg: TabletopDataConfig) -> tuple[np.ndarray, np.ndarray]:
    """Train and test episode indices: whole (linear, circular) pairs, 4 of every 5 to train.

    Episode seeds are derived from the episode index, so the two splits' seeds are disjoint
    by construction.
    """
    pair = np.arange(cfg.episodes) // 2
    test = pair % cfg.test_every == cfg.test_every - 1
    return np.flatnonzero(~test), np.flatnonzero(test)


def write_dataset(out_dir: str | Path, cfg: TabletopDataConfig, progress: bool = True) -> dict:
    """Generate, split and write a data set; returns its ``meta`` dict."""
    out_dir = Path(out_dir)
    eps = generate_episodes(cfg, progress=progress)
    train_idx, test_idx = split_indices(cfg)
    meta: dict = {
        "format": "ladybot-tabletop",
        "format_version": FORMAT_VERSION,
        "ladybot_version": __version__,
        "config": asdict(cfg),
        "motion_classes": list(MOTION_CLASSES),
        "target_classes": list(TARGET_CLASSES),
        "units": {"positions": "m", "speed": "m/s", "omega": "rad/s (signed, + = CCW)", "radius": "m"},
        "fps": cfg.fps,
        "splits": {},
    }
    for name, idx in (("train", train_idx), ("test", test_idx)):
        split = eps.select(idx)
        write_npz(out_dir / f"{name}.npz", split.arrays())
        meta["splits"][name] = {"episodes": len(split), "hash": hash_arrays(split.arrays())}
    meta["hash"] = dataset_hash(meta)
    write_json(out_dir / "meta.json", meta)
    return meta


def dataset_hash(meta: dict) -> str:
    """Content hash of a whole data set, from its splits' hashes."""
    return hash_arrays({k: np.frombuffer(v["hash"].encode(), np.uint8) for k, v in meta["splits"].items()})


def read_meta(data_dir: str | Path) -> dict:
    """``meta.json`` of a data folder, validated; its ``hash`` is recomputed from the splits'.

    A missing, malformed or foreign file, or a top-level hash that does not follow from the
    splits' hashes (edited or forged), is a clear error.
    """
    path = Path(data_dir) / "meta.json"
    if not path.is_file():
        raise LadybotError(f"{data_dir}: no meta.json (not a ladybot data folder; make one with 'ladybot data tabletop')")
    meta = read_json(path, "data set description")
    if meta.get("format") != "ladybot-tabletop":
        raise LadybotError(f"{path}: not a table-top data set (format={meta.get('format')!r})")
    fps = meta.get("fps")
    if isinstance(fps, bool) or not isinstance(fps, (int, float)) or not math.isfinite(fps) or fps <= 0:
        raise LadybotError(f"{path}: fps must be a positive number, got {fps!r}")
    splits = meta.get("splits")
    if not (isinstance(splits, dict) and splits and all(
            isinstance(v, dict) and isinstance(v.get("hash"), str) for v in splits.values())):
        raise LadybotError(f"{path}: 'splits' must map each split to its content hash")
    if meta.get("hash") != dataset_hash(meta):
        raise LadybotError(f"{path}: the data set hash does not follow from its splits' hashes (edited or forged "
                           "meta.json); regenerate the data set with 'ladybot data tabletop'")
    return meta


def load_split(data_dir: str | Path, split: str, check_hash: bool = True) -> Episodes:
    """Read and validate one split (``train`` or ``test``)."""
    if split not in ("train", "test"):
        raise LadybotError(f"unknown split {split!r} (use train or test)")
    meta = read_meta(data_dir)
    path = Path(data_dir) / f"{split}.npz"
    if not path.is_file():
        raise LadybotError(f"{path}: missing")
    try:
        with np.load(path, allow_pickle=False) as z:
            missing = [k for k in ARRAY_KEYS if k not in z.files]
            if missing:
                raise LadybotError(f"{path}: missing arrays {missing}")
            arrays = {k: z[k] for k in ARRAY_KEYS}
    except LadybotError:
        raise
    except Exception as e:  # zip or header corruption from numpy/zipfile
        raise LadybotError(f"{path}: unreadable ({type(e).__name__}: {e})") from None
    eps = Episodes(**arrays)
    validate(eps, str(path))
    if split not in meta["splits"]:
        raise LadybotError(f"{path}: split {split!r} is not described in meta.json")
    if check_hash and hash_arrays(arrays) != meta["splits"].get(split, {}).get("hash"):
        raise LadybotError(f"{path}: content does not match the hash in meta.json (file changed or corrupt)")
    return eps


def validate(eps: Episodes, where: str) -> None:
    """Type, shape, class, finiteness and magnitude checks on a split."""
    for k in ARRAY_KEYS:
        a = getattr(eps, k)
        numeric = np.issubdtype(a.dtype, np.integer) if k in ("classes", "target_class", "episode_index", "episode_seed") \
            else np.issubdtype(a.dtype, np.floating) or np.issubdtype(a.dtype, np.integer)
        if not numeric or a.dtype == np.bool_:
            raise LadybotError(f"{where}: {k} must be {'integers' if k in ARRAY_KEYS[1:5] else 'numbers'}, "
                               f"got dtype {a.dtype}")
    p = eps.positions
    if p.ndim != 4 or p.shape[-1] != 3:
        raise LadybotError(f"{where}: positions must be (E, N, T, 3), got {p.shape}")
    e, n, t, _ = p.shape
    if t < 52:
        raise LadybotError(f"{where}: episodes of {t} frames are too short (need > 51)")
    if not np.all(np.isfinite(p)):
        bad = np.argwhere(~np.isfinite(p))[0]
        raise LadybotError(f"{where}: non-finite position at episode {bad[0]}, box {bad[1]}, frame {bad[2]}")
    if np.abs(p).max(initial=0.0) > MAX_POSITION_M:
        bad = np.argwhere(np.abs(p) > MAX_POSITION_M)[0]
        raise LadybotError(f"{where}: position {p[tuple(bad)]:.3g} m at episode {bad[0]}, box {bad[1]}, frame {bad[2]} "
                           f"is not physically plausible (|x| <= {MAX_POSITION_M:g} m; metres expected)")
    if eps.classes.shape != (e, n):
        raise LadybotError(f"{where}: classes must be (E, N) = {(e, n)}, got {eps.classes.shape}")
    if eps.classes.size and (eps.classes.min() < 0 or eps.classes.max() >= len(MOTION_CLASSES)):
        raise LadybotError(f"{where}: classes must be in 0..{len(MOTION_CLASSES) - 1} ({', '.join(MOTION_CLASSES)})")
    for c in range(len(TARGET_CLASSES)):
        if np.any((eps.classes == c).sum(axis=1) != 1):
            raise LadybotError(f"{where}: every episode needs exactly one {TARGET_CLASSES[c]} box")
    for k in ARRAY_KEYS[2:]:
        if getattr(eps, k).shape != (e,):
            raise LadybotError(f"{where}: {k} must be ({e},), got {getattr(eps, k).shape}")
    if eps.target_class.size and (eps.target_class.min() < 0 or eps.target_class.max() >= len(TARGET_CLASSES)):
        raise LadybotError(f"{where}: target_class must be 0 (linear) or 1 (circular)")
    for k, hi in (("speed", MAX_SPEED_M_S), ("omega", MAX_OMEGA_RAD_S), ("radius", MAX_POSITION_M)):
        v = getattr(eps, k).astype(np.float64)
        if not np.all(np.isfinite(v)) or np.abs(v).max(initial=0.0) > hi:
            raise LadybotError(f"{where}: {k} must be finite and within +-{hi:g} (SI units)")
