"""A third task added through the registry alone: training, evaluation, the CLI and the pipeline
pick it up without a change to any of them (the example of ``docs/architecture.md``)."""

from __future__ import annotations

import json
import multiprocessing as mp
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from ladybot.cli import main
from ladybot.evaluation.evaluate import evaluate
from ladybot.io import hash_arrays, write_npz
from ladybot.language.instructions import InstructionBags
from ladybot.pipeline.backends import LocalBackend
from ladybot.pipeline.stages import ReproduceConfig, reproduce
from ladybot.tasks import TASKS, Fold, TaskBase
from ladybot.training.config import resolve_config
from ladybot.training.loop import train
from ladybot.windows.base import Windows, WindowSpec

torch.set_num_threads(1)


class LiftTask(TaskBase):
    """Two dots on a vertical line through the origin, one rising, one sinking; the words say which."""

    name = "toy-lift"
    title = "Toy: rising or sinking dot"
    classes = ("up", "down")
    window = WindowSpec(window=5, lookahead_min=1, lookahead_max=4, fps=10.0)
    eval_seed = 7
    profiles = {"paper": {"epochs": 30}, "quick": {"epochs": 3, "lr": 1e-2}}
    model_defaults = {"input_transform": "none", "lam": 1.0}

    def load(self, data):
        with np.load(Path(data) / "toy.npz") as z:
            speeds = z["speeds"]
        return SimpleNamespace(speeds=speeds, hash=hash_arrays({"speeds": speeds}))

    def generate(self, out_dir, seed, options):
        write_npz(Path(out_dir) / "toy.npz", {"speeds": np.random.default_rng(seed).uniform(0.5, 1.5, 64)})
        return {"sequences": 64}

    def bags(self, bag_file=None):
        return InstructionBags("toy-lift", self.classes, {"up": "follow the rising dot", "down": "follow the sinking dot"},
                               {"up": ("follow the rising dot",), "down": ("follow the sinking dot",)}, {"up": (), "down": ()})

    def _windows(self, speeds: np.ndarray, rng: np.random.Generator, spec: WindowSpec) -> Windows:
        b = speeds.size
        t = np.arange(-spec.window + 1, 1) / spec.fps  # (W,)
        look = rng.integers(spec.lookahead_min, spec.lookahead_max + 1, b)
        order = rng.random(b) < 0.5  # slot of the rising dot
        sign = np.where(order[:, None], [1.0, -1.0], [-1.0, 1.0])  # (B, 2)
        up = np.array([0.0, 0.0, 1.0])
        x = sign[:, :, None, None] * speeds[:, None, None, None] * t[None, None, :, None] * up  # (B, 2, W, 3)
        future = sign[..., None] * speeds[:, None, None] * (look / spec.fps)[:, None, None] * up  # (B, 2, 3)
        label = np.stack([np.where(order, 0, 1), np.where(order, 1, 0)], axis=1)  # up, down -> slot
        fut = future[np.arange(b)[:, None], label]  # (B, C, 3)
        return Windows(x=x.astype(np.float32), lookahead_s=(look / spec.fps).astype(np.float32),
                       valid=np.ones((b, 2), bool), label=label, target=fut.astype(np.float32), future=fut,
                       anchor=np.zeros((b, 2, 3)), episode=np.arange(b), frame=np.zeros(b, np.int64), lookahead=look)

    def train_windows(self, dataset, fold: Fold, rng, spec):
        return self._windows(dataset.speeds[:48], rng, spec)

    def eval_windows(self, dataset, fold: Fold, spec, sigma):
        w = self._windows(dataset.speeds[48:], np.random.default_rng(self.eval_seed), spec)
        return w, {"test_windows": len(w)}

    def report_section(self, results_by_variant, figure=None):
        lines = ["## Toy: rising or sinking dot", "", "| variant | class | success |", "|---|---|---|"]
        lines += [f"| {v} | {r['class']} | {r['success']:.2f} |" for v, res in results_by_variant.items() for r in res["rows"]]
        return "\n".join(lines)


class CountingEncoder:
    """A deterministic stand-in for the sentence encoder (tests only)."""

    name, key, dim = "toy", "toy-0", 4

    def encode(self, texts):
        return np.asarray([[1.0, 0, 0, 0] if "rising" in t else [0, 1.0, 0, 0] for t in texts], np.float32)


@pytest.fixture
def toy(monkeypatch, tmp_path):
    task = LiftTask()
    monkeypatch.setitem(TASKS, task.name, task)
    data = tmp_path / "toy-data"
    task.generate(data, 0, {})
    return task, data


def test_toy_task_trains_and_evaluates_through_the_shared_stages(toy, tmp_path):
    task, data = toy
    cfg = resolve_config(task, "quick", hidden=(32,), batch_size=16, device="cpu", epochs=40, variant="no-bag")
    train(task, data, tmp_path / "run", cfg, encoder=CountingEncoder(), progress=False)
    res = evaluate(task, tmp_path / "run", data, device="cpu", encoder=CountingEncoder())
    assert [r["class"] for r in res["rows"]] == ["up", "down"]
    assert all(r["success"] > 0.9 for r in res["rows"])  # it reads the words: the two dots differ only by them


def test_toy_task_appears_in_the_cli_and_the_reproduction(toy, tmp_path, capsys, monkeypatch):
    task, data = toy
    run = tmp_path / "cli-run"
    assert main(["train", task.name, "--data", str(data), "--out", str(run), "--profile", "quick",
                 "--variant", "no-language", "--device", "cpu"]) == 0
    capsys.readouterr()
    assert main(["eval", task.name, "--run", str(run), "--data", str(data), "--json", "--device", "cpu"]) == 0
    assert json.loads(capsys.readouterr().out)["config"]["variant"] == "no-language"

    backend = LocalBackend(1)
    backend.ctx = mp.get_context("fork")  # the forked worker sees the task this test registered
    cfg = ReproduceConfig(only=(task.name,), epochs=1, encoder="minilm")
    monkeypatch.setattr("ladybot.language.encoders.make_encoder", lambda *a, **k: CountingEncoder())
    md = reproduce(tmp_path / "repro", cfg, backend, log=lambda m: None)
    assert "## Toy: rising or sinking dot" in md
    assert (tmp_path / "repro" / f"eval-{task.name}-bag-s0" / "manifest.json").is_file()
