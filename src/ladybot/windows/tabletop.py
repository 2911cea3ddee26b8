"""Table-top windows: relative pose increments of every box, look-ahead targets, box order.

Reading (``docs/windows.md``), frames 0-based, current frame k: the input is
``p_obs[k-W+1..k] - p_obs[k-W..k-1]`` per box (observed = true + N(0, sigma)), ``k >= W`` and
``k + L <= T - 1``, look-ahead ``L`` in 1..150 frames fed in seconds; the target is the true
position at ``k + L`` minus the observed position at ``k`` of the named box; box order is
shuffled per window.

Look-ahead protocol (``WindowSpec.lookahead_sampling``): ``uniform`` (default) draws ``L``
uniformly on ``lookahead_min..lookahead_max`` for every window and then ``k`` uniformly on the
frames that leave room for it, so ``L`` is exactly uniform (mean 75.5 frames for 1..150).
``capped`` is the older protocol: every ``k`` once, ``L ~ U{1..min(150, T-1-k)}``; late frames
get a shorter range, so with ``T = 400`` 42.7 % of windows are capped and the mean is about 60.
"""

from __future__ import annotations

import numpy as np

from ladybot.errors import LadybotError
from ladybot.windows.base import Windows, WindowSpec


def sample_frames(
    rng: np.random.Generator, n_episodes: int, n_frames: int, cfg: WindowSpec
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Current frames and look-aheads of a split: ``n_frames - 1 - window`` windows per episode.

    Returns ``episode, k, L`` each ``(n_episodes * (n_frames - 1 - window),)``, frames 0-based,
    ``lo = lookahead_min``, ``hi = lookahead_max``.
    ``uniform``: ``L ~ U{lo..hi}``, then ``k ~ U{window..n_frames-1-L}``.
    ``capped``: ``k`` runs over ``window..n_frames-2`` and ``L ~ U{lo..min(hi, n_frames-1-k)}``.
    """
    per = n_frames - 1 - cfg.window
    if per <= 0:
        raise LadybotError(f"episodes of {n_frames} frames are too short for a {cfg.window}-frame window")
    ep = np.repeat(np.arange(n_episodes, dtype=np.int64), per)
    lo, hi = cfg.lookahead_min, cfg.lookahead_max
    if cfg.lookahead_sampling == "capped":
        k = np.tile(np.arange(cfg.window, n_frames - 1, dtype=np.int64), n_episodes)
        lmax = np.minimum(hi, n_frames - 1 - k)
        lookahead = lo + np.floor(rng.random(k.size) * (lmax - lo + 1)).astype(np.int64)
        return ep, k, lookahead
    if per < hi:
        raise LadybotError(
            f"episodes of {n_frames} frames leave no room for a {cfg.window}-frame window and a "
            f"{hi}-frame look-ahead (uniform sampling needs {cfg.window + hi + 1})"
        )
    lookahead = lo + np.floor(rng.random(ep.size) * (hi - lo + 1)).astype(np.int64)
    room = n_frames - cfg.window - lookahead  # number of valid k for each L
    k = cfg.window + np.floor(rng.random(ep.size) * room).astype(np.int64)
    return ep, k, lookahead


def tabletop_windows(
    positions: np.ndarray,
    box_classes: np.ndarray,
    rng: np.random.Generator,
    cfg: WindowSpec,
    noise_sigma: float | None = None,
    n_classes: int = 2,
    keep_observed: bool = False,
) -> Windows:
    """All windows of a split with fresh noise, look-ahead and box order from ``rng``.

    ``positions: (E, N, T, 3)`` true positions; ``box_classes: (E, N)`` motion class of each
    box (classes ``0..n_classes-1`` can be named; others, e.g. "at rest", are distractors).
    Without ``noise_sigma``, windows take ``cfg.noise_sigma``, or with ``cfg.train_noise_levels``
    one of those levels each (drawn uniformly, after every other draw of the paper's protocol).
    """
    e_count, n, t, d = positions.shape
    ep, k, lookahead = sample_frames(rng, e_count, t, cfg)
    b, w = k.size, cfg.window
    sigma: float | np.ndarray = cfg.noise_sigma if noise_sigma is None else noise_sigma
    pos_t = np.transpose(positions, (0, 2, 1, 3))  # (E, T, N, 3)
    frames = k[:, None] + np.arange(-w, 1)[None, :]  # (B, W+1)
    noise = rng.standard_normal((b, w + 1, n, d))  # (B, W+1, N, 3), scaled by sigma below
    fut = pos_t[ep, k + lookahead]  # (B, N, 3)
    perm = np.argsort(rng.random((b, n)), axis=1)  # input slot j shows box perm[:, j]
    if noise_sigma is None and cfg.train_noise_levels:
        sigma = np.asarray(cfg.train_noise_levels)[rng.integers(len(cfg.train_noise_levels), size=b)][:, None, None, None]
    obs = pos_t[ep[:, None], frames] + sigma * noise  # (B, W+1, N, 3)
    rows = np.arange(b)[:, None]
    obs = np.take_along_axis(obs, perm[:, None, :, None], axis=2)
    fut = np.take_along_axis(fut, perm[:, :, None], axis=1)
    cls_in_slot = np.take_along_axis(box_classes[ep].astype(np.int64), perm, axis=1)  # (B, N)
    label = np.stack([np.argmax(cls_in_slot == c, axis=1) for c in range(n_classes)], axis=1)
    valid = np.stack([(cls_in_slot == c).any(axis=1) for c in range(n_classes)], axis=1)
    current = obs[:, -1]  # (B, N, 3) observed at k
    future = fut[rows, label]  # (B, C, 3)
    target = future - current[rows, label]
    obs_boxes = obs.transpose(0, 2, 1, 3)  # (B, N, W+1, 3)
    x = np.diff(obs_boxes, axis=2).astype(np.float32)  # (B, N, W, 3)
    return Windows(
        x=x,
        lookahead_s=(lookahead / cfg.fps).astype(np.float32),
        valid=valid,
        label=label,
        target=target.astype(np.float32),
        future=future,
        anchor=current,
        episode=ep,
        frame=k,
        lookahead=lookahead,
        observed=obs_boxes if keep_observed else None,
    )


def observed_to_input(observed: np.ndarray) -> np.ndarray:
    """``observed: (N, W+1, 3)`` absolute positions -> ``(N, W, 3)`` frame-to-frame increments."""
    if observed.ndim != 3 or observed.shape[-1] != 3 or observed.shape[1] < 2:
        raise LadybotError(f"observed positions must be (N, W+1, 3), got {observed.shape}")
    if not np.all(np.isfinite(observed)):
        raise LadybotError("observed positions contain NaN or infinite values")
    return np.diff(observed, axis=1).astype(np.float32)
