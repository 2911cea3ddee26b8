"""Slow: the quick profile end to end with the real encoder (data -> train -> eval)."""

import json

import pytest

from ladybot.cli import main


@pytest.mark.slow
def test_quick_profile_selects_the_named_box(tmp_path, capsys):
    data, run = tmp_path / "data", tmp_path / "run"
    assert main(["data", "tabletop", "--out", str(data), "--seed", "5"]) == 0
    assert main(["train", "tabletop", "--data", str(data), "--out", str(run), "--profile", "quick",
                 "--device", "cpu"]) == 0
    capsys.readouterr()
    assert main(["eval", "tabletop", "--run", str(run), "--data", str(data), "--json", "--device", "cpu"]) == 0
    res = json.loads(capsys.readouterr().out)
    canon = {r["class"]: r for r in res["rows"] if r["instruction_id"] == "canonical"}
    assert canon["linear"]["success"] > 0.9 and canon["circular"]["success"] > 0.9
    # a trained model beats the constant-velocity reference on circles and follows the words
    assert canon["circular"]["pose_error_m"] < res["reference"]["circular"]["constant_velocity_m"]
    assert res["switch_rate"]["canonical"] > 0.85
