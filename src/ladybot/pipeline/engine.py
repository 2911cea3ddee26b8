"""Content-addressed stages, a job graph, and the whole reproduction (``ladybot reproduce``).

A job is a named stage of a known ``kind`` with a plain-JSON ``config`` and the names of the
jobs it depends on. Its key is the hash of kind, config, package version and its
dependencies' keys. A job writes into ``OUT/<name>/`` and, last of all, ``manifest.json`` with
the key, the inputs' keys, seed, wall time, pid and its ``result``. Re-running skips a job
whose manifest key matches, redoes one whose key changed (clearing its folder), and resumes a
job interrupted mid-way where its own outputs allow (training resumes at the last epoch).

Jobs are run by a backend (:mod:`ladybot.backends`): each job fixes its own seed and its own
torch thread count, so results do not depend on which backend or how many workers ran them.
"""

from __future__ import annotations

import json
import os
import shutil
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

from ladybot import __version__
from ladybot.errors import LadybotError
from ladybot.io import hash_text, write_json, write_text

MANIFEST = "manifest.json"
MARKER = ".ladybot"


@dataclass(frozen=True)
class Job:
    """One stage: ``kind`` names the function in :data:`KINDS`; ``deps`` are job names."""

    name: str
    kind: str
    config: dict
    deps: tuple[str, ...] = ()
    threads: int = 1


def job_key(job: Job, dep_keys: dict[str, str]) -> str:
    return hash_text(json.dumps({"kind": job.kind, "config": job.config, "version": __version__,
                                 "deps": {d: dep_keys[d] for d in job.deps}}, sort_keys=True, default=str))


def read_manifest(out: Path, name: str) -> dict | None:
    p = out / name / MANIFEST
    if not p.is_file():
        return None
    try:
        return json.loads(p.read_text())
    except json.JSONDecodeError:
        return None


def prepare(out: Path, job: Job, key: str) -> str:
    """``done`` when the job already finished with ``key``; else ready its folder and say
    ``resume`` (an interrupted run of the same key left outputs there) or ``new``."""
    d = out / job.name
    m = read_manifest(out, job.name)
    if m is not None and m.get("key") == key:
        return "done"
    state = "new"
    if d.exists():
        partial = d / ".key"
        if m is not None or not partial.is_file() or partial.read_text() != key:
            shutil.rmtree(d)  # another setup's leftovers: start clean
        else:
            state = "resume"
    d.mkdir(parents=True, exist_ok=True)
    write_text(d / ".key", key)
    return state


def execute(out: str | Path, job: Job, key: str, dep_keys: dict[str, str]) -> dict:
    """Run one job in this process and write its manifest (the worker-side entry point)."""
    import torch

    out = Path(out)
    if job.threads:
        torch.set_num_threads(job.threads)
    d = out / job.name
    t0 = time.perf_counter()
    result = KINDS[job.kind](out, d, job.config)
    now = {dep: (read_manifest(out, dep) or {}).get("key") for dep in job.deps}
    changed = [dep for dep in job.deps if now[dep] != dep_keys[dep]]
    if changed:
        raise LadybotError(f"{job.name}: inputs changed while it ran ({', '.join(changed)}); re-run")
    manifest = {"stage": job.name, "kind": job.kind, "key": key, "config": job.config,
                "inputs": {dep: dep_keys[dep] for dep in job.deps}, "ladybot_version": __version__,
                "seed": job.config.get("seed"), "wall_s": time.perf_counter() - t0, "pid": os.getpid(),
                "result": result}
    write_json(d / MANIFEST, manifest)
    (d / ".key").unlink(missing_ok=True)
    return manifest


@dataclass
class Outcome:
    """What a backend reports per job."""

    status: str  # done | skipped | failed
    manifest: dict | None = None
    error: str = ""
    attempts: int = 0


@dataclass
class Graph:
    jobs: list[Job] = field(default_factory=list)

    def add(self, job: Job) -> Job:
        if any(j.name == job.name for j in self.jobs):
            raise ValueError(f"duplicate job {job.name}")
        self.jobs.append(job)
        return job


