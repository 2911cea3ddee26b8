"""Table-top core benchmarks on this machine: figures, not test assertions.

Measures episode generation (episodes/s), window building (windows/s), training throughput
(samples/s), single-window inference latency (batch 1, embedding cached; median and p99 in
microseconds) and the wall time of the quick profile (and the paper profile with --paper;
otherwise the paper profile is extrapolated from its measured per-epoch time, and labelled
so). Writes JSON (--out) and prints a table.

    python benchmarks/bench_core.py --out results/core_speed.json [--paper] [--threads N]
"""

from __future__ import annotations

import argparse
import json
import platform
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from record import write_result

import ladybot
from ladybot.data.episodes import TabletopDataConfig, generate_episodes, write_dataset
from ladybot.predictors.network import open_run, predict
from ladybot.tasks import get_task
from ladybot.training.config import resolve_config
from ladybot.training.loop import train
from ladybot.windows.base import TABLETOP_WINDOW
from ladybot.windows.tabletop import tabletop_windows


def timed(fn, repeat: int = 1) -> float:
    t0 = time.perf_counter()
    for _ in range(repeat):
        fn()
    return (time.perf_counter() - t0) / repeat


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default="results/core_speed.json")
    ap.add_argument("--paper", action="store_true", help="run the full paper profile (minutes)")
    ap.add_argument("--threads", type=int, default=0)
    a = ap.parse_args()
    if a.threads:
        torch.set_num_threads(a.threads)
    res: dict = {"machine": {"python": platform.python_version(), "torch": torch.__version__,
                             "threads": torch.get_num_threads(), "cpu": platform.processor() or platform.machine(),
                             "ladybot": ladybot.__version__}}
    cfg = TabletopDataConfig()
    t = timed(lambda: generate_episodes(cfg))
    res["episodes_per_s"] = cfg.episodes / t
    eps = generate_episodes(cfg)
    rng = np.random.default_rng(0)
    tw = timed(lambda: tabletop_windows(eps.positions, eps.classes, rng, TABLETOP_WINDOW), 3)
    res["windows_per_s"] = eps.positions.shape[0] * 349 / tw

    with tempfile.TemporaryDirectory() as tmp:
        data = Path(tmp) / "data"
        write_dataset(data, cfg, progress=False)
        walls = {}
        for profile in ("quick", "paper"):
            epochs = None if (profile == "quick" or a.paper) else 3
            tc = resolve_config(get_task("tabletop"), profile, epochs=epochs, device="cpu")
            t0 = time.perf_counter()
            train(get_task("tabletop"), data, Path(tmp) / profile, tc, progress=False)
            wall = time.perf_counter() - t0
            full = resolve_config(get_task("tabletop"), profile).epochs
            walls[profile] = {"epochs_run": tc.epochs, "wall_s": wall,
                              "wall_s_full_profile": wall if tc.epochs == full else wall / tc.epochs * full,
                              "extrapolated": tc.epochs != full}
            log = [json.loads(x) for x in (Path(tmp) / profile / "log.jsonl").read_text().splitlines()]
            if profile == "quick":
                per_epoch = np.median([r["seconds"] for r in log])
                res["train_samples_per_s"] = 96 * 349 * 2 / per_epoch
        res["profiles"] = walls

        lr = open_run(Path(tmp) / "quick", "tabletop", "cpu")
        obs = eps.positions[0, :, 100:151]
        lr.predict_one(obs, 0.3, "Pick the objects that are pushed linearly")  # warm the cache
        lat = []
        for _ in range(500):
            t0 = time.perf_counter()
            lr.predict_one(obs, 0.3, "Pick the objects that are pushed linearly")
            lat.append((time.perf_counter() - t0) * 1e6)
        res["inference_us"] = {"median": float(np.median(lat)), "p99": float(np.percentile(lat, 99)),
                               "what": "predict_one: window build + cached embedding + forward, batch 1"}
        _, w = None, tabletop_windows(eps.positions[:1], eps.classes[:1], rng, TABLETOP_WINDOW)
        one = w.take(np.arange(1))
        emb = lr.embed(["Pick the objects that are pushed linearly"])[0]
        raw = []
        for _ in range(500):
            t0 = time.perf_counter()
            predict(lr.run.model, one, emb, lr.run.device)
            raw.append((time.perf_counter() - t0) * 1e6)
        res["forward_us"] = {"median": float(np.median(raw)), "p99": float(np.percentile(raw, 99))}

    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    write_result(a.out, res)
    print(f"{'figure':38s} value")
    print(f"{'episode generation (episodes/s)':38s} {res['episodes_per_s']:.1f}")
    print(f"{'window building (windows/s)':38s} {res['windows_per_s']:.0f}")
    print(f"{'training throughput (samples/s)':38s} {res['train_samples_per_s']:.0f}")
    print(f"{'inference latency median / p99 (us)':38s} {res['inference_us']['median']:.0f} / {res['inference_us']['p99']:.0f}")
    print(f"{'model forward median / p99 (us)':38s} {res['forward_us']['median']:.0f} / {res['forward_us']['p99']:.0f}")
    for p, v in walls.items():
        tag = " (extrapolated)" if v["extrapolated"] else ""
        print(f"{'wall time, ' + p + ' profile (s)':38s} {v['wall_s_full_profile']:.0f}{tag}")


if __name__ == "__main__":
    main()
