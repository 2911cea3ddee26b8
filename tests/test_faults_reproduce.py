"""A reproduction killed with SIGKILL (the whole process group, workers included) or stopped
with Ctrl-C (SIGINT to the group, as a terminal sends it) at chosen moments finishes after
re-runs with results and weights bitwise equal to an uninterrupted one (one reference run)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
from test_reproduce import _results, _weights  # the same comparison helpers as the reproduction tests

from ladybot.pipeline.backends import LocalBackend
from ladybot.pipeline.stages import ReproduceConfig, reproduce

ARGS = ["--only", "tabletop", "--episodes", "10", "--epochs", "3", "--workers", "2"]
CFG = ReproduceConfig(only=("tabletop",), episodes=10, epochs=3)
SRC = str(Path(__file__).parents[1] / "src")


def _start(out: Path) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([SRC, os.environ.get("PYTHONPATH", "")])}
    return subprocess.Popen([sys.executable, "-m", "ladybot.cli", "reproduce", "--out", str(out), *ARGS], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)


def _kill_when(proc: subprocess.Popen, ready, timeout_s: float = 900, sig: int = signal.SIGKILL) -> int:
    """Kill ``proc`` once ``ready()``; ``timeout_s`` only bounds a hung run (the grounded variant's
    grounder is fitted once per machine: about a minute with a cold token cache on a loaded 2-core
    machine, read back after that)."""
    t0 = time.monotonic()
    while not ready():
        assert proc.poll() is None, "finished before the chosen moment"
        assert time.monotonic() - t0 < timeout_s
        time.sleep(0.05)
    os.killpg(proc.pid, sig)
    return proc.wait(timeout=None if sig == signal.SIGKILL else 5)  # Ctrl-C ends the run within 5 s


def _first_epoch_written(out: Path) -> bool:
    return any(p.is_file() for p in out.glob("train-*/checkpoint.json"))


def _eval_started(out: Path) -> bool:
    return any(p.is_file() for p in out.glob("eval-*/progress.json"))


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Path:
    ref = tmp_path_factory.mktemp("ref")
    reproduce(ref, CFG, LocalBackend(2), log=lambda m: None)
    return ref


def _assert_equal_to(out: Path, ref: Path) -> None:
    assert _results(out) == _results(ref)
    a, b = _weights(out), _weights(ref)
    assert a.keys() == b.keys() and all(torch.equal(a[n][k], b[n][k]) for n in a for k in a[n])


@pytest.mark.slow
def test_reproduction_killed_twice_finishes_bitwise_equal(reference, tmp_path):
    out = tmp_path / "killed"
    _kill_when(_start(out), lambda: _first_epoch_written(out))  # mid-training
    _kill_when(_start(out), lambda: _eval_started(out))  # mid-evaluation
    proc = _start(out)
    assert proc.wait(timeout=600) == 0
    _assert_equal_to(out, reference)


@pytest.mark.slow
def test_reproduction_stopped_by_ctrl_c_twice_resumes_to_the_same_tables(reference, tmp_path):
    """Ctrl-C mid-training and mid-evaluation, each ending the run (workers included) with exit
    130 within 5 s; the third run finishes with the uninterrupted run's tables and weights."""
    out = tmp_path / "interrupted"
    assert _kill_when(_start(out), lambda: _first_epoch_written(out), sig=signal.SIGINT) == 130
    assert _kill_when(_start(out), lambda: _eval_started(out), sig=signal.SIGINT) == 130
    assert not list(out.rglob("*.tmp"))
    proc = _start(out)
    assert proc.wait(timeout=600) == 0
    _assert_equal_to(out, reference)
