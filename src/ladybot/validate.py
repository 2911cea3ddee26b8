"""Validation at the boundary: numbers from the command line or a config, checked before work.

Every check raises :class:`~ladybot.errors.LadybotError` with the option's name, so a bad value
is one line ``ladybot: error: ...`` and exit status 2, never a traceback or a run that trains
to NaN. The ranges are what the code can do, not taste: seeds are what numpy and torch accept
as a seed (0 .. 2**31 - 1), probabilities are in [0, 1], rates and weights are finite.
"""

from __future__ import annotations

import math
from pathlib import Path

from ladybot.errors import LadybotError

SEED_MAX = 2**31 - 1
# Upper bounds that keep memory and time finite; far above anything the paper or a user needs.
EPOCHS_MAX = 1_000_000
BATCH_MAX = 10_000_000
THREADS_MAX = 4096


def check_int(name: str, value: object, lo: int | None = None, hi: int | None = None) -> int:
    """``value`` as an int in ``[lo, hi]`` (bools are not ints here)."""
    if isinstance(value, bool) or not isinstance(value, int):
        raise LadybotError(f"{name} must be an integer, got {value!r}")
    if (lo is not None and value < lo) or (hi is not None and value > hi):
        raise LadybotError(f"{name} must be {_range(lo, hi)}, got {value}")
    return value


def check_float(name: str, value: object, lo: float | None = None, hi: float | None = None,
                lo_open: bool = False) -> float:
    """``value`` as a finite float in ``[lo, hi]`` (``(lo, hi]`` with ``lo_open``)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise LadybotError(f"{name} must be a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise LadybotError(f"{name} must be a finite number, got {value!r}")
    if (lo is not None and (v < lo or (lo_open and v == lo))) or (hi is not None and v > hi):
        raise LadybotError(f"{name} must be {_range(lo, hi, lo_open)}, got {value!r}")
    return v


def _range(lo, hi, lo_open: bool = False) -> str:
    if lo is not None and hi is not None:
        return f"in {'(' if lo_open else '['}{lo}, {hi}]"
    if lo is not None:
        return f"{'>' if lo_open else '>='} {lo}"
    return f"<= {hi}"


def check_new_folder(out: str | Path, what: str, leftovers: tuple[str, ...] = ()) -> None:
    """Refuse to write a new ``what`` over a file or into a folder that holds anything but the
    ``leftovers`` of an interrupted write of it (files it writes before its last one)."""
    p = Path(out)
    if p.exists() and not p.is_dir():
        raise LadybotError(f"{out}: is a file, not a folder; choose another --out")
    if p.is_dir() and any(not (c.name in leftovers or (c.name.startswith(".") and c.name.endswith(".tmp")))
                          for c in p.iterdir()):
        raise LadybotError(f"{out} already exists and is not empty (an existing {what}?); choose another --out")


def check_train_config(cfg) -> None:
    """Every number of a :class:`~ladybot.training.config.TrainConfig`."""
    o, m, lang, r = cfg.optim, cfg.model, cfg.language, cfg.runtime
    check_int("--epochs", o.epochs, 1, EPOCHS_MAX)
    check_int("--batch-size", o.batch_size, 1, BATCH_MAX)
    check_float("--lr", o.lr, 0.0, 10.0, lo_open=True)
    check_float("--lam", m.lam, 0.0, 1e6)
    check_float("--text-mix", lang.text_mix, 0.0, 1.0)
    check_float("--text-noise", lang.text_noise, 0.0, 10.0)
    check_int("--seed", r.seed, 0, SEED_MAX)
    check_int("--threads", r.threads, 0, THREADS_MAX)
    hidden = tuple(m.hidden)
    if not hidden or not all(isinstance(h, int) and not isinstance(h, bool) and 1 <= h <= 65536 for h in hidden):
        raise LadybotError(f"hidden layer widths must be integers in [1, 65536], got {m.hidden!r}")


# Rules for CLI options by argparse ``dest``: (kind, lo, hi). Applied to whatever a subcommand has.
ARG_RULES: dict[str, tuple[str, float | None, float | None]] = {
    "seed": ("int", 0, SEED_MAX),
    "episodes": ("int", 2, 1_000_000),
    "subjects": ("int", 2, 1000),
    "sequences_per_action": ("int", 1, 100_000),
    "sequences": ("int", 1, 1_000_000),
    "seeds": ("int", 1, 1000),
    "workers": ("int", 1, 4096),
    "episode": ("int", 0, None),
    "frame": ("int", 0, None),
    "lookahead": ("float>0", 0.0, 3600.0),
}


def check_args(ns) -> None:
    """Range and finiteness of every option in :data:`ARG_RULES` that ``ns`` carries (``None`` = unset)."""
    for dest, (kind, lo, hi) in ARG_RULES.items():
        value = getattr(ns, dest, None)
        if value is None:
            continue
        name = "--" + dest.replace("_", "-")
        if kind == "int":
            check_int(name, value, lo, hi)  # type: ignore[arg-type]
        else:
            check_float(name, value, lo, hi, lo_open=kind == "float>0")
