"""Contract tests over every registered task: windows, one epoch, save -> load, evaluation schema.

A new task must add a tiny data builder to ``TINY_DATA``; the first test fails until it does.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch

from ladybot.data.episodes import TabletopDataConfig, write_dataset
from ladybot.data.handgen import HandGenConfig, generate_hands
from ladybot.evaluation.evaluate import evaluate
from ladybot.predictors.network import open_run
from ladybot.tasks import TASKS, Task, get_task
from ladybot.training.config import resolve_config
from ladybot.training.loop import epochs_done, train

torch.set_num_threads(1)

TINY_DATA = {
    "tabletop": lambda d: write_dataset(d, TabletopDataConfig(episodes=10, seed=3), progress=False),
    "hands": lambda d: generate_hands(HandGenConfig(subjects=2, sequences_per_action=2, seed=5), d),
}
"""A data folder of a few kilobytes per task, written to a temporary directory."""

BUILTIN = ("tabletop", "hands")


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    out = {}
    for name in BUILTIN:
        d = tmp_path_factory.mktemp(f"data_{name}")
        TINY_DATA[name](d)
        out[name] = d
    return out


def test_every_registered_task_has_tiny_data_and_follows_the_protocol():
    for name, task in TASKS.items():
        if name not in BUILTIN:
            continue  # tasks registered by other tests bring their own data
        assert name in TINY_DATA, f"task {name!r}: add a tiny data builder to TINY_DATA"
        assert isinstance(task, Task) and task.name == name and get_task(name) is task
        assert task.classes and set(task.profiles) >= {"paper", "quick"}
        assert task.window.lookahead_min >= 1 and task.window.lookahead_max >= task.window.lookahead_min


@pytest.mark.parametrize("name", BUILTIN)
def test_windows_have_consistent_shapes_and_fixed_evaluation(name, tiny):
    task = get_task(name)
    ds = task.load(tiny[name])
    fold = task.folds(ds)[0]
    w = task.train_windows(ds, fold, np.random.default_rng(0), task.window)
    b, n, win, dim = w.x.shape
    c = len(task.classes)
    assert win == task.window.window and b > 0
    assert w.valid.shape == (b, c) and w.label.shape == (b, c) and w.target.shape[:2] == (b, c)
    assert w.valid.any(axis=1).all()  # every window can be named by some class
    assert 0 <= w.label.min() and w.label.max() < task.n_select(w)
    assert np.all(w.lookahead >= task.window.lookahead_min) and np.all(w.lookahead <= task.window.lookahead_max)
    np.testing.assert_allclose(w.lookahead_s, w.lookahead / task.window.fps, rtol=1e-6)
    assert np.isfinite(w.x).all() and np.isfinite(w.target).all()
    e1, _ = task.eval_windows(ds, fold, task.window, task.window.noise_sigma)
    e2, _ = task.eval_windows(task.load(tiny[name]), fold, task.window, task.window.noise_sigma)
    assert np.array_equal(e1.x, e2.x) and np.array_equal(e1.lookahead, e2.lookahead)


@pytest.mark.parametrize("name", BUILTIN)
def test_one_epoch_save_load_and_evaluation_schema(name, tiny, tmp_path, fake_encoder):
    task = get_task(name)
    cfg = resolve_config(task, "quick", epochs=1, hidden=(16,), batch_size=256, variant="no-bag", device="cpu",
                         threads=1)
    index = train(task, tiny[name], tmp_path / "run", cfg, encoder=fake_encoder, progress=False)
    ds = task.load(tiny[name])
    folds = task.folds(ds)
    assert (index["folds"] == []) == (folds[0].name is None)
    for fold in folds:
        d = task.fold_dir(tmp_path / "run", fold)
        assert epochs_done(d) == 1
        a = open_run(d, name, "cpu", encoder=fake_encoder, fold_record=fold.record)
        b = open_run(d, name, "cpu", encoder=fake_encoder, fold_record=fold.record)
        assert a.spec == task.window and a.classes == task.classes
        w, _ = task.eval_windows(ds, fold, a.spec, 0.0)
        emb = a.embed([task.bags().canonical[task.classes[0]]])[0]
        pa, pb = a.predict(w, emb), b.predict(w, emb)
        assert np.array_equal(pa.probs, pb.probs) and np.array_equal(pa.offset, pb.offset)
        assert np.allclose(pa.probs.sum(axis=1), 1.0, atol=1e-5)
    res = evaluate(task, tmp_path / "run", tiny[name], device="cpu", encoder=fake_encoder)
    text = json.dumps(res, allow_nan=False)  # plain, finite JSON
    assert {"rows", "reference", "config"} <= set(res) and json.loads(text) == res
    assert res["config"]["variant"] == "no-bag" and res["config"]["eval_seed"] == task.eval_seed
    ins = task.eval_instructions()
    assert len(res["rows"]) == len(ins)
    for r, i in zip(res["rows"], ins, strict=True):
        assert r["class"] == i.cls and r["instruction_id"] == i.id and r["instruction"] == i.text
        assert r["n"] > 0 and all(math.isfinite(v) for v in r.values() if isinstance(v, float))
    assert task.report_section({"no-bag": res}).strip()
