"""Slow: the quick profile end to end with the real encoder (data -> train -> eval)."""

import json

import pytest

from ladybot.cli import main


def _train_eval(tmp_path, capsys, predictor: str) -> dict:
    data, run = tmp_path / "data", tmp_path / f"run-{predictor}"
    if not (data / "meta.json").exists():
        assert main(["data", "tabletop", "--out", str(data), "--seed", "5"]) == 0
    assert main(["train", "tabletop", "--data", str(data), "--out", str(run), "--profile", "quick",
                 "--variant", "bag", "--predictor", predictor, "--device", "cpu", "--threads", "1"]) == 0
    capsys.readouterr()
    assert main(["eval", "tabletop", "--run", str(run), "--data", str(data), "--json", "--device", "cpu"]) == 0
    return json.loads(capsys.readouterr().out)


@pytest.mark.slow
def test_quick_profile_selects_the_named_box_and_beats_trivial_predictors(tmp_path, capsys):
    res = _train_eval(tmp_path, capsys, "mlp")
    canon = {r["class"]: r for r in res["rows"] if r["instruction_id"] == "canonical"}
    ref = res["reference"]
    assert canon["linear"]["success"] > 0.9 and canon["circular"]["success"] > 0.9
    assert res["switch_rate"]["canonical"] > 0.85
    for c in ("linear", "circular"):
        # holding the last position is a real baseline: the model must beat it on both classes
        assert canon[c]["pose_error_m"] < ref[c]["last_position_m"]
    assert canon["circular"]["pose_error_m"] < ref["circular"]["constant_velocity_m"]
    assert canon["linear"]["pose_error_m"] < ref["linear"]["window_mean_m"]
    # (on circles the quick MLP is within a few per cent of the window mean, so that is asked of fitres)


@pytest.mark.slow
def test_quick_fitres_beats_the_window_mean_and_stays_near_the_class_aware_fit(tmp_path, capsys):
    res = _train_eval(tmp_path, capsys, "fitres")
    canon = {r["class"]: r for r in res["rows"] if r["instruction_id"] == "canonical"}
    ref = res["reference"]
    assert canon["linear"]["success"] > 0.98 and canon["circular"]["success"] > 0.98
    for c in ("linear", "circular"):
        assert canon[c]["pose_error_m"] < ref[c]["window_mean_m"]
        assert canon[c]["pose_error_m"] < ref[c]["last_position_m"]
        # measured on this data (seed 5): 1.53 x the fit on circles at the quick profile (1.22 x on seed 0),
        # so this asks for the fit's neighbourhood, not for the paper-profile target of 1.25 x
        assert canon[c]["pose_error_m"] < 2.0 * ref[c]["model_fit_m"]
