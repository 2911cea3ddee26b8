"""Score any policy on the grasp environment: outcome rates with Wilson intervals.

``evaluate_policy(env, policy, seeds=range(100))`` runs one episode per generated sequence (or,
with ``episodes=``, per test-split episode of the env's ``data_dir``) and counts the outcomes,
so a user's policy and the paper's controller are scored on the same sequences by the same
rules as ``ladybot grasp``.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

from ladybot.envs.policy import Policy, rollout
from ladybot.errors import LadybotError
from ladybot.sim.rules import OUTCOMES
from ladybot.stats import wilson_interval


def evaluate_policy(
    env: Any, policy: Policy, *, seeds: Iterable[int] | None = None, episodes: Iterable[int] | None = None,
    options: dict | None = None,
) -> dict:
    """Run ``policy`` once per seed (generated sequences) or per data-folder episode.

    options: extra reset options for every episode (``noise``, ``target_class``,
    ``instruction``); the noise seed of episode j is ``[j, 0]`` unless given. Returns ``counts``
    per outcome, ``success`` rate, ``success_ci`` (Wilson 95 %), ``n`` and per-episode records.
    """
    if (seeds is None) == (episodes is None):
        raise LadybotError("give exactly one of seeds= or episodes=")
    runs = [("seed", int(s)) for s in seeds] if seeds is not None else [("episode", int(e)) for e in episodes]
    if not runs:
        raise LadybotError("no episodes to evaluate")
    counts = dict.fromkeys(OUTCOMES, 0)
    records = []
    for kind, j in runs:
        opts = {"noise_seed": [j, 0], **(options or {})}
        if kind == "episode":
            opts["episode"] = j
        r = rollout(env, policy, seed=j if kind == "seed" else None, options=opts)
        counts[r["outcome"]] = counts.get(r["outcome"], 0) + 1
        records.append({kind: j, "sequence": r["sequence"], "outcome": r["outcome"], "reason": r["reason"],
                        "grasp_frame": r["grasp_frame"], "steps": r["steps"]})
    n = len(runs)
    lo, hi = wilson_interval(counts["success"], n)
    return {"n": n, "counts": counts, "success": counts["success"] / n, "success_ci": [lo, hi], "episodes": records}
