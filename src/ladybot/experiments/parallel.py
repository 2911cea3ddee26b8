"""Grasp sequences rolled out by several processes at once (``ladybot grasp --workers N``).

Each worker is a spawned process with its own environment (its own PyBullet scene), its own
copy of the run and one policy per (mode, instruction), built as the serial loop builds them.
It rolls out the sequences it is handed with the same reset options (sequence, instruction,
noise and noise seed), and a scene reset leaves nothing of the episode before it (tested), so
the records are those of the serial loop whatever the number of workers, in the same order.
Only wall times differ. On this 2-core machine two workers roughly double the sequences per
second (``benchmarks/bench_grasp_workers.py``); a worker costs a few seconds to start
(importing torch and PyBullet, loading the run), so a handful of sequences is faster serial.
"""

from __future__ import annotations

import multiprocessing
import sys
from collections.abc import Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass

from ladybot.errors import LadybotError
from ladybot.interrupt import sigint_blocked, stop_workers
from ladybot.language.instructions import Instruction
from ladybot.sim.controller import ControllerConfig


@dataclass(frozen=True)
class Recipe:
    """What a worker needs to build its env and policies: the run folder (None: gt mode only),
    the torch device and the controller."""

    run_dir: str | None
    device: str
    config: ControllerConfig


@dataclass(frozen=True)
class Job:
    """One sequence to roll out: ``mode`` (model or gt), the instruction, the env's reset options."""

    mode: str
    instruction: Instruction
    options: dict


_WORKER: dict = {}
"""A worker process's state: its recipe, env, loaded run and policies (see :func:`_init`)."""


def _init(recipe: Recipe) -> None:
    import torch

    torch.set_num_threads(1)  # one core per worker: batch-of-1 inference is fastest on one thread
    _WORKER.clear()
    _WORKER.update(recipe=recipe, env=None, run=None, policies={})


def _policy(job: Job, env):
    from ladybot.envs.policy import ControllerPolicy, ground_truth_policy

    recipe: Recipe = _WORKER["recipe"]
    key = (job.mode, job.instruction)
    if key not in _WORKER["policies"]:
        if job.mode == "gt":
            policy = ground_truth_policy(env, recipe.config)
        else:
            from ladybot.predictors.ladynet import LaDyNetPredictor
            from ladybot.predictors.network import open_run

            if _WORKER["run"] is None:
                _WORKER["run"] = open_run(recipe.run_dir, "tabletop", recipe.device)
            policy = ControllerPolicy(LaDyNetPredictor(_WORKER["run"], job.instruction), recipe.config)
        _WORKER["policies"][key] = policy
    return _WORKER["policies"][key]


def _rollout(job: Job) -> dict:
    from ladybot.envs.grasp_env import make_grasp_env
    from ladybot.envs.policy import rollout

    if _WORKER["env"] is None:
        _WORKER["env"] = make_grasp_env(_WORKER["recipe"].config)
    env = _WORKER["env"]
    return rollout(env, _policy(job, env), options=job.options)


class RolloutPool:
    """``workers`` spawned processes rolling out :class:`Job` s; :meth:`map` yields the results
    (what :func:`ladybot.envs.policy.rollout` returns) in the jobs' order. Use as a context manager."""

    def __init__(self, workers: int, recipe: Recipe) -> None:
        if workers < 2:
            raise LadybotError(f"a pool needs at least 2 workers, got {workers}")
        self.workers = workers
        self._pool = ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"),
                                         initializer=_init, initargs=(recipe,))

    def map(self, jobs: Sequence[Job]) -> Iterator[dict]:
        """The jobs' rollouts, in order (one job per task: episodes vary in length). A worker
        that dies (killed, out of memory) is a LadybotError; a worker's own error is raised as is.
        The workers start with SIGINT blocked: a Ctrl-C reaches this process, which stops them."""
        try:
            with sigint_blocked():  # submitting starts the workers
                futures = [self._pool.submit(_rollout, job) for job in jobs]
            for future in futures:  # not Executor.map: a Ctrl-C must leave the futures uncancelled (see close)
                yield future.result()
        except BrokenProcessPool as exc:
            raise LadybotError(f"a grasp worker process died ({exc}); run with fewer --workers, or 1") from None

    def close(self, now: bool = False) -> None:
        """Stop the workers (pending jobs are cancelled); ``now`` (and whenever called while a
        Ctrl-C or another BaseException unwinds, as from a ``finally``): without waiting for the
        rollouts under way (a rollout writes nothing, so nothing is lost)."""
        unwinding = sys.exc_info()[1]
        if now or (unwinding is not None and not isinstance(unwinding, Exception)):
            # The executor's own shutdown would wait for the rollouts under way. Its queue's feeder
            # thread may be blocked on a pipe the killed workers no longer read: not joined at exit.
            call_queue = getattr(self._pool, "_call_queue", None)
            if call_queue is not None:
                call_queue.cancel_join_thread()
            stop_workers(list((getattr(self._pool, "_processes", None) or {}).values()), grace_s=0.0)
            self._pool.shutdown(wait=False)  # the dead workers fail the pending futures, no cancel race
            return
        self._pool.shutdown(wait=True, cancel_futures=True)

    def __enter__(self) -> RolloutPool:
        return self

    def __exit__(self, exc_type: type | None, *exc: object) -> None:
        self.close(now=exc_type is not None and not issubclass(exc_type, Exception))
