"""Hand data: F-PHAB loader, generated sequences, folds, windows."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ladybot.data import fphab, handgen
from ladybot.errors import LadybotError
from ladybot.evaluation.metrics import pose_errors
from ladybot.windows import hands as hw
from ladybot.windows.base import HANDS_WINDOW

# --------------------------------------------------------------------------- helpers


def _write_seq(tree: Path, subject: int, action: str, seq: str, joints_mm: np.ndarray) -> Path:
    d = tree / f"Subject_{subject}" / action / seq
    d.mkdir(parents=True, exist_ok=True)
    f = d / "skeleton.txt"
    rows = [" ".join([str(t)] + [f"{v:.4f}" for v in fr.ravel()]) for t, fr in enumerate(joints_mm)]
    f.write_text("\n".join(rows) + ("\n" if rows else ""))
    return f


def _pose_mm(T: int, offset: float) -> np.ndarray:
    """(T, 21, 3) millimetres: joint j at (offset + t, j, -j)."""
    t = np.arange(T, dtype=float)[:, None]
    j = np.arange(21, dtype=float)[None, :]
    return np.stack([offset + t + 0 * j, j + 0 * t, -j + 0 * t], axis=-1)


@pytest.fixture
def small_tree(tmp_path: Path) -> Path:
    tree = tmp_path / "fphab" / "Hand_pose_annotation_v1"
    _write_seq(tree, 1, "high_five", "1", _pose_mm(30, 100.0))
    _write_seq(tree, 1, "toast_wine", "1", _pose_mm(25, 200.0))
    _write_seq(tree, 1, "toast_wine", "2", _pose_mm(0, 0.0))  # empty file
    _write_seq(tree, 2, "high_five", "2", _pose_mm(12, 300.0))
    _write_seq(tree, 2, "high_five", "10", _pose_mm(40, 400.0))
    _write_seq(tree, 2, "pour_milk", "1", _pose_mm(20, 500.0))  # not requested
    _write_seq(tree, 3, "toast_wine", "1", _pose_mm(33, 600.0))
    return tmp_path / "fphab"


@pytest.fixture(scope="module")
def generated(tmp_path_factory: pytest.TempPathFactory) -> tuple[handgen.HandGenConfig, Path]:
    cfg = handgen.HandGenConfig(subjects=3, sequences_per_action=12, seed=7, distractor_sequences=2)
    out = tmp_path_factory.mktemp("gen")
    handgen.generate_hands(cfg, out)
    return cfg, out


# --------------------------------------------------------------------------- constants


def test_joint_order_and_tree() -> None:
    assert len(fphab.JOINTS) == 21 and len(fphab.PARENTS) == 21 and len(fphab.BONES) == 20
    assert fphab.JOINTS[0] == "Wrist" and fphab.JOINTS[8] == "TTIP" and fphab.JOINTS[20] == "PTIP"
    assert fphab.PARENTS[0] == -1
    assert all(0 <= p < c for c, p in enumerate(fphab.PARENTS) if c)
    for mcp, pip, dip, tip in fphab.FINGER_CHAINS:
        assert fphab.PARENTS[mcp] == 0 and fphab.PARENTS[pip] == mcp
        assert fphab.PARENTS[dip] == pip and fphab.PARENTS[tip] == dip
        assert fphab.JOINTS[mcp][0] == fphab.JOINTS[tip][0]  # same finger letter
    assert fphab.ACTIONS == ("high_five", "toast_wine") and fphab.FPS == 30


# --------------------------------------------------------------------------- loader


def test_loader_reads_requested_actions_in_metres(small_tree: Path) -> None:
    ds = fphab.load_fphab(small_tree)
    assert ds.subjects() == [1, 2, 3]
    assert [(s.subject, s.action, s.name) for s in ds.sequences] == [
        (1, "high_five", "1"), (1, "toast_wine", "1"),
        (2, "high_five", "2"), (2, "high_five", "10"),
        (3, "toast_wine", "1"),
    ]  # fmt: skip
    seq = ds.sequences[0]
    assert seq.joints.shape == (30, 21, 3) and seq.joints.dtype == np.float64
    np.testing.assert_allclose(seq.joints, _pose_mm(30, 100.0) / 1000.0)
    summ = ds.summary()
    assert summ.subjects == (1, 2, 3)
    assert summ.sequences == {"high_five": 3, "toast_wine": 2}
    assert summ.frames == {"high_five": 30 + 12 + 40, "toast_wine": 25 + 33}
    assert summ.sequences_per_subject == {1: 2, 2: 2, 3: 1}
    assert summ.skipped_empty == 1 and summ.skipped_short == 0
    assert "pour_milk" not in summ.sequences
    text = str(summ)
    assert "3 subjects" in text and "1 empty" in text
    assert summ.as_dict()["sequences_per_subject"] == {"1": 2, "2": 2, "3": 1}


def test_loader_accepts_annotation_folder_and_action_filter(small_tree: Path) -> None:
    ds = fphab.load_fphab(small_tree / "Hand_pose_annotation_v1", actions=["pour_milk"])
    assert [(s.subject, s.action) for s in ds.sequences] == [(2, "pour_milk")]
    assert ds.summary().sequences == {"pour_milk": 1}


def test_loader_skips_short_sequences(small_tree: Path) -> None:
    ds = fphab.load_fphab(small_tree, min_frames=26)
    assert sorted(s.n_frames for s in ds.sequences) == [30, 33, 40]
    assert ds.skipped_short == 2 and ds.skipped_empty == 1
    assert ds.summary().skipped_short == 2
    with pytest.raises(LadybotError, match="no usable"):
        fphab.load_fphab(small_tree, min_frames=1000)


def test_loader_wrong_columns_names_file_and_count(small_tree: Path) -> None:
    tree = small_tree / "Hand_pose_annotation_v1"
    bad = tree / "Subject_3" / "toast_wine" / "2" / "skeleton.txt"
    bad.parent.mkdir(parents=True)
    bad.write_text("0 " + " ".join(["1.0"] * 60) + "\n")
    with pytest.raises(LadybotError) as e:
        fphab.load_fphab(small_tree)
    msg = str(e.value)
    assert str(bad) in msg and "61 columns" in msg and "64" in msg and "\n" not in msg


def test_loader_rejects_nan_and_text(small_tree: Path) -> None:
    tree = small_tree / "Hand_pose_annotation_v1"
    f = _write_seq(tree, 4, "high_five", "1", _pose_mm(5, 0.0))
    lines = f.read_text().splitlines()
    lines[3] = lines[3].replace("3.0000", "nan", 1)
    f.write_text("\n".join(lines) + "\n")
    with pytest.raises(LadybotError, match=r"NaN.*row 4"):
        fphab.load_fphab(small_tree)
    f.write_text(" ".join(["x"] * 64) + "\n")
    with pytest.raises(LadybotError, match="not a table of numbers"):
        fphab.load_fphab(small_tree)


def test_loader_rejects_non_fphab_paths(tmp_path: Path) -> None:
    with pytest.raises(LadybotError, match="does not exist"):
        fphab.load_fphab(tmp_path / "nowhere")
    (tmp_path / "stuff" / "Subjects").mkdir(parents=True)
    (tmp_path / "stuff" / "notes.txt").write_text("hi")
    with pytest.raises(LadybotError, match="not an F-PHAB tree"):
        fphab.load_fphab(tmp_path / "stuff")
    with pytest.raises(LadybotError, match="not a folder"):
        fphab.load_fphab(tmp_path / "stuff" / "notes.txt")


def test_loader_rejects_tree_without_requested_action(small_tree: Path) -> None:
    with pytest.raises(LadybotError, match=r"none of the requested actions.*found: .*pour_milk"):
        fphab.load_fphab(small_tree, actions=("charge_cell_phone",))


# --------------------------------------------------------------------------- folds


def test_leave_one_subject_out(small_tree: Path) -> None:
    ds = fphab.load_fphab(small_tree)
    for subject in ds.subjects():
        train, test = fphab.leave_one_subject_out(ds, subject)
        assert subject not in train.subjects()
        assert test.subjects() == [subject]
        assert len(train) + len(test) == len(ds)
    with pytest.raises(LadybotError, match="subject 6 is not in"):
        fphab.leave_one_subject_out(ds, 6)


# --------------------------------------------------------------------------- generator


def test_generator_layout_and_ranges(generated: tuple[handgen.HandGenConfig, Path]) -> None:
    cfg, out = generated
    tree = out / "Hand_pose_annotation_v1"
    assert sorted(p.name for p in tree.iterdir()) == ["Subject_1", "Subject_2", "Subject_3"]
    actions = {"high_five", "toast_wine", "open_juice_bottle", "pour_milk"}
    assert {p.name for p in (tree / "Subject_1").iterdir()} == actions
    files = sorted(tree.glob("Subject_*/*/*/skeleton.txt"))
    empty = [f for f in files if f.stat().st_size == 0]
    assert len(empty) == cfg.subjects
    assert len(files) == cfg.subjects * (2 * 12 + 2 * 2 + 1)
    table = np.loadtxt(files[0])
    assert table.shape[1] == 64
    np.testing.assert_array_equal(table[:, 0], np.arange(len(table)))
    ds = fphab.load_fphab(out)
    summ = ds.summary()
    assert summ.sequences == {"high_five": 36, "toast_wine": 36}
    assert summ.skipped_empty == cfg.subjects
    for s in ds.sequences:
        assert 60 <= s.n_frames <= 150
        mm = s.joints * 1000.0
        assert np.all(np.abs(mm) < 2500.0)
        # wrist to middle fingertip: an adult hand, 12-23 cm, whatever the shape
        reach = np.linalg.norm(mm[:, 14] - mm[:, 0], axis=-1)
        assert reach.min() > 80.0 and reach.max() < 230.0
        # the hand moves: the wrist travels at least 10 cm over the sequence
        assert np.linalg.norm(mm[:, 0] - mm[0, 0], axis=-1).max() > 100.0


def test_generator_bone_lengths_constant(tmp_path: Path) -> None:
    cfg = handgen.HandGenConfig(subjects=2, sequences_per_action=3, noise_std=0.0, seed=3)
    handgen.generate_hands(cfg, tmp_path)
    ds = fphab.load_fphab(tmp_path)
    first = {}
    for s in ds.sequences:
        bl = handgen.bone_lengths(s.joints)  # (T, 20)
        assert np.ptp(bl, axis=0).max() < 1e-6  # %.4f mm rounding only
        assert 0.010 < bl.min() and bl.max() < 0.11
        first.setdefault(s.subject, bl[0])
        np.testing.assert_allclose(bl[0], first[s.subject], atol=1e-6)  # one hand per subject
    assert not np.allclose(first[1], first[2], atol=1e-4)  # hand size varies per subject
    # with sensor noise, bone lengths still vary by a few mm only
    noisy = handgen.HandGenConfig(subjects=1, sequences_per_action=2, noise_std=0.002)
    handgen.generate_hands(noisy, tmp_path / "noisy")
    for s in fphab.load_fphab(tmp_path / "noisy").sequences:
        assert handgen.bone_lengths(s.joints).std(axis=0).max() < 0.005


def test_generator_deterministic(tmp_path: Path) -> None:
    cfg = handgen.HandGenConfig(subjects=2, sequences_per_action=2, distractor_sequences=1, seed=11)
    handgen.generate_hands(cfg, tmp_path / "a")
    handgen.generate_hands(cfg, tmp_path / "b")
    handgen.generate_hands(handgen.HandGenConfig(subjects=2, sequences_per_action=2,
                                     distractor_sequences=1, seed=12), tmp_path / "c")
    fa = sorted(p.relative_to(tmp_path / "a") for p in (tmp_path / "a").rglob("*") if p.is_file())
    fb = sorted(p.relative_to(tmp_path / "b") for p in (tmp_path / "b").rglob("*") if p.is_file())
    assert fa == fb and len(fa) > 10
    for rel in fa:
        assert (tmp_path / "a" / rel).read_bytes() == (tmp_path / "b" / rel).read_bytes()
    rel = Path("Hand_pose_annotation_v1/Subject_1/high_five/1/skeleton.txt")
    assert (tmp_path / "a" / rel).read_bytes() != (tmp_path / "c" / rel).read_bytes()


def test_generator_refuses_non_empty_tree_and_bad_config(tmp_path: Path) -> None:
    cfg = handgen.HandGenConfig(subjects=1, sequences_per_action=1, distractor_sequences=0)
    handgen.generate_hands(cfg, tmp_path)
    with pytest.raises(LadybotError, match="not empty"):
        handgen.generate_hands(cfg, tmp_path)
    with pytest.raises(LadybotError, match="subjects"):
        handgen.HandGenConfig(subjects=0)
    with pytest.raises(LadybotError, match="frames"):
        handgen.HandGenConfig(frames=(100, 50))
    with pytest.raises(LadybotError, match="no motion"):
        handgen.HandGenConfig(actions=("high_five", "charge_cell_phone"))


def _hand_shape_means(ds: fphab.HandDataset, lo: float, hi: float) -> dict[str, np.ndarray]:
    """Per action: (N, 21, 3) mean over frames [lo*T, hi*T) of joints minus wrist."""
    out: dict[str, list[np.ndarray]] = {a: [] for a in fphab.ACTIONS}
    for s in ds.sequences:
        a, b = int(lo * s.n_frames), int(hi * s.n_frames)
        out[s.action].append((s.joints[a:b] - s.joints[a:b, :1]).mean(axis=0))
    return {a: np.array(v) for a, v in out.items()}


def _centroid_loo_accuracy(x0: np.ndarray, x1: np.ndarray) -> float:
    x = np.concatenate([x0, x1]).reshape(len(x0) + len(x1), -1)
    y = np.r_[np.zeros(len(x0)), np.ones(len(x1))]
    hits = 0
    for i in range(len(x)):
        keep = np.arange(len(x)) != i
        c0, c1 = x[keep & (y == 0)].mean(0), x[keep & (y == 1)].mean(0)
        hits += int((np.linalg.norm(x[i] - c1) < np.linalg.norm(x[i] - c0)) == y[i])
    return hits / len(x)


def test_generated_actions_ambiguous_early_distinct_late(
    generated: tuple[handgen.HandGenConfig, Path],
) -> None:
    ds = fphab.load_fphab(generated[1])
    early = _hand_shape_means(ds, 0.0, 0.2)
    late = _hand_shape_means(ds, 0.75, 1.0)
    diff_early = np.linalg.norm(early["high_five"].mean(0) - early["toast_wine"].mean(0), axis=-1)
    diff_late = np.linalg.norm(late["high_five"].mean(0) - late["toast_wine"].mean(0), axis=-1)
    assert diff_early.max() < 0.008  # mean hand shapes within 8 mm at every joint
    assert diff_late.max() > 0.060  # fingertips far apart once the actions diverge
    assert _centroid_loo_accuracy(early["high_five"], early["toast_wine"]) < 0.75
    assert _centroid_loo_accuracy(late["high_five"], late["toast_wine"]) > 0.95
    # the wrist path too: same early rise on average
    rise = {a: [] for a in fphab.ACTIONS}
    for s in ds.sequences:
        k = int(0.2 * s.n_frames)
        rise[s.action].append(s.joints[k, 0] - s.joints[0, 0])
    gap = np.linalg.norm(np.mean(rise["high_five"], 0) - np.mean(rise["toast_wine"], 0))
    assert gap < 0.015


def test_generate_default_summary(tmp_path: Path) -> None:
    cfg = handgen.HandGenConfig(subjects=2, sequences_per_action=2, distractor_sequences=1)
    summ = handgen.generate_hands(cfg, tmp_path)
    assert summ.subjects == (1, 2)
    assert summ.sequences == {"high_five": 4, "toast_wine": 4,
                              "open_juice_bottle": 2, "pour_milk": 2}
    assert summ.skipped_empty == 2
    assert (tmp_path / "ladybot_hands.json").is_file()
    loaded = fphab.load_fphab(tmp_path).summary()
    assert loaded.frames["high_five"] == summ.frames["high_five"]


# --------------------------------------------------------------------------- windows


def test_window_batch_shapes_and_reference() -> None:
    rng = np.random.default_rng(0)
    joints = rng.normal(size=(60, 21, 3))
    ks = np.array([19, 30, 28])
    Ls = np.array([1, 29, 31])
    x, target, ref = hw.hand_window_batch(joints, ks, Ls, 20)
    assert x.shape == (3, 20, 63) and target.shape == (3, 63) and ref.shape == (3, 3)
    np.testing.assert_array_equal(ref, joints[ks, 0])
    np.testing.assert_allclose(x[:, -1, :3], 0.0)  # last window wrist is the origin
    for b, (k, L) in enumerate(zip(ks, Ls, strict=True)):
        np.testing.assert_allclose(x[b].reshape(20, 21, 3), joints[k - 19 : k + 1] - joints[k, 0])
        np.testing.assert_allclose(target[b].reshape(21, 3), joints[k + L] - joints[k, 0])
        np.testing.assert_allclose(hw.to_absolute(target[b], ref[b]), joints[k + L])
    x1, t1, r1 = hw.hand_window(joints, 30, 29, 20)
    np.testing.assert_array_equal(x1, x[1])
    np.testing.assert_array_equal(t1, target[1])
    np.testing.assert_array_equal(r1, ref[1])
    np.testing.assert_allclose(pose_errors(target, target), 0.0)


def test_window_batch_rejects_out_of_range() -> None:
    joints = np.zeros((40, 21, 3))
    with pytest.raises(LadybotError, match="out of range"):
        hw.hand_window_batch(joints, np.array([18]), np.array([1]), 20)
    with pytest.raises(LadybotError, match="out of range"):
        hw.hand_window_batch(joints, np.array([20]), np.array([20]), 20)
    with pytest.raises(LadybotError, match="out of range"):
        hw.hand_window_batch(joints, np.array([20]), np.array([0]), 20)
    with pytest.raises(LadybotError, match="shape"):
        hw.hand_window_batch(np.zeros((40, 63)), np.array([20]), np.array([1]), 20)


def test_window_pairs() -> None:
    ks, Ls = hw.window_pairs(60, 20, (1, 31))
    assert ks.min() == 19 and (ks + Ls).max() == 59 and Ls.min() == 1 and Ls.max() == 31
    assert len(set(zip(ks.tolist(), Ls.tolist(), strict=True))) == len(ks)
    expected = sum(min(31, 59 - k) for k in range(19, 59))
    assert len(ks) == expected
    hw.hand_window_batch(np.zeros((60, 21, 3)), ks, Ls, 20)  # all valid
    assert len(hw.window_pairs(20, 20, (1, 31))[0]) == 0
    assert hw.min_frames(HANDS_WINDOW) == 51
    ks, Ls = hw.window_pairs(51, 20, (31, 31))
    assert ks.tolist() == [19] and Ls.tolist() == [31]
