"""Hand task: windows, leave-one-subject-out folds, training/evaluation, report, CLI errors."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from ladybot.cli import main
from ladybot.data.fphab import ACTIONS, HandSequence, load_fphab
from ladybot.data.handgen import HandGenConfig, generate_hands
from ladybot.errors import LadybotError
from ladybot.evaluation.evaluate import evaluate
from ladybot.report.hands import figure4, hands_report
from ladybot.tasks import get_task
from ladybot.training.config import resolve_config
from ladybot.training.loop import train
from ladybot.windows.base import HANDS_WINDOW
from ladybot.windows.hands import hand_windows, usable_sequences, window_pairs


def hand_config(profile: str, **overrides):
    return resolve_config(get_task("hands"), profile, **overrides)


def train_hands(data, run, cfg, **kw):
    return train(get_task("hands"), data, run, cfg, **kw)


def evaluate_hands(run, data, **kw):
    return evaluate(get_task("hands"), run, data, **kw)


def fold_dir(run, s):
    return run / f"fold-{s}"

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def tiny_tree(tmp_path_factory):
    """2 subjects x 2 sequences per action (plus distractors and an empty file)."""
    d = tmp_path_factory.mktemp("hands_tiny")
    generate_hands(HandGenConfig(subjects=2, sequences_per_action=2, seed=5), d)
    return d


@pytest.fixture(scope="module")
def six_tree(tmp_path_factory):
    """6 subjects x 4 sequences per action: enough for a small LOSO run."""
    d = tmp_path_factory.mktemp("hands_six")
    generate_hands(HandGenConfig(subjects=6, sequences_per_action=4, seed=1,
                                 distractor_sequences=1), d)
    return d


def test_window_shapes_reference_and_targets(tiny_tree):
    ds = load_fphab(tiny_tree)
    rng = np.random.default_rng(0)
    w, skipped = hand_windows(ds.sequences, ACTIONS, rng)
    assert skipped == 0
    b = len(w)
    assert b == sum(s.n_frames - 20 for s in ds.sequences)  # k = 19 .. T-2, one L each
    assert w.x.shape == (b, 1, 20, 63) and w.x.dtype == np.float32
    assert w.valid.shape == (b, 2) and w.label.shape == (b, 2)
    assert w.target.shape == (b, 2, 63) and w.future.shape == (b, 2, 63)
    assert w.anchor.shape == (b, 1, 63)
    assert np.all(w.label == np.arange(2)) and np.all(w.valid.sum(axis=1) == 1)
    assert w.lookahead.min() >= 1 and w.lookahead.max() <= 31
    np.testing.assert_allclose(w.lookahead_s, w.lookahead / 30.0, rtol=1e-6)
    # the reference is the wrist at the last window frame: its relative position is zero
    np.testing.assert_allclose(w.x[:, 0, -1, :3], 0.0, atol=1e-6)
    for i in np.random.default_rng(1).choice(b, 25, replace=False):
        s = ds.sequences[w.episode[i]]
        k, L = w.frame[i], w.lookahead[i]
        assert k >= 19 and k + L <= s.n_frames - 1
        c = ACTIONS.index(s.action)
        assert w.valid[i, c]
        np.testing.assert_allclose(w.future[i, c], s.joints[k + L].reshape(63))
        np.testing.assert_allclose(w.anchor[i, 0] + w.target[i, c], w.future[i, c], atol=1e-6)
        np.testing.assert_allclose(w.x[i, 0, 0], (s.joints[k - 19] - s.joints[k, 0]).reshape(63),
                                   atol=1e-6)
    # fresh look-aheads per rng, and mode "all" gives every (k, L) pair
    w2, _ = hand_windows(ds.sequences, ACTIONS, np.random.default_rng(1))
    assert not np.array_equal(w.lookahead, w2.lookahead)
    wa, _ = hand_windows(ds.sequences[:1], ACTIONS, None, mode="all")
    assert len(wa) == window_pairs(ds.sequences[0].n_frames, 20, (1, 31))[0].size


def test_short_sequences_skipped_and_bad_joints():
    rng = np.random.default_rng(0)
    long_ = HandSequence(1, "high_five", "1", rng.normal(size=(60, 21, 3)))
    short = HandSequence(1, "toast_wine", "2", rng.normal(size=(50, 21, 3)))
    w, skipped = hand_windows([long_, short], ACTIONS, rng)
    assert skipped == 1 and len(w) == 40 and np.all(w.episode == 0)
    kept, skip = usable_sequences([long_, short], HANDS_WINDOW)
    assert kept == [long_] and skip == [short]
    with pytest.raises(LadybotError, match="too short"):
        hand_windows([short], ACTIONS, rng)
    bad = long_.joints.copy()
    bad[7, 3, 1] = np.nan
    with pytest.raises(LadybotError, match="NaN"):
        hand_windows([HandSequence(2, "high_five", "3", bad)], ACTIONS, rng)
    with pytest.raises(LadybotError, match="not one of the classes"):
        hand_windows([HandSequence(2, "pour_milk", "4", long_.joints)], ACTIONS, rng)


def test_folds_never_train_on_the_test_subject(six_tree, monkeypatch):
    ds = load_fphab(six_tree)
    seen: dict[int, tuple] = {}

    def fake_train(run_dir, task, make_windows, bags, encoder, cfg, task_config, progress=True):
        seen[task_config["test_subject"]] = (task_config, make_windows(np.random.default_rng(0)))
        return {}

    monkeypatch.setattr("ladybot.training.loop.train_fold", fake_train)
    cfg = hand_config("quick", variant="no-language", threads=1)
    info = train_hands(six_tree, six_tree / "runs_fake", cfg, folds="all", progress=False)
    assert info["folds"] == ["1", "2", "3", "4", "5", "6"] and sorted(seen) == [1, 2, 3, 4, 5, 6]
    for s, (tcfg, w) in seen.items():
        assert s not in tcfg["train_subjects"] and len(tcfg["train_subjects"]) == 5
        train_seqs = [q for q in ds.sequences if q.subject != s]
        assert len(w) == sum(q.n_frames - 20 for q in train_seqs)
        test_frames = {np.round(f.reshape(63), 6).tobytes()
                       for q in ds.sequences if q.subject == s for f in q.joints}
        futures = np.round(w.future[np.arange(len(w)), w.valid.argmax(1)], 6)
        assert not any(f.tobytes() in test_frames for f in futures)
    with pytest.raises(LadybotError, match="subject 9"):
        train_hands(six_tree, six_tree / "runs_fake9", cfg, folds=9, progress=False)
    with pytest.raises(LadybotError, match="input_transform"):
        train_hands(six_tree, six_tree / "runs_bad",
                    hand_config("quick", input_transform="integrate"))


def _check_result(res: dict, folds: list[int]) -> None:
    assert [f["fold"] for f in res["config"]["folds"]] == folds
    assert {r["fold"] for r in res["folds"]} == set(folds)
    for r in res["rows"]:
        assert {"variant", "instruction_id", "class", "instruction", "recognition",
                "pose_error_mm", "n"} <= set(r)
        assert 0.0 <= r["recognition"] <= 1.0
        if r["refused"] == 0.0:  # a refused row has no pose (the fake encoder's unseen sentences)
            assert 0.0 < r["pose_error_mm"] < 500.0
        else:
            assert r["pose_error_mm"] is None and r["recognition"] == 0.0
        if r["instruction_id"] == "canonical":
            assert r["refused"] == 0.0
    ids = [r["instruction_id"] for r in res["rows"]]
    assert ids == ["canonical", "NI1", "NI2", "NI3"] * 2
    assert res["reference"]["constant_velocity"]["pose_error_mm"] > 0


def test_loso_end_to_end_recognises_canonical(six_tree, fake_encoder, tmp_path):
    run = tmp_path / "run"
    # no-bag: the fake encoder's hash embeddings carry no meaning, so only the canonical
    # instruction is a fair test of reading (the bag variant is tested with MiniLM, slow)
    cfg = hand_config("quick", variant="no-bag", threads=1, device="cpu")
    info = train_hands(six_tree, run, cfg, folds=[2, 5], encoder=fake_encoder, progress=False)
    assert info["folds"] == ["2", "5"]
    assert json.loads((run / "run.json").read_text())["folds"] == ["2", "5"]
    for s in (2, 5):
        fold_cfg = json.loads((fold_dir(run, s) / "config.json").read_text())
        assert fold_cfg["task"]["test_subject"] == s
    res = evaluate_hands(run, six_tree, device="cpu", encoder=fake_encoder)
    fig = figure4(run, six_tree, tmp_path / "fig4.png", device="cpu", encoder=fake_encoder)
    _check_result(res, [2, 5])
    assert res["table7"]["canonical"]["recognition"] > 0.9
    for r in res["rows"]:
        if r["instruction_id"] == "canonical":
            assert r["recognition"] > 0.9
    # the model must beat holding the last pose still
    still = res["reference"]["last_pose"]["pose_error_mm"]
    assert res["table7"]["canonical"]["pose_error_mm"] < still
    assert (tmp_path / "fig4.png").stat().st_size > 10_000
    assert fig["frames"] == [20, 30, 40, 50] and len(fig["pose_error_mm"]) == 4
    md = hands_report({"no-bag": res})
    assert "Table 7" in md and "cannot be metres" in md and "1.0000 / 0.4446" in md
    # resuming a finished fold is a no-op; another setup in the same folder is refused
    train_hands(six_tree, run, cfg, folds=2, encoder=fake_encoder, progress=False)
    with pytest.raises(LadybotError, match="other data, windows or hyper-parameters"):
        train_hands(six_tree, run, hand_config("quick", lr=3e-3, threads=1), folds=2,
                    encoder=fake_encoder, progress=False)


def test_cli_train_eval_no_language(six_tree, tmp_path, capsys):
    run = tmp_path / "nl"
    assert main(["train", "hands", "--data", str(six_tree), "--out", str(run), "--variant",
                 "no-language", "--profile", "quick", "--epochs", "2", "--fold", "3",
                 "--threads", "1", "--device", "cpu"]) == 0
    capsys.readouterr()
    assert main(["eval", "hands", "--run", str(run), "--data", str(six_tree), "--json",
                 "--device", "cpu"]) == 0
    res = json.loads(capsys.readouterr().out)
    _check_result(res, [3])
    assert res["config"]["variant"] == "no-language"
    assert (run / "eval.json").is_file() and "Table 7" in (run / "report.md").read_text()


def _tree_with(tmp_path, action: str, text: str):
    d = tmp_path / "Hand_pose_annotation_v1" / "Subject_1" / action / "1"
    d.mkdir(parents=True)
    (d / "skeleton.txt").write_text(text)
    return tmp_path


def test_cli_bad_input_exit_2(tiny_tree, tmp_path, capsys):
    row = " ".join(["0"] + ["1.0"] * 63) + "\n"
    cases = {
        "no_action": (_tree_with(tmp_path / "a", "pour_milk", row * 60), "none of the requested"),
        "nan": (_tree_with(tmp_path / "b", "high_five", row * 5 + row.replace("1.0", "nan", 1)),
                "NaN"),
        "missing": (tmp_path / "does_not_exist", "does not exist"),
    }
    for name, (data, msg) in cases.items():
        code = main(["train", "hands", "--data", str(data), "--out", str(tmp_path / f"r_{name}"),
                     "--variant", "no-language", "--epochs", "1", "--threads", "1"])
        err = capsys.readouterr().err
        assert code == 2, name
        assert err.startswith("ladybot: error:") and msg in err and len(err.splitlines()) == 1
    code = main(["train", "hands", "--data", str(tiny_tree), "--out", str(tmp_path / "r_fold"),
                 "--variant", "no-language", "--epochs", "1", "--fold", "4", "--threads", "1"])
    err = capsys.readouterr().err
    assert code == 2 and "subject 4 is not in the hand data" in err
    code = main(["eval", "hands", "--run", str(tmp_path / "nothing"), "--data", str(tiny_tree)])
    assert code == 2 and "not a run directory" in capsys.readouterr().err


@pytest.mark.slow
def test_loso_all_folds_minilm(tmp_path):
    """All 6 folds, MiniLM, bag variant, quick profile: canonical and NI recognition."""
    data = tmp_path / "data"
    generate_hands(HandGenConfig(subjects=6, sequences_per_action=6, seed=2), data)
    run = tmp_path / "run"
    train_hands(data, run, hand_config("quick", variant="bag", threads=1, device="cpu"),
                progress=False)
    res = evaluate_hands(run, data, paraphrases=True, device="cpu")
    assert [f["fold"] for f in res["config"]["folds"]] == [1, 2, 3, 4, 5, 6]
    assert res["table7"]["canonical"]["recognition"] > 0.9
    assert res["table7"]["noncanonical"]["recognition"] > 0.9
