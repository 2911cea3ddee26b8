"""Stages composed into whole jobs, each stage content-addressed by a manifest.

A stage writes into ``OUT/<name>/`` and, when it finishes, ``manifest.json`` with the hash of
its config and inputs. Re-running a job skips a stage whose manifest matches and redoes one
that changed; a stage interrupted mid-way resumes where its own outputs allow (training
resumes at the last finished epoch).
"""

from __future__ import annotations

import json
import shutil
import time
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path

from . import __version__
from .errors import LadybotError
from .io import hash_text, write_json, write_text

MANIFEST = "manifest.json"


def stage_key(config: dict) -> str:
    """Hash of a stage's config and its inputs' hashes."""
    return hash_text(json.dumps(config, sort_keys=True, default=str))


def run_stage(out: Path, name: str, config: dict, fn: Callable[[Path], dict], log: Callable[[str], None] = print) -> dict:
    """Run ``fn(stage_dir) -> result`` unless ``stage_dir`` already holds the same key.

    Returns the manifest (with ``result``). A stage whose key changed is cleared first.
    """
    d = out / name
    key = stage_key({"name": name, "config": config, "version": __version__})
    mpath = d / MANIFEST
    if mpath.is_file():
        m = json.loads(mpath.read_text())
        if m.get("key") == key:
            log(f"[{name}] up to date, skipped")
            return m
        log(f"[{name}] inputs changed, redoing")
        shutil.rmtree(d)
    elif d.exists():
        partial = d / ".key"
        if not partial.is_file() or partial.read_text() != key:
            shutil.rmtree(d)
        else:
            log(f"[{name}] resuming an interrupted stage")
    d.mkdir(parents=True, exist_ok=True)
    write_text(d / ".key", key)
    t0 = time.perf_counter()
    log(f"[{name}] running")
    result = fn(d)
    manifest = {"stage": name, "key": key, "config": config, "ladybot_version": __version__,
                "wall_s": time.perf_counter() - t0, "result": result}
    write_json(mpath, manifest)
    (d / ".key").unlink()
    return manifest


def run_demo(out: str | Path, profile: str = "quick", seed: int = 0, device: str = "auto",
             encoder: str = "minilm", encoder_path: str | None = None, threads: int | None = None) -> str:
    """Table-top job: data -> train bag, no-bag, no-language -> evaluate -> ``report.md``.

    Returns the report's Table 2 section as text.
    """
    from .episodes import TabletopDataConfig, write_dataset
    from .report import plot_predictions, tabletop_report, tabletop_table
    from .tabletop import evaluate_tabletop, prediction_samples, train_tabletop
    from .train import VARIANTS, resolve_config

    out = Path(out)
    _check_out(out)
    dcfg = TabletopDataConfig(seed=seed)
    data = run_stage(out, "data-tabletop", asdict(dcfg), lambda d: {"hash": write_dataset(d, dcfg)["hash"]})
    data_dir = out / "data-tabletop"
    results = {}
    for v in VARIANTS:
        cfg = resolve_config("tabletop", profile, variant=v, seed=seed, device=device, encoder=encoder,
                             encoder_path=encoder_path, threads=threads)
        tconf = {**asdict(cfg), "data": data["result"]["hash"]}
        tconf.pop("device")
        tconf.pop("threads")
        run_stage(out, f"train-tabletop-{v}", tconf, lambda d, cfg=cfg: {"config": train_tabletop(data_dir, d, cfg)["train"]})
        ev = run_stage(out, f"eval-tabletop-{v}", {"train": tconf},
                       lambda d, v=v: evaluate_tabletop(out / f"train-tabletop-{v}", data_dir, device=device))
        results[v] = ev["result"]
    plot = plot_predictions(prediction_samples(out / "train-tabletop-bag", data_dir, device=device), out / "predictions.png")
    report = "\n".join([
        "# LaDyBot report",
        "",
        f"ladybot {__version__}, profile `{profile}`, seed {seed}, encoder `{encoder}`.",
        "",
        tabletop_report(results, {"Predicted vs true future positions (bag model)": plot.name}),
    ])
    write_text(out / "report.md", report)
    write_json(out / "results.json", {"tabletop": results})
    return "\n\n".join(tabletop_table(results[v]) for v in VARIANTS) + f"\n\nreport: {out / 'report.md'}"


def _check_out(out: Path) -> None:
    """Refuse an output folder that holds something other than ladybot stages."""
    if not out.exists():
        out.mkdir(parents=True)
        write_json(out / ".ladybot", {"ladybot_version": __version__})
        return
    if not (out / ".ladybot").is_file() and any(out.iterdir()):
        raise LadybotError(f"{out}: exists and is not a ladybot output folder; choose another --out")
    write_json(out / ".ladybot", {"ladybot_version": __version__})