def run_graph(out: Path, graph: Graph, backend, log=print) -> dict[str, Outcome]:
    """Run jobs in dependency order on ``backend``; a failed job fails its dependants only."""
    outcomes: dict[str, Outcome] = {}
    keys: dict[str, str] = {}
    pending = list(graph.jobs)
    while pending:
        ready, still = [], []
        for j in pending:
            bad = [d for d in j.deps if d in outcomes and outcomes[d].status == "failed"]
            if bad:
                outcomes[j.name] = Outcome("failed", error=f"not run: {bad[0]} failed")
                log(f"[{j.name}] not run: {bad[0]} failed")
            elif all(d in outcomes for d in j.deps):
                ready.append(j)
            else:
                still.append(j)
        if not ready and still and all(j.name not in outcomes for j in still):
            raise ValueError(f"unknown or cyclic dependencies among {[j.name for j in still]}")
        todo = []
        for j in ready:
            keys[j.name] = job_key(j, keys)
            state = prepare(out, j, keys[j.name])
            if state == "done":
                outcomes[j.name] = Outcome("skipped", read_manifest(out, j.name))
                log(f"[{j.name}] up to date, skipped")
            else:
                todo.append(j)
                log(f"[{j.name}] {'resuming an interrupted run' if state == 'resume' else 'running'}")
        if todo:
            for name, oc in backend.run(out, todo, keys).items():
                outcomes[name] = oc
                msg = f"done in {oc.manifest['wall_s']:.1f} s" if oc.status == "done" else f"FAILED: {oc.error}"
                log(f"[{name}] {msg}")
        pending = still
    return outcomes


def check_out(out: Path) -> None:
    """Refuse an output folder that holds files that are not ladybot stages."""
    if out.exists() and not (out / MARKER).is_file() and any(out.iterdir()):
        raise LadybotError(f"{out}: exists and holds other files (no {MARKER} marker); choose another --out")
    out.mkdir(parents=True, exist_ok=True)
    write_json(out / MARKER, {"ladybot_version": __version__})


# --------------------------------------------------------------------------- job kinds
# Each takes (out, stage_dir, config) and returns a plain-JSON result.


def _data_tabletop(out: Path, d: Path, cfg: dict) -> dict:
    from ladybot.data.episodes import TabletopDataConfig, write_dataset

    return {"hash": write_dataset(d, TabletopDataConfig(episodes=cfg["episodes"], seed=cfg["seed"]), progress=False)["hash"]}


def _train_tabletop(out: Path, d: Path, cfg: dict) -> dict:
    from ladybot.tasks.tabletop import train_tabletop
    from ladybot.training.loop import resolve_config

    tc = resolve_config("tabletop", cfg["profile"], **cfg["train"])
    train_tabletop(out / cfg["data"], d, tc, progress=False)
    return {"epochs": tc.epochs}


def _eval_tabletop(out: Path, d: Path, cfg: dict) -> dict:
    from ladybot.report.tables import plot_predictions
    from ladybot.tasks.tabletop import evaluate_tabletop, prediction_samples

    res = evaluate_tabletop(out / cfg["run"], out / cfg["data"], device=cfg.get("device", "auto"))
    if cfg.get("plot"):
        plot_predictions(prediction_samples(out / cfg["run"], out / cfg["data"]), d / "predictions.png")
        res["plot"] = f"{d.name}/predictions.png"
    return res


def _data_hands(out: Path, d: Path, cfg: dict) -> dict:
    if cfg.get("fphab"):
        from ladybot.data.hands import load_fphab

        return {"source": "fphab", "path": cfg["fphab"], "summary": load_fphab(cfg["fphab"]).summary().as_dict()}
    from ladybot.data.hands import HandGenConfig, generate_hands

    tree = d / "Hand_pose_annotation_v1"
    if tree.exists():  # an interrupted generation: start it again (deterministic)
        shutil.rmtree(tree)
    summary = generate_hands(HandGenConfig(seed=cfg["seed"]), d)
    return {"source": "generated", "summary": summary.as_dict()}


def _hand_data_path(out: Path, cfg: dict) -> Path | str:
    return cfg["fphab"] if cfg.get("fphab") else out / cfg["data"]


def _train_hands(out: Path, d: Path, cfg: dict) -> dict:
    from ladybot.tasks.hands import hand_config, train_hands

    tc = hand_config(cfg["profile"], **{k: v for k, v in cfg["train"].items() if v is not None})
    train_hands(_hand_data_path(out, cfg), d, tc, folds="all", progress=False)
    return {"epochs": tc.epochs}


def _eval_hands(out: Path, d: Path, cfg: dict) -> dict:
    from ladybot.tasks.hands import evaluate_hands, figure4

    res = evaluate_hands(out / cfg["run"], _hand_data_path(out, cfg), paraphrases=True, device=cfg.get("device", "cpu"))
    if cfg.get("figure"):
        figure4(out / cfg["run"], _hand_data_path(out, cfg), d / "figure4.png", device=cfg.get("device", "cpu"))
        res["figure"] = f"{d.name}/figure4.png"
    return res


