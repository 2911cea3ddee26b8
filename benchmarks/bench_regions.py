"""Coverage of split-conformal future-position regions on test windows (issue 24), no training.

Generates two sets of episodes with disjoint seeds (validation and test, ``TabletopDataConfig``)
and takes ONE window per episode and motion class (L ~ U{1..150}, then k uniform on the frames
that leave room), so the windows are independent and the Wilson intervals mean what they say.
The predictor is the class-aware model fit of ``ladybot/evaluation/references.py`` (the planar
line for linear boxes, the circle fit for circular ones). Radii per look-ahead bin are calibrated
on validation (plain, and normalised by the window's line-fit residual) and their coverage is
measured on test at each eps, at a fixed noise and at a per-window noise level drawn uniformly.
The linear rows also give the analytic floor of the line fit (``docs/error_floor.md``).

    PYTHONPATH=src python benchmarks/bench_regions.py            # ~1.5 min on one core

The Wilson interval is the test windows' sampling alone; the calibration's own randomness (a
bin's radius is an order statistic of its validation errors) adds to the spread, so the default
calibrates on 4x as many windows as it tests.
"""

from __future__ import annotations

import argparse
import json

import numpy as np
from record import write_result

from ladybot.data.episodes import TabletopDataConfig, generate_episodes
from ladybot.evaluation.floor import line_fit_floor
from ladybot.evaluation.metrics import pose_errors
from ladybot.evaluation.references import circle_fit, constant_velocity
from ladybot.evaluation.regions import calibrate, coverage_by_bin, line_residual_rms

W, FPS, CLASSES = 50, 240.0, ("linear", "circular")


def one_window_per_episode(positions, classes, rng, sigma_range, lookahead_max=150):
    """For each class, ``{observed (E, W+1, 3), future (E, 3), lookahead (E,), sigma (E,)}``."""
    e, _, t, _ = positions.shape
    out = {}
    for ci, name in enumerate(CLASSES):
        box = np.argmax(classes == ci, axis=1)
        lk = rng.integers(1, lookahead_max + 1, e)
        k = W + np.floor(rng.random(e) * (t - W - lk)).astype(np.int64)
        frames = k[:, None] + np.arange(-W, 1)[None, :]
        sigma = rng.uniform(*sigma_range, e)
        true = positions[np.arange(e)[:, None], box[:, None], frames]  # (E, W+1, 3)
        obs = true + sigma[:, None, None] * rng.standard_normal(true.shape)
        out[name] = {"observed": obs, "future": positions[np.arange(e), box, k + lk], "lookahead": lk, "sigma": sigma}
    return out


def errors(name: str, w: dict) -> tuple[np.ndarray, np.ndarray]:
    """The model fit's error norm (m) and the window's difficulty (line-fit residual, m)."""
    if name == "linear":
        pred = constant_velocity(w["observed"], w["lookahead"], planar=True)
    else:
        pred = circle_fit(w["observed"], w["lookahead"], FPS)
    return pose_errors(pred, w["future"]), line_residual_rms(w["observed"])


def scenario(val: dict, test: dict, eps_list, edges) -> dict:
    """Per class: the test error, the floor (linear), and coverage rows per eps, plain and normalised."""
    out = {}
    for name in CLASSES:
        e_val, d_val = errors(name, val[name])
        e_test, d_test = errors(name, test[name])
        row = {"val_windows": int(e_val.size), "test_windows": int(e_test.size),
               "test_error_mean_m": float(e_test.mean())}
        if name == "linear":
            floor = np.mean([line_fit_floor(s, W, lk, dims=2, held_dims=1)
                             for s, lk in zip(test[name]["sigma"], test[name]["lookahead"])])
            row["floor_mean_m"] = float(floor)
            row["error_over_floor"] = float(e_test.mean() / floor)
        for eps in eps_list:
            for kind, dv, dt in (("plain", None, None), ("normalised", d_val, d_test)):
                reg = calibrate(e_val, val[name]["lookahead"], edges, eps, dv)
                cov = coverage_by_bin(reg, e_test, test[name]["lookahead"], dt)
                row[f"eps={eps:g} {kind}"] = {"regions": reg.to_dict(), **cov}
        out[name] = row
    return out


def summary_lines(name: str, res: dict) -> list[str]:
    lines = []
    for cls, row in res.items():
        for key, r in row.items():
            if key.startswith("eps="):
                a = r["all"]
                lines.append(f"{name:>10} {cls:>8} {key:>22}: coverage {a['coverage']:.4f} "
                             f"[{a['wilson_low']:.4f}, {a['wilson_high']:.4f}] target {a['target']:.2f} "
                             f"{'in' if a['target_in_interval'] else 'OUT'}, mean radius {1000 * a['radius_mean_m']:.1f} mm")
    return lines


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--val-episodes", type=int, default=20000, help="validation episodes (one window per class each)")
    ap.add_argument("--test-episodes", type=int, default=5000, help="test episodes (one window per class each)")
    ap.add_argument("--val-seed", type=int, default=2401)
    ap.add_argument("--test-seed", type=int, default=2402)
    ap.add_argument("--eps", default="0.05,0.1")
    ap.add_argument("--edges", default="1,31,61,91,121,151", help="look-ahead bin edges (frames), bins [a, b)")
    ap.add_argument("--out", default="results/regions_coverage.json")
    a = ap.parse_args()
    eps_list = [float(x) for x in a.eps.split(",")]
    edges = tuple(int(x) for x in a.edges.split(","))
    splits = {}
    for split, seed, n in (("val", a.val_seed, a.val_episodes), ("test", a.test_seed, a.test_episodes)):
        eps_ = generate_episodes(TabletopDataConfig(episodes=n, seed=seed))
        splits[split] = (eps_.positions, eps_.classes, np.random.default_rng([seed, 24]))
    results = {}
    for name, sig in (("sigma=1cm", (0.01, 0.01)), ("sigma~U(0.5,2)cm", (0.005, 0.02))):
        val, test = (one_window_per_episode(p, c, rng, sig) for p, c, rng in (splits["val"], splits["test"]))
        results[name] = scenario(val, test, eps_list, edges)
        print("\n".join(summary_lines(name, results[name])), flush=True)
    config = {"val_episodes": a.val_episodes, "test_episodes": a.test_episodes, "val_seed": a.val_seed, "test_seed": a.test_seed,
              "window": W, "fps": FPS, "lookahead": [1, 150], "edges": list(edges), "eps": eps_list,
              "predictor": "model fit: planar line (linear), circle fit over +-[10, 11] rad/s (circular)",
              "difficulty": "line_residual_rms (planar)", "windows": "one per episode and class"}
    rows = [r["all"] for res in results.values() for row in res.values() for k, r in row.items() if k.startswith("eps=")]
    summary = {"rows": len(rows), "target_in_wilson": sum(r["target_in_interval"] for r in rows),
               "max_abs_gap": max(abs(r["coverage"] - r["target"]) for r in rows)}
    print(json.dumps(summary))
    path = write_result(a.out, {"config": config, "summary": summary, "results": results})
    print(json.dumps({"wrote": str(path)}))


if __name__ == "__main__":
    main()
