"""A grasp experiment's episodes in the shape of ``lerobot-eval``'s ``eval_info.json``.

LeRobot's evaluation script writes ``{"per_episode": [...], "aggregated": {...}}``: per episode
``episode_ix``, ``sum_reward``, ``max_reward``, ``success`` and ``seed``; aggregated
``avg_sum_reward``, ``avg_max_reward``, ``pc_success`` (the percentage of successful episodes),
``eval_s`` and ``eval_ep_s`` (wall seconds in all and per episode). :func:`eval_info` builds
that from the records of :func:`ladybot.experiments.grasp.grasp_experiment`, so a tool that reads
LeRobot's file reads ``ladybot grasp --json`` too.

The env's reward is 1 at the step that ends an episode in success and 0 otherwise, so
``sum_reward`` and ``max_reward`` are both 1.0 for a success and 0.0 for anything else. A
success is what the rows count as one: the target grasped and lifted, or, for an instruction
that names no box, the arm left at home (refused or asked). ``seed`` is the episode's
generator seed; each record also keeps LaDyBot's own fields (class, instruction, sequence,
outcome, reason, grasp frame), which LeRobot's readers ignore.
"""

from __future__ import annotations

from collections.abc import Sequence

NONE_CLASS = "none"
"""The class of an instruction that names no box (its success: the arm stays at home)."""
STAYED_HOME = ("refused", "asked")


def episode_success(record: dict) -> bool:
    """Whether a grasp record is a success, as the experiment's rows count it."""
    if record.get("class") == NONE_CLASS:
        return record["outcome"] in STAYED_HOME
    return record["outcome"] == "success"


def eval_info(episodes: Sequence[dict], eval_s: float) -> dict:
    """``{"per_episode", "aggregated"}`` of the grasp records ``episodes`` (in the experiment's
    order), which took ``eval_s`` wall seconds in all."""
    per_episode = []
    for i, e in enumerate(episodes):
        ok = episode_success(e)
        reward = 1.0 if ok else 0.0
        per_episode.append({
            "episode_ix": i, "sum_reward": reward, "max_reward": reward, "success": ok,
            "seed": e.get("episode_seed"), "class": e.get("class"), "instruction_id": e.get("instruction_id"),
            "sequence": e.get("episode"), "outcome": e["outcome"], "reason": e.get("reason", ""),
            "grasp_frame": e.get("grasp_frame"),
        })
    n = len(per_episode)
    mean = (lambda k: sum(p[k] for p in per_episode) / n) if n else (lambda k: float("nan"))
    return {
        "per_episode": per_episode,
        "aggregated": {
            "avg_sum_reward": float(mean("sum_reward")), "avg_max_reward": float(mean("max_reward")),
            "pc_success": float(100.0 * mean("success")) if n else float("nan"),
            "eval_s": float(eval_s), "eval_ep_s": float(eval_s / n) if n else float("nan"),
        },
    }
