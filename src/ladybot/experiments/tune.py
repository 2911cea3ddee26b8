"""``ladybot tune grasp``: the controller's alpha, beta and descent funnel, chosen on training data.

The grid runs the closed loop in GT mode (true target, true future) on episodes of the data
folder's **training split only** (the first ``episodes`` per target class, in file order), so no
test sequence ever informs a choice. Every grid point's counts are written with the choice.

Choice rule: the most successes over all tuned episodes; ties broken by the smallest median
grasp frame (the earliest grasp leaves the most margin before the frame-399 deadline), then by
the grid order. The committed defaults of :class:`~ladybot.sim.controller.ControllerConfig`
equal the output of ``ladybot tune grasp --data <the default 120-episode data set>``
(``benchmarks/results_tune_grasp.json``).
"""

from __future__ import annotations

import itertools
import json
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np

from ladybot.data.episodes import TARGET_CLASSES, load_split, read_meta
from ladybot.errors import LadybotError
from ladybot.sim.controller import ControllerConfig
from ladybot.sim.episode import GroundTruthPredictor, run_episode
from ladybot.sim.scene import Scene

ALPHAS = (0.25, 0.5, 1.0)
"""eq. 6 gains tried [s/m]."""
BETAS = (0.02, 0.05, 0.1)
"""eq. 7 gains tried [s]."""
FUNNELS = ((0.012, 0.06), (0.025, 0.08))
"""(descend_radius, funnel_radius) pairs tried [m]."""


def _training_sequences(data_dir: str | Path, episodes: int) -> list[tuple[np.ndarray, int, str]]:
    from ladybot.experiments.grasp import check_episodes

    train = load_split(data_dir, "train")
    check_episodes(train, f"{data_dir}/train.npz")
    out = []
    for ci, cls in enumerate(TARGET_CLASSES):
        idx = np.flatnonzero(train.target_class == ci)[:episodes]
        if len(idx) < episodes:
            raise LadybotError(f"{data_dir}: the training split has {len(idx)} {cls} episodes, {episodes} asked")
        targets = train.box_of_class(ci)
        out += [(train.positions[i], int(targets[i]), cls) for i in idx]
    return out


def choose(grid: list[dict]) -> dict:
    """The grid row the module's choice rule picks."""
    if not grid:
        raise LadybotError("empty tuning grid")
    big = float("inf")
    return min(grid, key=lambda r: (-r["successes"], r["grasp_frame_median"] if r["grasp_frame_median"] is not None
                                    else big, r["order"]))


def tune_grasp(
    data_dir: str | Path,
    out: str | Path | None = None,
    *,
    episodes: int = 8,
    alphas: tuple[float, ...] = ALPHAS,
    betas: tuple[float, ...] = BETAS,
    funnels: tuple[tuple[float, float], ...] = FUNNELS,
    progress: bool = False,
) -> dict:
    """Run the grid on ``episodes`` training episodes per class; write and return
    ``{"grid": [...], "choice": {...}, "config": {...}}`` (``out``: JSON path, optional)."""
    if episodes < 1:
        raise LadybotError(f"need at least 1 tuning episode per class, got {episodes}")
    meta = read_meta(data_dir)
    seqs = _training_sequences(data_dir, episodes)
    base = ControllerConfig()
    grid = []
    scene = Scene(seqs[0][0])
    try:
        for order, (a, b, (dr, fr)) in enumerate(itertools.product(alphas, betas, funnels)):
            cfg = replace(base, alpha=a, beta=b, descend_radius=dr, funnel_radius=fr)
            counts: dict[str, dict[str, int]] = {c: {} for c in TARGET_CLASSES}
            frames = []
            for pos, target, cls in seqs:
                r = run_episode(pos, target, GroundTruthPredictor(pos, target), cfg, scene=scene)
                counts[cls][r.outcome] = counts[cls].get(r.outcome, 0) + 1
                if r.grasp_frame is not None:
                    frames.append(r.grasp_frame)
            successes = sum(c.get("success", 0) for c in counts.values())
            grid.append({"order": order, "alpha": a, "beta": b, "descend_radius": dr, "funnel_radius": fr,
                         "successes": successes, "episodes": len(seqs), "counts": counts,
                         "grasp_frame_median": float(np.median(frames)) if frames else None})
            if progress:
                print(f"alpha {a} beta {b} funnel ({dr}, {fr}): {successes}/{len(seqs)}", flush=True)
    finally:
        scene.close()
    best = choose(grid)
    res = {
        "grid": grid,
        "choice": {k: best[k] for k in ("alpha", "beta", "descend_radius", "funnel_radius")},
        "config": {"data": str(data_dir), "data_hash": meta["hash"], "split": "train",
                   "episodes_per_class": episodes, "mode": "gt", "base_controller": asdict(base),
                   "rule": "most successes, then smallest median grasp frame, then grid order"},
    }
    if out is not None:
        Path(out).parent.mkdir(parents=True, exist_ok=True)
        Path(out).write_text(json.dumps(res, indent=2) + "\n")
    return res
