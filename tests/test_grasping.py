"""Grasp experiments: the LaDyNet adapter, sequences, tables, Figure 3 and the ``ladybot grasp`` CLI."""

from __future__ import annotations

import json
import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from ladybot.cli import main
from ladybot.data.episodes import Episodes, TabletopDataConfig, load_split, write_dataset
from ladybot.errors import LadybotError
from ladybot.experiments.grasp import (
    check_episodes,
    figure3,
    grasp_experiment,
    instruction_for,
    select_sequences,
    sequence_of,
)
from ladybot.language.instructions import load_bags
from ladybot.model.ladynet import ModelSpec, build_model
from ladybot.predictors.ladynet import LaDyNetPredictor
from ladybot.predictors.network import LoadedRun
from ladybot.report.grasp import grasp_tables
from ladybot.training.runs import Run
from ladybot.windows.base import TABLETOP_WINDOW

torch.set_num_threads(1)


def _fake_run(encoder, n_boxes: int = 3, window: int = 50) -> LoadedRun:
    """An untrained model with a fitted (identity) normaliser and the counting fake encoder."""
    spec = ModelSpec(pose_features=n_boxes * window * 3, embed_dim=encoder.dim, n_select=n_boxes, out_dim=3,
                     hidden=(16,), window=window)
    torch.manual_seed(0)
    model = build_model(spec)
    model.fitted.fill_(1.0)
    run = Run(Path("fake-run"), {"train": {}}, model.eval(), torch.device("cpu"))
    return LoadedRun(run, replace(TABLETOP_WINDOW, window=window), encoder, ("linear", "circular"), "tabletop")


