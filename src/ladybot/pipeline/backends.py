"""Where jobs run: ``local`` (a pool of worker processes) or ``ray`` (a Ray cluster).

Both run :func:`ladybot.pipeline.engine.execute` in another process, retry a job once when its
worker fails or dies, and report the rest as failed without stopping the others.

Ctrl-C: local workers are started with SIGINT blocked, so a Ctrl-C at the terminal reaches the
parent alone. The parent then asks every running worker to stop (SIGTERM, which a worker turns
into ``KeyboardInterrupt``: its atomic writes clean up their temporary files), gives them
:data:`ladybot.interrupt.STOP_GRACE_S` seconds, kills what is left and re-raises, so the command ends within a few
seconds with every committed stage manifest and training checkpoint kept; the next run resumes.
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import os
import traceback
from pathlib import Path

from ladybot.errors import LadybotError
from ladybot.interrupt import INTERRUPTED, sigint_blocked, stop_on_sigterm, stop_workers
from ladybot.pipeline.engine import Job, Outcome, execute, read_manifest

RETRIES = 1


def _worker(out: str, job: Job, key: str, dep_keys: dict[str, str]) -> None:
    """Child-process entry: run the job; on failure leave a one-line reason and exit 1; asked to
    stop (SIGTERM from the parent), exit 130 leaving what the job had committed."""
    stop_on_sigterm()
    from ladybot.quiet import quiet_third_party

    try:
        quiet_third_party()
        execute(out, job, key, dep_keys)
    except KeyboardInterrupt:  # a plain exit: multiprocessing's finalizers release the job's semaphores
        raise SystemExit(INTERRUPTED) from None
    except BaseException as e:  # reported to the parent through error.txt and the exit code
        msg = str(e) if isinstance(e, LadybotError) else f"{type(e).__name__}: {e}"
        try:
            (Path(out) / job.name / "error.txt").write_text(msg + "\n\n" + traceback.format_exc())
        except OSError:  # a full disk: the parent reports the exit code
            pass
        os._exit(1)


class LocalBackend:
    """Up to ``workers`` jobs at a time, each in its own spawned process."""

    name = "local"

    def __init__(self, workers: int | None = None) -> None:
        self.workers = max(1, workers or os.cpu_count() or 1)
        self.ctx = mp.get_context("spawn")
        self.tick = None  # called about twice a second while jobs run (the live view polls)

    def run(self, out: Path, jobs: list[Job], keys: dict[str, str]) -> dict[str, Outcome]:
        running: dict = {}
        try:
            return self._run(out, jobs, keys, running)
        except BaseException:  # a Ctrl-C (or any error here): no worker outlives the command
            stop_workers([p for p, _, _ in running.values()])
            raise

    def _run(self, out: Path, jobs: list[Job], keys: dict[str, str], running: dict) -> dict[str, Outcome]:
        queue = [(j, 0) for j in jobs]
        done: dict[str, Outcome] = {}
        while queue or running:
            while queue and len(running) < self.workers:
                job, tries = queue.pop(0)
                dep_keys = {d: keys[d] for d in job.deps}
                p = self.ctx.Process(target=_worker, args=(str(out), job, keys[job.name], dep_keys), daemon=False)
                with sigint_blocked():  # the worker inherits the blocked SIGINT: a Ctrl-C reaches the parent only
                    p.start()
                running[p.sentinel] = (p, job, tries + 1)
            ready = mp.connection.wait(list(running), timeout=None if self.tick is None else 0.5)
            if self.tick is not None:
                self.tick()
            for s in ready:
                p, job, tries = running.pop(s)
                p.join()
                m = read_manifest(out, job.name)
                if p.exitcode == 0 and m is not None and m.get("key") == keys[job.name]:
                    done[job.name] = Outcome("done", m, attempts=tries)
                    continue
                err_file = out / job.name / "error.txt"
                reason = (err_file.read_text().split("\n", 1)[0] if err_file.is_file()
                          else f"worker died (exit code {p.exitcode})")
                if tries <= RETRIES:
                    queue.append((job, tries))
                else:
                    done[job.name] = Outcome("failed", error=reason, attempts=tries)
        return done


class RayBackend:
    """Jobs as Ray tasks (``RAY_ADDRESS`` or a local Ray when unset); Ray is imported only here."""

    name = "ray"

    def __init__(self, workers: int | None = None, address: str | None = None) -> None:
        try:
            import ray
        except ImportError:
            raise LadybotError("--backend ray needs Ray: pip install 'ladybot[ray]'") from None
        self.ray = ray
        address = address or os.environ.get("RAY_ADDRESS")
        if address and address != "auto":
            _probe(address)
        if not ray.is_initialized():
            try:
                ray.init(address=address, num_cpus=None if address else (workers or os.cpu_count()),
                         include_dashboard=False, log_to_driver=False, ignore_reinit_error=True)
            except Exception as e:  # ConnectionError, TimeoutError, RuntimeError from Ray's client
                raise LadybotError(f"Ray cluster at {address or 'local'} does not answer ({type(e).__name__}: {e})") from None
        self.remote = ray.remote(num_cpus=1, max_retries=RETRIES, retry_exceptions=True)(_ray_task)
        self.tick = None

    def run(self, out: Path, jobs: list[Job], keys: dict[str, str]) -> dict[str, Outcome]:
        refs = {self.remote.remote(str(out), j, keys[j.name], {d: keys[d] for d in j.deps}): j for j in jobs}
        done: dict[str, Outcome] = {}
        pending = list(refs)
        try:
            return self._wait(refs, pending, done)
        except BaseException:  # a Ctrl-C: cancel what still runs (Ray kills its workers' tasks)
            for ref in pending:
                with contextlib.suppress(Exception):
                    self.ray.cancel(ref, force=True)
            raise

    def _wait(self, refs: dict, pending: list, done: dict[str, Outcome]) -> dict[str, Outcome]:
        while pending:
            ready, rest = self.ray.wait(pending, num_returns=1, timeout=None if self.tick is None else 0.5)
            pending[:] = rest
            if self.tick is not None:
                self.tick()
            if not ready:
                continue
            job = refs[ready[0]]
            try:
                m = self.ray.get(ready[0])
                done[job.name] = Outcome("done", m, attempts=1)
            except Exception as e:  # a task error or a dead worker after its retry
                cause = getattr(e, "cause", None) or e
                done[job.name] = Outcome("failed", error=f"{type(cause).__name__}: {cause}".split("\n")[0], attempts=RETRIES + 1)
        return done


def _probe(address: str, timeout_s: float = 3.0) -> None:
    """Fail fast when nothing listens at a Ray ``host:port`` (Ray itself retries for minutes)."""
    import socket

    hostport = address.split("://", 1)[-1]
    host, _, port = hostport.rpartition(":")
    try:
        with socket.create_connection((host or "127.0.0.1", int(port)), timeout=timeout_s):
            return
    except (OSError, ValueError) as e:
        raise LadybotError(f"Ray cluster at {address} does not answer ({type(e).__name__}: {e})") from None


def _ray_task(out: str, job: Job, key: str, dep_keys: dict[str, str]) -> dict:
    from ladybot.quiet import quiet_third_party

    quiet_third_party()
    return execute(out, job, key, dep_keys)


def make_backend(name: str, workers: int | None = None):
    if name == "local":
        return LocalBackend(workers)
    if name == "ray":
        return RayBackend(workers)
    raise LadybotError(f"unknown backend {name!r} (local or ray)")
