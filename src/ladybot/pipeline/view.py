"""Watching a reproduction: each stage waiting / running (epoch, ETA) / done / skipped / failed.

On a terminal a live table (``rich``) redrawn a few times a second; otherwise (a log file, a
pipe) plain lines: one per state change, and one per training epoch at most every
:data:`PLAIN_EVERY_S` seconds per stage. The view knows nothing of what a stage does: it reads
the ``progress.json`` that a stage's worker writes (:mod:`ladybot.progress`).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import TextIO

from ladybot.progress import PROGRESS_FILE, read_progress

PLAIN_EVERY_S = 10.0


def _fmt_s(s: float | None) -> str:
    if s is None:
        return ""
    s = max(0.0, float(s))
    return f"{s / 60:.0f} min" if s >= 90 else f"{s:.0f} s"


class StageView:
    """``event(name, state, detail)`` from the engine, ``poll()`` from the backend's wait loop."""

    def __init__(self, out: str | Path, names: list[str], live: bool | None = None, stream: TextIO | None = None):
        self.out = Path(out)
        self.stream = stream or sys.stderr
        self.live_mode = self.stream.isatty() if live is None else live
        self.t0 = time.time()
        self.state: dict[str, str] = dict.fromkeys(names, "waiting")
        self.detail: dict[str, str] = dict.fromkeys(names, "")
        self.started: dict[str, float] = {}
        self._last_plain: dict[str, tuple[float, str]] = {}
        self._live = None

    # -- engine side
    def event(self, name: str, state: str, detail: str = "") -> None:
        self.state[name] = {"queued": "waiting"}.get(state, state)
        self.detail[name] = detail
        self._refresh()

    def log(self, msg: str) -> None:
        """The engine's own lines: printed in plain mode; the live table shows the same."""
        if not self.live_mode:
            print(msg, file=self.stream, flush=True)

    def poll(self) -> None:
        for name, st in self.state.items():
            if st not in ("waiting", "running"):
                continue
            manifest = self.out / name / "manifest.json"
            if st == "running" and manifest.is_file() and manifest.stat().st_mtime >= self.t0:
                self.state[name] = "done"  # finished; the engine hears it when its batch ends
                self.detail[name] = "done"
                continue
            p = read_progress(self.out / name / PROGRESS_FILE)
            if p is None or p.get("t", 0) < self.t0:
                continue
            if st == "waiting":
                self.state[name] = "running"
                self.started[name] = time.time()
                if not self.live_mode:
                    print(f"[{name}] running", file=self.stream, flush=True)
            self.detail[name] = self._progress_text(p)
            if not self.live_mode and self.detail[name]:
                last_t, last_text = self._last_plain.get(name, (0.0, ""))
                if self.detail[name] != last_text and time.time() - last_t >= PLAIN_EVERY_S:
                    self._last_plain[name] = (time.time(), self.detail[name])
                    print(f"[{name}] {self.detail[name]}", file=self.stream, flush=True)
        self._refresh()

    @staticmethod
    def _progress_text(p: dict) -> str:
        parts = []
        if p.get("folds"):
            parts.append(f"fold {p.get('fold_index', '?')}/{p['folds']}")
        if p.get("epochs"):
            parts.append(f"epoch {p.get('epoch', 0)}/{p['epochs']}")
        if p.get("eta_s") is not None and p.get("epochs"):
            parts.append(f"ETA {_fmt_s(p['eta_s'])}" + (" (this fold)" if p.get("folds") else ""))
        return ", ".join(parts)

    # -- rich side
    def _table(self):
        from rich.table import Table

        styles = {"waiting": "dim", "running": "cyan", "done": "green", "skipped": "green", "failed": "bold red"}
        t = Table(title=f"ladybot reproduce: {self.out}", expand=False)
        t.add_column("stage")
        t.add_column("state")
        t.add_column("progress / result", overflow="fold", max_width=80)
        t.add_column("elapsed", justify="right")
        for name, st in self.state.items():
            el = _fmt_s(time.time() - self.started[name]) if st == "running" and name in self.started else ""
            t.add_row(name, f"[{styles.get(st, '')}]{st}[/]", self.detail[name], el)
        return t

    def _refresh(self) -> None:
        if self._live is not None:
            self._live.update(self._table())

    def __enter__(self) -> StageView:
        if self.live_mode:
            from rich.console import Console
            from rich.live import Live

            self._live = Live(self._table(), console=Console(file=self.stream), refresh_per_second=4)
            self._live.__enter__()
        return self

    def __exit__(self, *exc) -> None:
        if self._live is not None:
            self._live.update(self._table())
            self._live.__exit__(*exc)
            self._live = None
