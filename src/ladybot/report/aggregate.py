"""Figures over seeds: the mean of each figure and its standard deviation over seeds."""

from __future__ import annotations

import numpy as np


def aggregate(results: list[dict]) -> dict:
    """Mean (and std over seeds when there are several) of evaluation results of one variant."""
    if len(results) == 1:
        return results[0]
    first = results[0]
    out = {"rows": [], "switch_rate": {}, "reference": {}, "config": {**first["config"], "n_seeds": len(results),
                                                                     "seed": [r["config"]["seed"] for r in results]}}
    for i, row in enumerate(first["rows"]):
        vals = {k: np.array([r["rows"][i][k] for r in results]) for k in ("success", "pose_error_m")}
        out["rows"].append({**row, **{k: float(v.mean()) for k, v in vals.items()},
                            **{f"{k}_std": float(v.std(ddof=1)) for k, v in vals.items()}})
    for k in first["switch_rate"]:
        out["switch_rate"][k] = float(np.mean([r["switch_rate"][k] for r in results]))
    for c, ref in first["reference"].items():
        out["reference"][c] = {k: float(np.mean([r["reference"][c][k] for r in results])) for k in ref}
    return out


def aggregate_hands(results: list[dict]) -> dict:
    """Mean over seeds of each hand figure (``recognition``, ``pose_error_mm``), std over seeds."""
    if len(results) == 1:
        return results[0]

    def merge(items: list):
        first = items[0]
        if isinstance(first, dict):
            out = {k: merge([it[k] for it in items]) for k in first if not k.endswith("_std")}
            for k in ("recognition", "pose_error_mm"):
                if k in first and isinstance(first[k], (int, float)):
                    vals = np.array([it[k] for it in items], float)
                    out[k], out[f"{k}_std"] = float(vals.mean()), float(vals.std(ddof=1))
            return out
        if isinstance(first, list) and first and isinstance(first[0], dict) and len({len(i) for i in items}) == 1:
            return [merge(list(group)) for group in zip(*items)]
        return first

    merged = merge(results)
    merged["config"] = {**results[0]["config"], "seeds": [r["config"].get("seed") for r in results]}
    return merged
