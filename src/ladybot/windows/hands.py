"""Hand windows: W poses relative to the wrist at the current frame, look-ahead targets.

Reading (``docs/windows.md``). For a sequence of ``T`` frames and current frame ``k``
(0-based), the input is the ``W`` poses ``joints[k-W+1..k]`` relative to the reference
``ref = joints[k, wrist]`` (metres), shape ``(N=1, W, D=63)``; the look-ahead is ``L`` frames
(fed as ``L / fps`` s); the target is ``joints[k+L] - ref`` (63,). ``k >= W-1`` and
``k + L <= T - 1``. Sequences shorter than ``W + lookahead_max`` frames are skipped and counted.
A window comes with its own action's instruction only: ``valid[b, c]`` is true for the
window's action, ``label[:, c] = c`` (the selection head scores the C action classes),
``anchor (B, 1, 63)`` is the reference wrist tiled over the 21 joints so that the absolute
pose is ``anchor + offset``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ladybot.data.fphab import N_JOINTS, POSE_DIM, HandSequence
from ladybot.errors import LadybotError
from ladybot.windows.base import HANDS_WINDOW, Windows, WindowSpec


def min_frames(spec: WindowSpec) -> int:
    """Fewest frames a sequence needs (one window with the longest look-ahead)."""
    return spec.window + spec.lookahead_max


def window_pairs(
    n_frames: int,
    window: int,
    lookaheads: tuple[int, int],
    stride: int = 1,
) -> tuple[np.ndarray, np.ndarray]:
    """All valid (k, L): k = window-1, window-1+stride, ...; L in the inclusive range; k+L <= T-1.

    Returns ks (B,), Ls (B,) int64 (empty when the sequence is too short).
    """
    lo, hi = lookaheads
    if window < 1 or lo < 1 or hi < lo or stride < 1:
        raise LadybotError(f"bad window settings: window={window}, lookaheads={lookaheads}, "
                           f"stride={stride}")
    k = np.arange(window - 1, n_frames, stride)
    L = np.arange(lo, hi + 1)
    kk, LL = np.meshgrid(k, L, indexing="ij")
    ok = kk + LL <= n_frames - 1
    return kk[ok].astype(np.int64), LL[ok].astype(np.int64)


def hand_window_batch(
    joints: np.ndarray, ks: np.ndarray, Ls: np.ndarray, window: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Windows and targets relative to the reference = wrist at the window's last frame.

    joints: (T, 21, 3); ks: (B,) last window frame (k >= window-1); Ls: (B,) look-ahead
    (L >= 1, k+L <= T-1). Returns x (B, window, 63) = joints[k-window+1..k] - ref,
    target (B, 63) = joints[k+L] - ref, ref (B, 3) = joints[k, 0]; 63 = (joint, xyz) row-major.
    """
    joints = np.asarray(joints)
    if joints.ndim != 3 or joints.shape[1:] != (N_JOINTS, 3):
        raise LadybotError(f"hand joints must have shape (T, 21, 3), got {joints.shape}")
    ks = np.asarray(ks, dtype=np.int64).reshape(-1)
    Ls = np.asarray(Ls, dtype=np.int64).reshape(-1)
    if ks.shape != Ls.shape:
        raise LadybotError(f"ks and Ls differ in length: {ks.shape[0]} vs {Ls.shape[0]}")
    T = joints.shape[0]
    if ks.size and (ks.min() < window - 1 or (ks + Ls).max() > T - 1 or Ls.min() < 1):
        raise LadybotError(
            f"hand window out of range: need k >= {window - 1}, L >= 1, k + L <= {T - 1} "
            f"(T = {T} frames)"
        )
    ref = joints[ks, 0]  # (B, 3)
    idx = ks[:, None] + np.arange(1 - window, 1)[None, :]  # (B, window)
    x = (joints[idx] - ref[:, None, None, :]).reshape(ks.size, window, POSE_DIM)
    target = (joints[ks + Ls] - ref[:, None, :]).reshape(ks.size, POSE_DIM)
    return x, target, ref


def hand_window(
    joints: np.ndarray, k: int, lookahead: int, window: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Single-window version of :func:`hand_window_batch`: (window, 63), (63,), (3,)."""
    x, target, ref = hand_window_batch(joints, np.array([k]), np.array([lookahead]), window)
    return x[0], target[0], ref[0]


def to_absolute(pose: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """Relative pose (..., 63) + reference (..., 3) -> absolute joints (..., 21, 3)."""
    pose = np.asarray(pose)
    return pose.reshape(pose.shape[:-1] + (N_JOINTS, 3)) + np.asarray(ref)[..., None, :]


def usable_sequences(
    sequences: Sequence[HandSequence], wcfg: WindowSpec
) -> tuple[list[HandSequence], list[HandSequence]]:
    """(kept, skipped): sequences with at least ``min_frames(wcfg)`` frames, and the others.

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
        (kept if j.shape[0] >= min_frames(wcfg) else skipped).append(s)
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
    wcfg: WindowSpec = HANDS_WINDOW,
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
    classes = tuple(classes)
    lo, hi = wcfg.lookahead_min, wcfg.lookahead_max
    kept, skipped = usable_sequences(sequences, wcfg)
    if not kept:
        raise LadybotError(
            f"no hand sequence has the {min_frames(wcfg)} frames a window needs "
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
