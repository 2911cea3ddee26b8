import json

import numpy as np
import pytest
import torch

from ladybot.errors import LadybotError
from ladybot.language.instructions import load_bags
from ladybot.model.ladynet import LaDyNetMLP, ModelSpec
from ladybot.tasks import get_task
from ladybot.training.config import resolve_config, with_overrides
from ladybot.training.language import sample_embeddings, text_table
from ladybot.training.loop import expand_classes, train_fold
from ladybot.training.runs import load_run, weights_path
from ladybot.windows.base import TABLETOP_WINDOW
from ladybot.windows.tabletop import tabletop_windows

TT = get_task("tabletop")


def _spec(**kw):
    base = dict(pose_features=3 * 50 * 3, embed_dim=8, n_select=3, out_dim=3, window=50)
    return ModelSpec(**{**base, **kw})


def test_model_shapes_and_loss_is_lambda_mse_plus_ce():
    torch.manual_seed(0)
    m = LaDyNetMLP(_spec(lam=50.0))
    b = 7
    batch = {"pose": torch.randn(b, 450), "lookahead_s": torch.rand(b), "embedding": torch.randn(b, 8),
             "label": torch.randint(0, 3, (b,)), "target": torch.randn(b, 3)}
    logits, off = m.predict(batch["pose"], batch["lookahead_s"], batch["embedding"])
    assert logits.shape == (b, 3) and off.shape == (b, 3)
    loss, info = m(batch)
    mse = torch.mean((off - batch["target"]) ** 2)
    ce = torch.nn.functional.cross_entropy(logits, batch["label"])
    assert loss.item() == pytest.approx((50 * mse + ce).item(), rel=1e-5)
    assert set(info) == {"loss", "mse", "ce", "acc"} and all(isinstance(v, float) for v in info.values())
    # trunk sizes are the paper's 2 x 256
    assert [layer.out_features for layer in m.trunk if isinstance(layer, torch.nn.Linear)] == [256, 256]


def test_integrate_transform_gives_positions_relative_to_last_frame():
    m = LaDyNetMLP(_spec(pose_features=2 * 4 * 3, window=4))
    pos = torch.randn(1, 2, 5, 3)
    feats = m.transform(torch.diff(pos, dim=2).reshape(1, -1)).view(1, 2, 4, 3)
    assert torch.allclose(feats, pos[:, :, :4] - pos[:, :, 4:], atol=1e-6)
    raw = LaDyNetMLP(_spec(pose_features=24, window=4, input_transform="none"))
    x = torch.randn(3, 24)
    assert torch.equal(raw.transform(x), x)


def test_normaliser_is_fitted_and_saved_in_the_state_dict():
    m = LaDyNetMLP(_spec())
    pose, look, tgt = torch.randn(100, 450) * 3 + 1, torch.rand(100), torch.randn(100, 3) * 0.1
    m.fit_normaliser(pose, look, tgt)
    sd = m.state_dict()
    assert {"in_mean", "in_std", "out_scale", "fitted"} <= set(sd)
    assert float(sd["fitted"]) == 1.0 and torch.all(sd["in_std"] > 0)
    assert sd["out_scale"].mean().item() == pytest.approx(0.1, rel=0.3)


def test_bag_embedding_sampling_stays_in_class(fake_encoder):
    bags = load_bags("tabletop")
    table = text_table("bag", bags, fake_encoder)
    cls = np.array([0] * 500 + [1] * 500)
    e = sample_embeddings(table, cls, np.random.default_rng(0), mix=0.0, noise=0.0)
    lin, circ = table.embeddings["linear"], table.embeddings["circular"]
    # without augmentation every row is exactly one of its own class's bag embeddings
    assert all(np.isclose(lin @ e[i], 1.0, atol=1e-5).any() for i in range(0, 500, 37))
    assert all(np.isclose(circ @ e[i], 1.0, atol=1e-5).any() for i in range(500, 1000, 37))
    used = {int(np.argmax(lin @ e[i])) for i in range(500)}
    assert len(used) == 10  # the whole bag is sampled
    mixed = sample_embeddings(table, cls, np.random.default_rng(0), mix=1.0, noise=0.01)
    assert np.allclose(np.linalg.norm(mixed, axis=1), 1.0, atol=1e-5)
    assert (mixed[:500] @ lin.mean(0)).mean() > (mixed[:500] @ circ.mean(0)).mean()
    assert text_table("no-bag", bags, fake_encoder).texts["linear"] == (bags.canonical["linear"],)
    assert text_table("no-language", bags, fake_encoder).dim == 0


def test_expand_classes_uses_each_window_with_each_class():
    from ladybot.data.episodes import TabletopDataConfig, generate_episodes

    eps = generate_episodes(TabletopDataConfig(episodes=2))
    w = tabletop_windows(eps.positions, eps.classes, np.random.default_rng(0), TABLETOP_WINDOW)
    w2, cls = expand_classes(w)
    assert len(w2) == 2 * len(w) and np.bincount(cls).tolist() == [len(w), len(w)]


