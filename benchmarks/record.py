"""Write a benchmark's result as ``results/<what it measures>.json``, with the command and the commit.

Every committed result file records the exact command that made it and the commit it ran at, so
that ``docs/results.md`` (``make results-doc``) can say both. The benchmark scripts call
:func:`write_result` instead of writing their JSON themselves.
"""

from __future__ import annotations

import json
import shlex
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "results"


def current_command() -> str:
    """The command line this process was started with, as one would type it from the repository root."""
    argv = list(sys.argv)
    script = Path(argv[0]).resolve()
    try:
        argv[0] = str(script.relative_to(ROOT))
    except ValueError:
        argv[0] = str(script)
    return "python " + shlex.join(argv)


def current_commit() -> str:
    """The short hash of HEAD, with ``-dirty`` when tracked files differ from it ('unknown' outside git)."""
    try:
        commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, check=True,
                                capture_output=True, text=True).stdout.strip()
        dirty = subprocess.run(["git", "diff", "--quiet", "HEAD", "--", "src", "benchmarks"], cwd=ROOT).returncode
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return commit + ("-dirty" if dirty else "")


def write_result(path: str | Path, result: dict, *, indent: int = 2, command: str | None = None) -> Path:
    """Write ``result`` to ``path`` as JSON, led by ``command`` (default: this process's) and ``commit``."""
    out = {"command": command or current_command(), "commit": current_commit()}
    out.update({k: v for k, v in result.items() if k not in ("command", "commit")})
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(out, indent=indent, ensure_ascii=False) + "\n")
    return path
