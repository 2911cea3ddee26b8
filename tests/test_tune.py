"""``ladybot tune grasp``: grid on the training split, the choice rule, committed defaults."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from ladybot.cli import main
from ladybot.errors import LadybotError
from ladybot.experiments.tune import choose, tune_grasp
from ladybot.sim.controller import ControllerConfig

RESULTS = Path(__file__).parents[1] / "results" / "tune_grasp.json"


def test_choice_rule_prefers_successes_then_a_plateau_then_early_grasps() -> None:
    def row(order, i, s, f):
        return {"order": order, "index": [i, 0, 0], "successes": s, "grasp_frame_median": f}

    # a line of 6 points: 4 ties at 10; points 2 and 3 sit inside the plateau, 3 grasps earlier
    grid = [row(0, 0, 5, 90.0), row(1, 1, 10, 100.0), row(2, 2, 10, 200.0), row(3, 3, 10, 150.0),
            row(4, 4, 10, 120.0), row(5, 5, 9, 100.0)]
    assert choose(grid)["order"] == 3
    grid[5].update(successes=10, grasp_frame_median=130.0)  # now 4 is inside too, and earliest
    assert choose(grid)["order"] == 4
    with pytest.raises(LadybotError):
        choose([])


def test_tune_runs_on_the_training_split_and_writes_grid_and_choice(small_data, tmp_path) -> None:
    d, _, _ = small_data
    out = tmp_path / "tune.json"
    res = tune_grasp(d, out, episodes=1, alphas=(0.5,), betas=(0.05,), funnels=((0.012, 0.06), (0.025, 0.08)),
                     smoothings=(0.0,))
    saved = json.loads(out.read_text())
    assert saved["choice"] == res["choice"] and len(saved["grid"]) == 2
    assert saved["config"]["split"] == "train" and saved["config"]["episodes_per_class"] == 1
    assert all(r["episodes"] == 2 for r in saved["grid"])
    assert res["choice"] == {k: choose(res["grid"])[k] for k in res["choice"]}
    with pytest.raises(LadybotError, match="training split has"):
        tune_grasp(d, None, episodes=50)


def test_a_grasp_past_the_joint_speed_limit_is_not_a_success(small_data, monkeypatch) -> None:
    """The tuning counts a grasp whose joints exceeded 180 deg/s as over_speed, not success."""
    import ladybot.experiments.tune as tune
    from ladybot.sim.arm import JOINT_SPEED_LIMIT

    d, _, _ = small_data
    real = tune.rollout
    speeds = iter([JOINT_SPEED_LIMIT + 0.5, JOINT_SPEED_LIMIT - 0.5])

    def run(*args, **kwargs):
        return {**real(*args, **kwargs), "outcome": "success", "max_joint_speed": next(speeds)}

    monkeypatch.setattr(tune, "rollout", run)
    res = tune_grasp(d, None, episodes=1, alphas=(0.5,), betas=(0.05,), funnels=((0.025, 0.08),), smoothings=(0.8,))
    (row,) = res["grid"]
    assert row["successes"] == 1
    assert row["counts"] == {"linear": {"over_speed": 1}, "circular": {"success": 1}}


def test_cli_tune_refuses_a_folder_without_data(tmp_path, capsys) -> None:
    assert main(["tune", "grasp", "--data", str(tmp_path), "--out", str(tmp_path / "t.json")]) == 2
    assert "meta.json" in capsys.readouterr().err


def test_committed_defaults_equal_the_tuning_output() -> None:
    choice = json.loads(RESULTS.read_text())["choice"]
    cfg = ControllerConfig()
    assert {k: getattr(cfg, k) for k in choice} == choice
