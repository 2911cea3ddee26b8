"""A reproduction killed with SIGKILL (the whole process group, workers included) at chosen
moments finishes after re-runs with results and weights bitwise equal to an uninterrupted one."""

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


def _kill_when(proc: subprocess.Popen, ready, timeout_s: float = 900) -> None:
    """Kill ``proc`` once ``ready()``; ``timeout_s`` only bounds a hung run. A run resumed after the
    first kill refits the grounded variant's grounder (MPNet on every training and val sentence):
    seconds with a warm embedding cache, a few minutes with a cold one on a loaded 2-core machine."""
    t0 = time.monotonic()
    while not ready():
        assert proc.poll() is None, "finished before the chosen moment"
        assert time.monotonic() - t0 < timeout_s
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()


def _first_epoch_written(out: Path) -> bool:
    return any(p.is_file() for p in out.glob("train-*/checkpoint.json"))


def _eval_started(out: Path) -> bool:
    return any(p.is_file() for p in out.glob("eval-*/progress.json"))


@pytest.mark.slow
def test_reproduction_killed_twice_finishes_bitwise_equal(tmp_path):
    ref = tmp_path / "ref"
    reproduce(ref, CFG, LocalBackend(2), log=lambda m: None)

    out = tmp_path / "killed"
    _kill_when(_start(out), lambda: _first_epoch_written(out))  # mid-training
    _kill_when(_start(out), lambda: _eval_started(out))  # mid-evaluation
    proc = _start(out)
    assert proc.wait(timeout=600) == 0
    assert _results(out) == _results(ref)
    a, b = _weights(out), _weights(ref)
    assert a.keys() == b.keys() and all(torch.equal(a[n][k], b[n][k]) for n in a for k in a[n])
