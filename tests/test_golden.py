"""Results unchanged: a fixed tiny run gives exactly the figures recorded in ``tests/fixtures/golden``.

The golden files were written by the code before the architecture refactor, with the commands
below (CPU, one thread, fixed seeds). A refactor must reproduce them: counts, classes and every
other value exactly, floats to :data:`REL` (another CPU's vector kernels move a float32 network's
outputs in the ninth digit: a pose error of 0.17836788494655478 reads 0.17836788494487754 on this
project's newer CI machine, with the same code). A change that is meant to move a number
regenerates the file in a commit that says why.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from ladybot.cli import main

GOLDEN = Path(__file__).parent / "fixtures" / "golden"
VOLATILE = {"config", "step_latency", "step_latency_median_s", "wall_s", "figure", "figure4"}
"""Keys that hold paths, versions or timings: everything else must be equal."""
ADDED = {"refused", "control: other action's words"}
"""Keys issue 9 added beside the recorded figures (refusal shares, the hand control row); the
recorded figures themselves must still be equal."""


def _without(obj, drop: set[str]):
    """``obj`` with the keys in ``drop`` removed at every depth."""
    if isinstance(obj, dict):
        return {k: _without(v, drop) for k, v in obj.items() if k not in drop}
    if isinstance(obj, list):
        return [_without(v, drop) for v in obj]
    return obj


REL = 1e-6
"""Relative tolerance of a float against its golden value (the CPU-kernel noise is ~1e-9)."""


def _diff(got, want, where: str = "") -> str | None:
    """Where ``got`` first differs from ``want`` (floats to :data:`REL`), or None."""
    if isinstance(want, dict):
        if not isinstance(got, dict) or set(got) != set(want):
            return f"{where}: keys {sorted(got) if isinstance(got, dict) else got!r} != {sorted(want)}"
        return next((d for k in want if (d := _diff(got[k], want[k], f"{where}.{k}"))), None)
    if isinstance(want, list):
        if not isinstance(got, list) or len(got) != len(want):
            return f"{where}: {got!r} != {want!r}"
        return next((d for i, (a, b) in enumerate(zip(got, want)) if (d := _diff(a, b, f"{where}[{i}]"))), None)
    if isinstance(want, float) and isinstance(got, (int, float)) and not isinstance(got, bool):
        return None if math.isclose(got, want, rel_tol=REL, abs_tol=1e-12) else f"{where}: {got!r} != {want!r}"
    return None if got == want and type(got) is type(want) else f"{where}: {got!r} != {want!r}"


def test_the_golden_comparison_fails_on_a_real_change():
    want = {"rows": [{"success": 0.5, "n": 3, "pose_error_m": 0.1783678849}]}
    assert _diff({"rows": [{"success": 0.5, "n": 3, "pose_error_m": 0.1783678851}]}, want) is None
    assert _diff({"rows": [{"success": 0.5, "n": 3, "pose_error_m": 0.1784}]}, want) is not None
    assert _diff({"rows": [{"success": 0.5, "n": 4, "pose_error_m": 0.1783678849}]}, want) is not None
    assert _diff({"rows": [{"success": 0.5, "n": 3}]}, want) is not None


def _numbers(obj):
    """The recorded figures only (no config, paths, versions, timings)."""
    return _without(obj, VOLATILE | ADDED)


def _run_json(capsys, argv: list[str]) -> dict:
    capsys.readouterr()
    assert main(argv) == 0
    return json.loads(capsys.readouterr().out)


@pytest.mark.slow
def test_tabletop_eval_and_grasp_unchanged(tmp_path, capsys):
    d, r = str(tmp_path / "d"), str(tmp_path / "r")
    assert main(["data", "tabletop", "--out", d, "--episodes", "10", "--seed", "3"]) == 0
    assert main(["train", "tabletop", "--data", d, "--out", r, "--profile", "quick", "--epochs", "2", "--seed", "1",
                 "--device", "cpu", "--threads", "1", "--variant", "bag"]) == 0  # the paper's variant, as recorded
    ev = _run_json(capsys, ["eval", "tabletop", "--run", r, "--data", d, "--json", "--device", "cpu"])
    assert _diff(_numbers(ev), _numbers(json.loads((GOLDEN / "eval.json").read_text()))) is None
    for mode, name in (("model", "grasp.json"), ("gt", "grasp_gt.json")):
        got = _run_json(capsys, ["grasp", "--run", r, "--data", d, "--sequences", "2", "--mode", mode, "--json"])
        assert _diff(_numbers(got), _numbers(json.loads((GOLDEN / name).read_text()))) is None, mode


@pytest.mark.slow
def test_hands_eval_unchanged(tmp_path, capsys):
    h, r = str(tmp_path / "h"), str(tmp_path / "hr")
    assert main(["data", "hands", "--out", h, "--subjects", "2", "--sequences-per-action", "3", "--seed", "2"]) == 0
    assert main(["train", "hands", "--data", h, "--out", r, "--profile", "quick", "--epochs", "1", "--seed", "1",
                 "--device", "cpu", "--threads", "1"]) == 0
    got = _run_json(capsys, ["eval", "hands", "--run", r, "--data", h, "--json", "--device", "cpu"])
    assert _diff(_numbers(got), _numbers(json.loads((GOLDEN / "hands.json").read_text()))) is None


TIMING_KEYS = {"median_ms", "p99_ms", "step_latency_median_s", "wall_s", "real_time_factor"}


def _untimed(obj):
    """The object without timing/latency fields (they vary run to run); config stays compared."""
    return _without(obj, TIMING_KEYS | ADDED)


def test_grasp_unchanged(tmp_path, monkeypatch, capsys) -> None:
    """``grasp.json`` (model mode) and ``grasp_gt.json`` (gt mode), rows and config (controller
    defaults, sequence counts) minus timings, from ``ladybot data tabletop --out d --episodes 10
    --seed 3``, ``train ... --profile quick --epochs 2 --seed 1``, ``grasp --sequences 2 --json``."""
    monkeypatch.chdir(tmp_path)
    assert main(["data", "tabletop", "--out", "d", "--episodes", "10", "--seed", "3"]) == 0
    assert main(["train", "tabletop", "--data", "d", "--out", "r", "--profile", "quick", "--epochs", "2",
                 "--seed", "1", "--device", "cpu", "--threads", "1", "--variant", "bag"]) == 0
    for mode, name in (("model", "grasp.json"), ("gt", "grasp_gt.json")):
        got = _run_json(capsys, ["grasp", "--run", "r", "--data", "d", "--sequences", "2", "--mode", mode, "--json"])
        want = json.loads((GOLDEN / name).read_text())
        assert _untimed(got) == _untimed(want), name