def _observed(seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    t = np.arange(51)[None, :, None] / 240.0
    return np.array([0.5, 0.0, 0.0175]) + rng.uniform(-0.1, 0.1, (3, 1, 3)) * [1, 1, 0] + 0.3 * t * [1, 0, 0]


# ------------------------------------------------------------------------------------------ adapter
def test_adapter_returns_softmax_scores_and_an_absolute_position(fake_encoder):
    p = LaDyNetPredictor(_fake_run(fake_encoder), "pick the sliding box")
    obs = _observed()
    scores, pos = p.predict(obs, 0.3)
    assert scores.shape == (3,) and pos.shape == (3,)
    assert scores.sum() == pytest.approx(1.0, abs=1e-6) and np.all(scores >= 0)
    # absolute position = the chosen box's observed position at k plus a (bounded) offset
    assert np.linalg.norm(pos - obs[int(np.argmax(scores)), -1]) < 1.0
    # look-ahead outside the trained range is clamped, not refused
    far, _ = p.predict(obs, 10.0)
    top, _ = p.predict(obs, 150 / 240)
    np.testing.assert_allclose(far, top)
    assert p.embed_calls == 1 and fake_encoder.calls == [["pick the sliding box"]]


def test_adapter_embeds_once_per_episode(fake_encoder, small_data):
    from ladybot.envs.grasp_env import make_grasp_env
    from ladybot.envs.policy import ControllerPolicy, rollout

    d, _, _ = small_data
    eps = load_split(d, "test")
    p = LaDyNetPredictor(_fake_run(fake_encoder), "pick the spinning box")
    policy = ControllerPolicy(p)
    scores = []
    env = make_grasp_env()
    try:
        rollout(env, policy, options={"sequence": sequence_of(eps, 0, 0, "test:0")},
                on_step=lambda *_: policy.scores is not None and scores.append(policy.scores))
    finally:
        env.close()
    assert len(scores) > 10  # many control steps ...
    assert fake_encoder.calls == [["pick the spinning box"]]  # ... one encoder call
    assert np.allclose(np.sum(scores, axis=1), 1.0, atol=1e-5) and np.shape(scores)[1] == 3


def test_adapter_refuses_runs_and_windows_that_do_not_fit(fake_encoder):
    with pytest.raises(LadybotError, match="trained for 4 boxes"):
        LaDyNetPredictor(_fake_run(fake_encoder, n_boxes=4), "x")
    with pytest.raises(LadybotError, match="windows"):
        LaDyNetPredictor(_fake_run(fake_encoder, window=30), "x")
    p = LaDyNetPredictor(_fake_run(fake_encoder), "x")
    with pytest.raises(LadybotError, match=r"\(3, 51, 3\)"):
        p.predict(_observed()[:2], 0.2)
    with pytest.raises(LadybotError, match="empty"):
        LaDyNetPredictor(_fake_run(fake_encoder), "  ")


# ------------------------------------------------------------------------------------------ sequences
def test_check_episodes_refuses_what_the_scene_cannot_hold(small_data):
    d, _, _ = small_data
    eps = load_split(d, "test")
    check_episodes(eps, "ok")
    with pytest.raises(LadybotError, match=r"\(E, 3, T, 3\)"):
        check_episodes(Episodes(**{**eps.arrays(), "positions": eps.positions[:, :2]}), "two boxes")
    short = Episodes(**{**eps.arrays(), "positions": eps.positions[:, :, :300]})
    with pytest.raises(LadybotError, match="too short"):
        check_episodes(short, "short")


def test_sequences_beyond_the_test_split_are_fresh_and_unseen(small_data):
    d, _, _ = small_data
    eps, labels = select_sequences(d, "circular", 3)
    assert labels[0].startswith("test:") and all(x.startswith("fresh:") for x in labels[1:])
    assert np.all(eps.target_class == 1) and len(eps) == 3
    train = load_split(d, "train")
    assert not np.isin(eps.episode_seed, train.episode_seed).any()


def test_instruction_classes():
    bags = load_bags("tabletop")
    assert instruction_for(bags.canonical["circular"]).cls == "circular"
    ni = instruction_for(bags.test["linear"][2])
    assert (ni.cls, ni.id) == ("linear", "NI3")
    assert instruction_for("grab it", "linear").cls == "linear"
    with pytest.raises(LadybotError, match="--class"):
        instruction_for("grab it")
    with pytest.raises(LadybotError, match="unknown class"):
        instruction_for("grab it", "upward")  # rest and none are classes now; an unknown one is not


# ------------------------------------------------------------------------------------------ tables
def _row(cls, mode, noise, iid, s, w, f, n=10):
    from ladybot.stats import wilson_interval

    return {"class": cls, "mode": mode, "noise": noise, "instruction_id": iid, "instruction": "t",
            "sequences": n, "success": s, "success_ci": list(wilson_interval(round(s * n), n)),
            "wrong_pick": w, "fail_pick": f}


def test_grasp_tables_show_ours_beside_the_papers():
    bag = [_row(c, "gt", "none", "canonical", 1.0, 0, 0) for c in ("linear", "circular")]
    bag += [_row(c, "model", n, "canonical", 0.9, 0.1, 0) for c in ("linear", "circular") for n in ("none", "low")]
    bag += [_row("circular", "model", "none", "NI4", 0.3, 0.7, 0.0)]
    nobag = [_row("linear", "model", "high", "canonical", 0.8, 0.0, 0.2)]
    md = grasp_tables(bag, nobag)
    assert "Table 3" in md and "Table 5" in md and "Wilson" in md and "wide" in md
    t3, t5 = md.split("Table 5")
    assert "| GT poses | LB | LB + low noise | LB + high noise | LB + NI 1" in t3
    assert "GT poses" not in t5
    # paper's Table 3 circular NI 4 and Table 5 linear NI 2 reference cells
    assert "0.3 / 0.7 / 0.0" in t3 and "0.2 / 0.8 / 0.0" in t5
    assert "0.90 / 0.10 / 0.00 (9/10; 0.60–0.98)" in t3
    assert "0.80 / 0.00 / 0.20 (8/10; 0.49–0.94)" in t5
    assert t3.count("(ours)") == 2 and t3.count("(paper)") == 2
    assert "| — |" in t3  # columns not run are marked, not invented


# ------------------------------------------------------------------------------------------ trained run
@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """A 1-epoch run on a tiny data set (8 train, 2 test episodes), with the real default encoder."""
    d = tmp_path_factory.mktemp("grasp")
    assert main(["data", "tabletop", "--out", str(d / "data"), "--episodes", "10"]) == 0
    assert main(["train", "tabletop", "--data", str(d / "data"), "--out", str(d / "run"), "--profile", "quick",
                 "--epochs", "1", "--device", "cpu", "--threads", "1", "--variant", "bag"]) == 0
    return d


def test_gt_experiment_grasps_one_sequence_per_class(trained):
    res = grasp_experiment(trained / "run", trained / "data", mode="gt", sequences=1, progress=False)
    assert [(r["class"], r["mode"], r["success"]) for r in res["rows"]] == [("linear", "gt", 1.0),
                                                                            ("circular", "gt", 1.0)]
    assert all(e["outcome"] == "success" and e["grasp_frame"] <= 399 for e in res["episodes"])
    assert res["rows"][0]["success_ci"][1] == 1.0 and res["config"]["controller"]["alpha"] > 0


def _records(res: dict) -> tuple[list, list]:
    """Rows and episode records without their wall times."""
    timing = {"wall_s", "step_latency_median_s"}
    return res["rows"], [{k: v for k, v in e.items() if k not in timing} for e in res["episodes"]]


@pytest.mark.slow
def test_workers_give_the_serial_records(trained):
    kw = {"sequences": 3, "noise": "high", "progress": False}  # 2 test + 1 fresh sequence per class
    serial = grasp_experiment(trained / "run", trained / "data", **kw)
    parallel = grasp_experiment(trained / "run", trained / "data", workers=2, **kw)
    assert _records(parallel) == _records(serial) and len(serial["episodes"]) == 6
    assert parallel["config"]["workers"] == 2 and "workers" not in serial["config"]
    with pytest.raises(LadybotError, match="workers"):
        grasp_experiment(None, trained / "data", mode="gt", sequences=1, progress=False, workers=0)


@pytest.mark.slow
def test_cli_grasp_json_rows(trained, capsys):
    assert main(["grasp", "--run", str(trained / "run"), "--data", str(trained / "data"), "--sequences", "1",
                 "--noise", "low", "--instruction", "grab the sliding thing", "--class", "linear", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out) == {"rows", "config", "per_episode", "aggregated"} and len(out["rows"]) == 1
    row = out["rows"][0]
    assert {"class", "mode", "noise", "instruction_id", "instruction", "sequences", "success", "success_ci",
            "wrong_pick", "fail_pick"} <= set(row)
    assert row["noise"] == "low" and row["noise_sigma_m"] == 0.001 and row["class"] == "linear"
    assert row["success"] + row["wrong_pick"] + row["fail_pick"] + row["knocked"] == pytest.approx(1.0)
    assert out["config"]["step_latency"]["steps"] > 0


def _err(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert err and err[-1].startswith("ladybot: error: ")
    assert "Traceback" not in "\n".join(err)
    return err[-1]


def test_cli_grasp_bad_inputs_exit_2(trained, tmp_path, capsys):
    run, data = str(trained / "run"), str(trained / "data")
    bad = tmp_path / "bad.tsv"
    bad.write_text("linear\tpick the sliding one\nupward\tpick the flying one\n")
    assert main(["grasp", "--run", run, "--data", data, "--instructions", str(bad)]) == 2
    assert "unknown class 'upward'" in _err(capsys)

    boxes = tmp_path / "run4"
    shutil.copytree(run, boxes)
    cfg = json.loads((boxes / "config.json").read_text())
    cfg["model"]["n_select"] = 4
    (boxes / "config.json").write_text(json.dumps(cfg))
    assert main(["grasp", "--run", str(boxes), "--data", data]) == 2
    _err(capsys)

    enc = tmp_path / "run-enc"
    shutil.copytree(run, enc)
    cfg = json.loads((enc / "config.json").read_text())
    cfg["encoder"]["key"] = "another-encoder"
    (enc / "config.json").write_text(json.dumps(cfg))
    assert main(["grasp", "--run", str(enc), "--data", data]) == 2
    assert "not the config these weights were trained with" in _err(capsys)  # an edited config.json is refused

    short = tmp_path / "short"
    write_dataset(short, TabletopDataConfig(episodes=10, n_frames=300), progress=False)
    assert main(["grasp", "--run", run, "--data", str(short), "--mode", "gt"]) == 2
    assert "too short" in _err(capsys)

    assert main(["grasp", "--run", run, "--data", str(short)]) == 2  # not the data the run was trained on
    assert "hash" in _err(capsys)
    assert main(["grasp", "--run", run, "--data", data, "--instruction", "grab it"]) == 2
    assert "--class" in _err(capsys)
    assert main(["grasp", "--run", run, "--data", data, "--noise", "loud"]) == 2
    _err(capsys)
    assert main(["grasp", "--run", run, "--data", data, "--workers", "0"]) == 2
    assert "--workers" in _err(capsys)
    assert main(["grasp", "--run", run, "--data", data, "--mode", "gt", "--workers", "2", "--gui"]) == 2
    assert "--workers" in _err(capsys)


@pytest.mark.slow
def test_figure3_and_gif(trained, tmp_path):
    out = figure3(trained / "run", trained / "data", tmp_path / "fig3.png", episode=0, mode="model",
                  record=tmp_path / "ep.gif", record_every=12)
    assert (tmp_path / "fig3.png").stat().st_size > 10_000 and out["steps"] == [52, 62, 72]
    assert (tmp_path / "ep.gif").read_bytes()[:6] in (b"GIF89a", b"GIF87a")


def test_gt_mode_needs_no_model(small_data):
    d, _, _ = small_data
    res = grasp_experiment(None, d, mode="gt", sequences=1, progress=False,
                           instructions=[instruction_for("x", "circular")])
    assert res["rows"][0]["success"] == 1.0 and res["config"]["run"] is None
    with pytest.raises(LadybotError, match="needs a run"):
        grasp_experiment(None, d, mode="model", sequences=1, progress=False)


def test_cli_grasp_gui_without_display_is_one_line_error(trained, monkeypatch, capsys):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert main(["grasp", "--run", str(trained / "run"), "--data", str(trained / "data"), "--mode", "gt",
                 "--sequences", "1", "--gui"]) == 2
    assert "--gui needs a display" in _err(capsys)


def test_rows_record_fresh_sequences_and_their_seeds(small_data):
    d, _, _ = small_data
    res = grasp_experiment(None, d, mode="gt", sequences=2, progress=False,
                           instructions=[instruction_for("x", "linear")])
    row = res["rows"][0]
    assert row["sequences"] == 2 and row["test_sequences"] == 1 and len(row["fresh_episode_seeds"]) == 1
    assert not np.isin(row["fresh_episode_seeds"], load_split(d, "train").episode_seed).any()
    lo, hi = row["success_ci"]
    assert 0.0 <= lo <= row["success"] <= hi <= 1.0


def test_filter_grasp_suite_rows_sit_beside_ladynet(trained):
    from ladybot.experiments.grasp_filters import filter_grasp_suite, filter_grasp_table

    res = filter_grasp_suite(trained / "run", trained / "data", filters=("imm_language",), noises=("none",),
                             sequences=1, progress=False)
    assert [(r["predictor"], r["class"], r["noise"]) for r in res["rows"]] == [
        ("imm_language", "linear", "none"), ("imm_language", "circular", "none")]
    assert all(r["success"] + r["wrong_pick"] + r["fail_pick"] == pytest.approx(1.0) for r in res["rows"])
    assert res["config"]["grounded"] == {load_bags("tabletop").canonical[c]: c for c in ("linear", "circular")}
    assert res["config"]["filter_fits"]["0"]["fit"]["split"] == "train"
    ladynet = [{**r, "predictor": "ladynet"} for r in res["rows"]]
    table = filter_grasp_table(ladynet, res["rows"])
    assert table.count("| linear |") == 2 and "| linear | language-primed IMM |" in table
    assert "| linear | LaDyNet |" in table and "| — | — |" in table  # noise low/high not run: marked, not invented
    with pytest.raises(LadybotError, match="unknown filter"):
        filter_grasp_suite(trained / "run", trained / "data", filters=("particle",), sequences=1, progress=False)


# ------------------------------------------------------------------------------------------ --record
def _video_frames(path) -> tuple[int, str]:
    import imageio.v2 as imageio

    reader = imageio.get_reader(path)
    try:
        return reader.count_frames(), reader.get_meta_data()["codec"]
    finally:
        reader.close()


def test_cli_model_mode_record_writes_an_mp4_and_prints_the_table(trained, tmp_path, capsys):
    """``ladybot grasp --run RUN --data DATA --record ep.mp4`` (model mode): the rows' table, then
    an H.264 video of the first sequence."""
    video = tmp_path / "ep.mp4"
    capsys.readouterr()
    assert main(["grasp", "--run", str(trained / "run"), "--data", str(trained / "data"), "--sequences", "1",
                 "--record", str(video)]) == 0
    out = capsys.readouterr().out.splitlines()
    rows = [line for line in out if line.startswith(("linear ", "circular "))]
    assert len(rows) == 2 and all(" model " in line and "(n=1)" in line for line in rows)
    assert f"record: {video}" in out
    frames, codec = _video_frames(video)
    assert codec == "h264" and frames > 10


def _without_circular_test_episodes(src: Path, dst: Path) -> Path:
    """A copy of the data folder ``src`` whose test split holds its linear episodes only."""
    from ladybot.data.episodes import dataset_hash
    from ladybot.io import hash_arrays, write_npz

    shutil.copytree(src, dst)
    test = load_split(dst, "test")
    linear = test.select(np.flatnonzero(test.target_class == 0))
    write_npz(dst / "test.npz", linear.arrays())
    meta = json.loads((dst / "meta.json").read_text())
    meta["splits"]["test"] = {"episodes": len(linear), "hash": hash_arrays(linear.arrays())}
    meta["hash"] = dataset_hash(meta)
    (dst / "meta.json").write_text(json.dumps(meta))
    return dst


def test_cli_record_of_a_fresh_first_sequence(small_data, tmp_path, capsys):
    """When the first row's first sequence is a fresh one (the test split holds no episode of its
    class), --record records it; --figure (Figure 3 is drawn on a test-split sequence) is refused
    in one line before any sequence runs."""
    d = _without_circular_test_episodes(small_data[0], tmp_path / "d")
    base = ["grasp", "--data", str(d), "--mode", "gt", "--sequences", "1", "--instruction", "x", "--class", "circular"]
    video = tmp_path / "fresh.gif"
    capsys.readouterr()
    assert main([*base, "--record", str(video), "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["rows"][0]["test_sequences"] == 0 and len(res["rows"][0]["fresh_episode_seeds"]) == 1
    assert video.read_bytes()[:6] in (b"GIF89a", b"GIF87a")

    assert main([*base, "--figure", str(tmp_path / "f.png")]) == 2
    assert "fresh" in _err(capsys) and not (tmp_path / "f.png").exists()


def test_cli_record_path_is_checked_before_any_sequence_runs(small_data, tmp_path, capsys, monkeypatch):
    import ladybot.experiments.grasp as grasp

    monkeypatch.setattr(grasp, "grasp_experiment", lambda *a, **k: pytest.fail("the experiment ran"))
    base = ["grasp", "--data", str(small_data[0]), "--mode", "gt", "--sequences", "1", "--record"]
    assert main([*base, str(tmp_path / "ep.avi")]) == 2
    assert "video is written as .mp4 or .gif" in _err(capsys)
    (tmp_path / "file").write_text("x")
    assert main([*base, str(tmp_path / "file" / "ep.mp4")]) == 2
    assert "is a file, not a folder" in _err(capsys)
