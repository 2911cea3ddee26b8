"""Ctrl-C with worker processes: the workers never see the terminal's SIGINT, the parent stops them.

A Ctrl-C at a terminal sends SIGINT to every process of the foreground group. Workers started
inside :func:`sigint_blocked` inherit the blocked SIGINT and ignore it; the parent, on its
``KeyboardInterrupt``, calls :func:`stop_workers`: SIGTERM (which a worker that called
:func:`stop_on_sigterm` raises as ``KeyboardInterrupt``, so its ``finally`` blocks and atomic
writes clean up), :data:`STOP_GRACE_S` seconds, then SIGKILL for what is left. The command thus
ends within a few seconds and keeps what its workers had committed.
"""

from __future__ import annotations

import contextlib
import signal
import time
from collections.abc import Iterator

STOP_GRACE_S = 2.0
"""Seconds the workers get to stop after a Ctrl-C before they are killed."""
INTERRUPTED = 130
"""A process's exit status after a Ctrl-C (128 + SIGINT)."""


@contextlib.contextmanager
def sigint_blocked() -> Iterator[None]:
    """SIGINT blocked in this thread (a Ctrl-C meanwhile stays pending and is raised on exit);
    processes started inside inherit the block."""
    if not hasattr(signal, "pthread_sigmask"):
        yield
        return
    old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def _raise_interrupt(signum, frame) -> None:
    raise KeyboardInterrupt


def stop_on_sigterm() -> None:
    """In a worker: SIGTERM (the parent's stop request) raises ``KeyboardInterrupt``."""
    signal.signal(signal.SIGTERM, _raise_interrupt)


def stop_workers(procs: list, grace_s: float = STOP_GRACE_S) -> None:
    """Ask live ``multiprocessing`` processes to stop (SIGTERM), wait up to ``grace_s`` for them,
    kill the rest and reap them all."""
    live = [p for p in procs if p.is_alive()]
    for p in live:
        with contextlib.suppress(OSError):
            p.terminate()
    deadline = time.monotonic() + grace_s
    for p in live:
        p.join(max(0.0, deadline - time.monotonic()))
    for p in live:
        if p.is_alive():
            with contextlib.suppress(OSError):
                p.kill()
        p.join()
