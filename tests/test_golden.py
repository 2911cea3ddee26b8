"""Golden results: a tiny fixed run must give exactly the rows the pre-refactor code recorded.

``tests/fixtures/golden/grasp.json`` (model mode) and ``grasp_gt.json`` (gt mode) were written by
``ladybot data tabletop --out d --episodes 10 --seed 3 && ladybot train tabletop --data d --out r
--profile quick --epochs 2 --seed 1 --device cpu --threads 1 && ladybot grasp --run r --data d
--sequences 2 --json`` (and ``--mode gt``). Only timings may differ.
"""

from __future__ import annotations

import json
from pathlib import Path

from ladybot.cli import main

GOLDEN = Path(__file__).parent / "fixtures" / "golden"
TIMING_KEYS = {"median_ms", "p99_ms", "step_latency_median_s", "wall_s"}


def _strip(obj):
    """The object without timing/latency fields (they vary run to run)."""
    if isinstance(obj, dict):
        return {k: _strip(v) for k, v in obj.items() if k not in TIMING_KEYS}
    if isinstance(obj, list):
        return [_strip(v) for v in obj]
    return obj


def test_grasp_unchanged(tmp_path, monkeypatch, capsys) -> None:
    monkeypatch.chdir(tmp_path)
    assert main(["data", "tabletop", "--out", "d", "--episodes", "10", "--seed", "3"]) == 0
    assert main(["train", "tabletop", "--data", "d", "--out", "r", "--profile", "quick", "--epochs", "2",
                 "--seed", "1", "--device", "cpu", "--threads", "1"]) == 0
    capsys.readouterr()
    for mode, name in (("model", "grasp.json"), ("gt", "grasp_gt.json")):
        assert main(["grasp", "--run", "r", "--data", "d", "--sequences", "2", "--mode", mode, "--json"]) == 0
        got = json.loads(capsys.readouterr().out)
        want = json.loads((GOLDEN / name).read_text())
        assert _strip(got) == _strip(want), name
