"""One writer per folder: an advisory ``fcntl.flock`` on ``FOLDER/.lock``.

A run folder (``ladybot train``) and a reproduction folder (``ladybot reproduce``) are held
for the whole command; a second writer gets a :class:`~ladybot.errors.LadybotError` naming the
pid that holds it. The lock is released by the kernel when its process ends, however it ends
(kill -9 included), so a stale ``.lock`` file never blocks a re-run.
"""

from __future__ import annotations

import fcntl
import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from ladybot.errors import LadybotError

LOCK = ".lock"


@contextmanager
def folder_lock(folder: str | Path, what: str = "folder") -> Iterator[Path]:
    """Hold ``folder``'s lock (creating the folder) for the ``with`` block."""
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise LadybotError(f"{folder}: is a file, not a {what}; choose another path")
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / LOCK
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        holder = os.pread(fd, 32, 0).decode("ascii", "replace").strip() or "?"
        os.close(fd)
        raise LadybotError(f"{folder} is in use by pid {holder} (another ladybot command writes this {what}); "
                           "wait for it to finish or choose another path") from None
    try:
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        yield folder
    finally:
        fcntl.flock(fd, fcntl.LOCK_UN)
        os.close(fd)
