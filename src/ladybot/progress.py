"""Progress of long work reported to whoever watches (the ``reproduce`` view), not printed.

Library code calls :func:`report` (e.g. the training loop after each epoch); by default it
does nothing. A pipeline worker installs :func:`file_reporter` so that the parent process can
poll ``OUT/<stage>/progress.json`` and show epoch and ETA without knowing what a stage does.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable
from pathlib import Path

Reporter = Callable[[dict], None]
reporter: Reporter | None = None
_state: dict = {}

PROGRESS_FILE = "progress.json"


def report(**fields) -> None:
    """Merge ``fields`` (plain JSON values) into the current progress and pass it on."""
    if reporter is None:
        return
    _state.update(fields)
    _state["t"] = time.time()
    reporter(dict(_state))


def reset() -> None:
    _state.clear()


def file_reporter(path: str | Path) -> Reporter:
    """A reporter that atomically rewrites ``path`` with the latest progress (best effort)."""
    path = Path(path)

    def write(state: dict) -> None:
        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        try:
            tmp.write_text(json.dumps(state))
            os.replace(tmp, path)
        except OSError:  # progress is advisory: a full disk fails the real writes, not this
            tmp.unlink(missing_ok=True)

    return write


def read_progress(path: str | Path) -> dict | None:
    """The last progress written to ``path``; ``None`` if none or unreadable."""
    try:
        obj = json.loads(Path(path).read_text("utf-8"))
    except (OSError, ValueError):
        return None
    return obj if isinstance(obj, dict) else None