def test_profiles_and_bad_options():
    assert resolve_config(get_task("tabletop"), "paper") == resolve_config(get_task("tabletop"))
    paper = resolve_config(get_task("tabletop"), "paper")
    assert (paper.optim.lr, paper.optim.batch_size, paper.epochs, paper.model.lam) == (1e-4, 512, 200, 50.0)
    hands = resolve_config(get_task("hands"), "paper")
    assert (hands.optim.lr, hands.epochs, hands.model.lam) == (1e-5, 100, 20.0)
    assert hands.model.input_transform == "none" and paper.model.input_transform == "integrate"
    assert resolve_config(get_task("tabletop"), "quick", epochs=3).epochs == 3
    with pytest.raises(LadybotError, match="variant"):
        resolve_config(get_task("tabletop"), variant="no-words")
    with pytest.raises(LadybotError, match="profile"):
        resolve_config(get_task("tabletop"), "fast")


def _tiny_setup(tmp_path, fake_encoder, epochs):
    from ladybot.data.episodes import TabletopDataConfig, generate_episodes

    eps = generate_episodes(TabletopDataConfig(episodes=2, seed=1))

    def make(rng):
        return tabletop_windows(eps.positions, eps.classes, rng, TABLETOP_WINDOW)

    cfg = resolve_config(get_task("tabletop"), "quick", epochs=epochs, batch_size=256, device="cpu", threads=1)
    return make, cfg


def test_checkpoint_round_trip_is_exact(tmp_path, fake_encoder):
    make, cfg = _tiny_setup(tmp_path, fake_encoder, 2)
    train_fold(tmp_path / "run", TT, make, load_bags("tabletop"), fake_encoder, cfg, {"name": "tabletop"}, progress=False)
    run = load_run(tmp_path / "run", "cpu")
    from safetensors.torch import load_file

    saved = load_file(str(weights_path(tmp_path / "run")))
    for k, v in run.model.state_dict().items():
        assert torch.equal(v.cpu(), saved[k])
    assert float(run.model.fitted) == 1.0
    log = [json.loads(x) for x in (tmp_path / "run" / "log.jsonl").read_text().splitlines()]
    assert [r["epoch"] for r in log] == [1, 2]
    conf = json.loads((tmp_path / "run" / "config.json").read_text())
    assert conf["train"]["runtime"]["seed"] == 0 and conf["encoder"]["name"] == "fake" and "ladybot_version" in conf


def test_resume_equals_uninterrupted_training(tmp_path, fake_encoder):
    make, cfg3 = _tiny_setup(tmp_path, fake_encoder, 3)
    bags = load_bags("tabletop")
    train_fold(tmp_path / "full", TT, make, bags, fake_encoder, cfg3, {"name": "t"}, progress=False)
    _, cfg1 = _tiny_setup(tmp_path, fake_encoder, 1)
    train_fold(tmp_path / "part", TT, make, bags, fake_encoder, cfg1, {"name": "t"}, progress=False)
    train_fold(tmp_path / "part", TT, make, bags, fake_encoder, cfg3, {"name": "t"}, progress=False)  # resumes at epoch 1
    a, b = load_run(tmp_path / "full", "cpu").model.state_dict(), load_run(tmp_path / "part", "cpu").model.state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a)
    log = [json.loads(x)["epoch"] for x in (tmp_path / "part" / "log.jsonl").read_text().splitlines()]
    assert log == [1, 2, 3]


def test_a_run_with_another_setup_is_refused(tmp_path, fake_encoder):
    make, cfg = _tiny_setup(tmp_path, fake_encoder, 1)
    bags = load_bags("tabletop")
    train_fold(tmp_path / "run", TT, make, bags, fake_encoder, cfg, {"name": "t"}, progress=False)
    with pytest.raises(LadybotError, match="another setup"):
        train_fold(tmp_path / "run", TT, make, bags, fake_encoder, with_overrides(cfg, lr=0.5), {"name": "t"}, progress=False)


def test_corrupt_and_mismatched_checkpoints_are_clear_errors(tmp_path, fake_encoder):
    make, cfg = _tiny_setup(tmp_path, fake_encoder, 1)
    train_fold(tmp_path / "run", TT, make, load_bags("tabletop"), fake_encoder, cfg, {"name": "t"}, progress=False)
    conf_path = tmp_path / "run" / "config.json"
    conf = json.loads(conf_path.read_text())
    conf["model"]["embed_dim"] = 16  # as if trained with another encoder size
    conf_path.write_text(json.dumps(conf))
    with pytest.raises(LadybotError, match="not the config these weights were trained with"):
        load_run(tmp_path / "run", "cpu")
    conf_path.write_text(json.dumps({**conf, "model": {**conf["model"], "embed_dim": 8}}))
    weights_path(tmp_path / "run").write_bytes(b"not a safetensors file")
    with pytest.raises(LadybotError, match="SHA-256"):
        load_run(tmp_path / "run", "cpu")
    with pytest.raises(LadybotError, match="not a run directory"):
        load_run(tmp_path / "nothing", "cpu")
