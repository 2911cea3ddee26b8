"""A generic, content-addressed job engine: jobs, keys, manifests, a dependency-ordered run.

A job is a named stage: ``stage`` names its function by import path
(``"package.module:function"``, called as ``function(out, stage_dir, config) -> result``), with
a plain-JSON ``config`` and the names of the jobs it depends on. The engine imports the function
only when the job runs, so it knows nothing of any particular stage (the paper's stages are in
:mod:`ladybot.pipeline.stages`). A job's key is the hash of stage, config, package version and
its dependencies' keys. A job writes into ``OUT/<name>/`` and, last of all, ``manifest.json``
with the key, the inputs' keys, seed, wall time, pid and its ``result``. Re-running skips a job
whose manifest key matches, redoes one whose key changed (clearing its folder), and resumes a
job interrupted mid-way where its own outputs allow (training resumes at the last epoch).

Jobs are run by a backend (:mod:`ladybot.pipeline.backends`): each job fixes its own seed and
its own torch thread count, so results do not depend on which backend or how many workers ran
them.
"""

from __future__ import annotations

import importlib
import json
import os
import shutil
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from ladybot import __version__, progress
from ladybot.errors import LadybotError
from ladybot.io import hash_text, read_json, write_json, write_text

MANIFEST = "manifest.json"
MARKER = ".ladybot"


@dataclass(frozen=True)
class Job:
    """One stage: ``stage`` is the import path of its function; ``deps`` are job names."""

    name: str
    stage: str
    config: dict
    deps: tuple[str, ...] = ()
    threads: int = 1


def job_key(job: Job, dep_keys: dict[str, str]) -> str:
    return hash_text(json.dumps({"stage": job.stage, "config": job.config, "version": __version__,
                                 "deps": {d: dep_keys[d] for d in job.deps}}, sort_keys=True, default=str))


def read_manifest(out: Path, name: str) -> dict | None:
    p = out / name / MANIFEST
    if not p.is_file():
        return None
    try:
        return read_json(p, "stage manifest")
    except LadybotError:  # damaged: the stage is redone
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


def stage_function(path: str) -> Callable[[Path, Path, dict], dict]:
    """The function a job's ``stage`` import path names (``"package.module:function"``)."""
    module, _, name = path.partition(":")
    try:
        return getattr(importlib.import_module(module), name)
    except (ImportError, AttributeError) as e:
        raise LadybotError(f"unknown stage {path!r} ({e})") from None


def execute(out: str | Path, job: Job, key: str, dep_keys: dict[str, str]) -> dict:
    """Run one job in this process and write its manifest (the worker-side entry point)."""
    import torch

    out = Path(out)
    if job.threads:
        torch.set_num_threads(job.threads)
    d = out / job.name
    t0 = time.perf_counter()
    progress.reset()
    progress.reporter = progress.file_reporter(d / progress.PROGRESS_FILE)
    progress.report(state="running", pid=os.getpid())
    try:
        result = stage_function(job.stage)(out, d, job.config)
    finally:
        progress.reporter = None
    now = {dep: (read_manifest(out, dep) or {}).get("key") for dep in job.deps}
    changed = [dep for dep in job.deps if now[dep] != dep_keys[dep]]
    if changed:
        raise LadybotError(f"{job.name}: inputs changed while it ran ({', '.join(changed)}); re-run")
    manifest = {"stage": job.name, "function": job.stage, "key": key, "config": job.config,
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


def _no_event(name: str, state: str, detail: str = "") -> None:
    return None


def run_graph(out: Path, graph: Graph, backend, log=print, on_event=_no_event) -> dict[str, Outcome]:
    """Run jobs in dependency order on ``backend``; a failed job fails its dependants only.

    ``on_event(name, state, detail)`` hears each stage's ``skipped``/``queued``/``done``/``failed``.
    """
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
                on_event(j.name, "failed", f"not run: {bad[0]} failed")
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
                on_event(j.name, "skipped")
            else:
                todo.append(j)
                (out / j.name / progress.PROGRESS_FILE).unlink(missing_ok=True)
                log(f"[{j.name}] queued{' (resumes an interrupted run)' if state == 'resume' else ''}")
                on_event(j.name, "queued", "resuming" if state == "resume" else "")
        if todo:
            for name, oc in backend.run(out, todo, keys).items():
                outcomes[name] = oc
                msg = f"done in {oc.manifest['wall_s']:.1f} s" if oc.status == "done" else f"FAILED: {oc.error}"
                log(f"[{name}] {msg}")
                on_event(name, oc.status, msg)
        pending = still
    return outcomes


def check_out(out: Path) -> None:
    """Refuse an output folder that holds files that are not ladybot stages."""
    if out.exists() and not out.is_dir():
        raise LadybotError(f"{out}: is a file, not a folder; choose another --out")
    if out.exists() and not (out / MARKER).is_file() and any(out.iterdir()):
        raise LadybotError(f"{out}: exists and holds other files (no {MARKER} marker); choose another --out")
    out.mkdir(parents=True, exist_ok=True)
    write_json(out / MARKER, {"ladybot_version": __version__})


def failed_stages(out: str | Path) -> dict[str, str]:
    """``{stage: error}`` of the stages the last ``reproduce`` into ``out`` could not finish."""
    stages = read_json(Path(out) / "stages.json", "stage summary").get("stages", {})
    return {n: s.get("error", "") for n, s in stages.items() if isinstance(s, dict) and s.get("status") == "failed"}