def _grasp(out: Path, d: Path, cfg: dict) -> dict:
    from ladybot.experiments.grasp import figure3, grasp_suite

    res = grasp_suite(out / cfg["run"], out / cfg["data"], with_gt=cfg["with_gt"], sequences=cfg["sequences"],
                      seed=cfg["seed"], device=cfg.get("device", "cpu"), progress=False)
    if cfg.get("figure"):
        figure3(out / cfg["run"], out / cfg["data"], d / "figure3.png", device=cfg.get("device", "cpu"))
        res["figure"] = f"{d.name}/figure3.png"
    return res


KINDS = {
    "grasp": _grasp,
    "data-tabletop": _data_tabletop,
    "train-tabletop": _train_tabletop,
    "eval-tabletop": _eval_tabletop,
    "data-hands": _data_hands,
    "train-hands": _train_hands,
    "eval-hands": _eval_hands,
}


@dataclass(frozen=True)
class ReproduceConfig:
    """``ladybot reproduce``: which parts, profile, seeds, backend."""

    profile: str = "quick"
    seeds: int = 1
    only: tuple[str, ...] = ("tabletop", "grasp", "hands")
    encoder: str = "minilm"
    device: str = "cpu"
    episodes: int = 120
    epochs: int | None = None  # override the profile's epochs (tiny test reproductions)
    sequences: int | None = None  # grasp sequences per class (default: the profile's)
    fphab: str | None = None  # a user's F-PHAB copy instead of generated hand data


PARTS = ("tabletop", "grasp", "hands")
GRASP_SEQUENCES = {"quick": 10, "paper": 100}  # per class and column: the paper ran 10; 100 gives +-0.05 intervals


def build_graph(cfg: ReproduceConfig) -> Graph:
    """Every stage of the reproduction as a job graph."""
    from ladybot.training.loop import VARIANTS

    g = Graph()
    for s in range(cfg.seeds):
        if "tabletop" in cfg.only or "grasp" in cfg.only:
            data = g.add(Job(f"data-tabletop-s{s}", "data-tabletop", {"episodes": cfg.episodes, "seed": s}))
            for v in VARIANTS:
                if v == "no-language" and "tabletop" not in cfg.only:
                    continue  # the grasp tables use the bag and no-bag models only
                tr = g.add(Job(f"train-tabletop-{v}-s{s}", "train-tabletop", {
                    "profile": cfg.profile, "data": data.name, "seed": s,
                    "train": {"variant": v, "seed": s, "encoder": cfg.encoder, "device": cfg.device,
                              "epochs": cfg.epochs}}, (data.name,)))
                if "tabletop" in cfg.only:
                    g.add(Job(f"eval-tabletop-{v}-s{s}", "eval-tabletop", {
                        "run": tr.name, "data": data.name, "seed": s, "device": cfg.device,
                        "plot": v == "bag" and s == 0}, (tr.name, data.name)))
                if "grasp" in cfg.only and v != "no-language":
                    g.add(Job(f"grasp-{v}-s{s}", "grasp", {
                        "run": tr.name, "data": data.name, "seed": s, "device": cfg.device, "with_gt": v == "bag",
                        "sequences": cfg.sequences or GRASP_SEQUENCES[cfg.profile], "figure": v == "bag" and s == 0},
                        (tr.name, data.name)))
        if "hands" in cfg.only:
            hdata = g.add(Job(f"data-hands-s{s}", "data-hands", {"seed": s, "fphab": cfg.fphab}))
            for v in VARIANTS:
                common = {"data": hdata.name, "fphab": cfg.fphab, "seed": s}
                tr = g.add(Job(f"train-hands-{v}-s{s}", "train-hands", {
                    **common, "profile": cfg.profile,
                    "train": {"variant": v, "seed": s, "encoder": cfg.encoder, "device": cfg.device, "epochs": cfg.epochs}},
                    (hdata.name,)))
                g.add(Job(f"eval-hands-{v}-s{s}", "eval-hands", {
                    **common, "run": tr.name, "device": cfg.device, "figure": v == "bag" and s == 0},
                    (tr.name, hdata.name)))
    return g


def reproduce(out: str | Path, cfg: ReproduceConfig, backend, log=print) -> dict:
    """Run (or resume) the whole reproduction and write ``report.md`` and ``report.html``."""
    from ladybot.report.tables import write_full_report

    out = Path(out)
    check_out(out)
    t0 = time.perf_counter()
    graph = build_graph(cfg)
    outcomes = run_graph(out, graph, backend, log)
    summary = {name: {"status": oc.status, "error": oc.error,
                      "wall_s": (oc.manifest or {}).get("wall_s")} for name, oc in outcomes.items()}
    write_json(out / "stages.json", {"config": asdict(cfg), "stages": summary,
                                     "wall_s": time.perf_counter() - t0})
    return write_full_report(out, cfg, outcomes)
