"""Fault injection: kills at every write point, damaged and forged files, concurrent writers,
full and read-only disks. Every case ends in a clean error or a correct result, and an
interrupted training finishes, after re-runs, bitwise equal to an uninterrupted one."""

from __future__ import annotations

import errno
import json
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors.torch import load_file, save_file

from ladybot.data.episodes import load_split
from ladybot.errors import LadybotError
from ladybot.io import file_sha256
from ladybot.language.instructions import load_bags
from ladybot.lock import folder_lock
from ladybot.tasks import get_task
from ladybot.training import checkpoint
from ladybot.training.checkpoint import MANIFEST, read_checkpoint
from ladybot.training.config import resolve_config, with_overrides
from ladybot.training.loop import train_fold
from ladybot.training.runs import load_run, weights_path
from ladybot.windows.base import TABLETOP_WINDOW
from ladybot.windows.tabletop import tabletop_windows

TT = get_task("tabletop")

POINTS = ("weights", "optimiser", "log", "manifest", "cleanup")


class Killed(BaseException):
    """Stands for a kill: not an Exception, so nothing on the way catches it."""


def _setup(data_dir: Path, epochs: int, variant: str = "bag"):
    eps = load_split(data_dir, "train")

    def make(rng):
        return tabletop_windows(eps.positions, eps.classes, rng, TABLETOP_WINDOW)

    cfg = resolve_config(get_task("tabletop"), "quick", epochs=epochs, batch_size=512, device="cpu", threads=1, variant=variant)
    return make, cfg


def _train(run: Path, data_dir: Path, encoder, epochs: int = 3, **kw):
    make, cfg = _setup(data_dir, epochs)
    return train_fold(run, TT, make, load_bags("tabletop"), encoder, with_overrides(cfg, **kw), {"name": "tabletop"},
                      progress=False)


def _weights(run: Path) -> dict[str, torch.Tensor]:
    return load_run(run, "cpu").model.state_dict()


def _equal(a: dict, b: dict) -> bool:
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def _log_epochs(run: Path) -> list[int]:
    return [json.loads(x)["epoch"] for x in (run / "log.jsonl").read_text().splitlines()]


@pytest.fixture(scope="module")
def reference(small_data, tmp_path_factory):
    """An uninterrupted 3-epoch run."""
    from conftest import FakeEncoder

    run = tmp_path_factory.mktemp("ref") / "run"
    _train(run, small_data[0], FakeEncoder())
    return _weights(run)


def _kill_at(point: str, epoch: int):
    seen = {"weights": 0}

    def hook(name: str) -> None:
        if name == "weights":
            seen["weights"] += 1
        if name == point and seen["weights"] == epoch:
            raise Killed(f"{point} of epoch {epoch}")

    return hook


def _cases(cases, fast):
    """Every case; those not in ``fast`` are marked slow (``make test`` runs them all)."""
    return [pytest.param(*c, marks=() if c in fast else pytest.mark.slow) for c in cases]


@pytest.mark.parametrize("point,epoch", _cases([(p, e) for p in POINTS for e in (1, 2)], {("optimiser", 2), ("manifest", 1)}))
def test_kill_at_every_checkpoint_write_point_resumes_bitwise(point, epoch, small_data, reference, fake_encoder,
                                                              tmp_path, monkeypatch):
    run = tmp_path / "run"
    monkeypatch.setattr(checkpoint, "write_hook", _kill_at(point, epoch))
    with pytest.raises(Killed):
        _train(run, small_data[0], fake_encoder)
    monkeypatch.setattr(checkpoint, "write_hook", None)
    committed = epoch if point in ("manifest", "cleanup") else epoch - 1
    ckpt = read_checkpoint(run)
    assert (ckpt.epoch if ckpt else 0) == committed  # the previous consistent state, or the new one
    if committed:
        load_run(run, "cpu")  # usable as it stands
    else:
        with pytest.raises(LadybotError, match="no checkpoint yet"):
            load_run(run, "cpu")
    _train(run, small_data[0], fake_encoder)  # the re-run finishes it
    assert _equal(_weights(run), reference)
    assert _log_epochs(run) == [1, 2, 3]
    names = sorted(p.name for p in run.iterdir())
    assert names == [".lock", MANIFEST, "config.json", "log.jsonl", "optimiser-0003.pt", "weights-0003.safetensors"]


@pytest.mark.parametrize("n", _cases([(n,) for n in range(1, 11)], {(5,)}))
def test_kill_inside_any_atomic_write_resumes_bitwise(n, small_data, reference, fake_encoder, tmp_path, monkeypatch):
    """A kill just before the n-th rename of a 2-epoch run (config, log, then 4 per epoch)."""
    run = tmp_path / "run"
    real = os.replace
    calls = {"n": 0}

    def replace_or_die(src, dst):
        calls["n"] += 1
        if calls["n"] == n:
            raise Killed(f"before renaming onto {dst}")
        return real(src, dst)

    monkeypatch.setattr(os, "replace", replace_or_die)
    with pytest.raises(Killed):
        _train(run, small_data[0], fake_encoder, epochs=2)
    monkeypatch.setattr(os, "replace", real)
    _train(run, small_data[0], fake_encoder, epochs=2)
    _train(run, small_data[0], fake_encoder, epochs=3)
    assert _equal(_weights(run), reference)
    assert _log_epochs(run) == [1, 2, 3]


_KILL_SCRIPT = textwrap.dedent("""
    import os, signal, sys
    from pathlib import Path
    sys.path.insert(0, {tests!r})
    from test_faults import _train
    from conftest import FakeEncoder
    import ladybot.training.checkpoint as ck

    real_save = ck.save_file
    count = {{"n": 0}}

    def save_then_die(tensors, path):  # a kill in the middle of writing epoch 2's weights
        count["n"] += 1
        real_save(tensors, path)
        if count["n"] == 2:
            os.kill(os.getpid(), signal.SIGKILL)

    ck.save_file = save_then_die
    _train(Path({run!r}), Path({data!r}), FakeEncoder())
""")


@pytest.mark.slow
def test_sigkill_mid_write_in_a_real_process_then_rerun_is_bitwise_equal(small_data, reference, fake_encoder, tmp_path):
    run = tmp_path / "run"
    script = _KILL_SCRIPT.format(tests=str(Path(__file__).parent), run=str(run), data=str(small_data[0]))
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(Path(__file__).parents[1] / "src"),
                                                        os.environ.get("PYTHONPATH", "")])}
    proc = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, timeout=300)
    assert proc.returncode == -signal.SIGKILL, proc.stderr.decode()[-2000:]
    assert any(p.name.endswith(".tmp") for p in run.iterdir())  # a half-written file was left ...
    assert read_checkpoint(run).epoch == 1  # ... and ignored: the manifest still names epoch 1
    _train(run, small_data[0], fake_encoder)
    assert _equal(_weights(run), reference)
    assert not any(p.name.endswith(".tmp") for p in run.iterdir())


def test_interrupt_before_the_first_checkpoint_is_repaired_by_the_rerun(small_data, reference, fake_encoder, tmp_path,
                                                                          monkeypatch):
    run = tmp_path / "run"
    monkeypatch.setattr(checkpoint, "write_hook", _kill_at("weights", 1))
    with pytest.raises(Killed):
        _train(run, small_data[0], fake_encoder)
    monkeypatch.setattr(checkpoint, "write_hook", None)
    assert (run / "config.json").is_file() and not (run / MANIFEST).exists()
    _train(run, small_data[0], fake_encoder)
    m = load_run(run, "cpu").model
    assert float(m.fitted) == 1.0  # the normaliser is fitted: the old bug left it unfitted forever
    assert _equal(m.state_dict(), reference)


# --------------------------------------------------------------------------- damaged and forged files


@pytest.fixture
def trained_run(small_data, fake_encoder, tmp_path):
    run = tmp_path / "run"
    _train(run, small_data[0], fake_encoder, epochs=2)
    return run


def _forge(run: Path, tensors: dict) -> None:
    """Replace the weights and update the manifest's checksum, as a forger would."""
    w = weights_path(run)
    save_file(tensors, str(w))
    m = json.loads((run / MANIFEST).read_text())
    m["weights"]["sha256"] = file_sha256(w)
    (run / MANIFEST).write_text(json.dumps(m))


def test_flipped_bytes_in_tensor_data_are_refused_by_checksum(trained_run, fake_encoder, small_data):
    w = weights_path(trained_run)
    raw = bytearray(w.read_bytes())
    raw[-100] ^= 0x40  # inside the tensor data: the file still parses
    w.write_bytes(bytes(raw))
    load_file(str(w))
    with pytest.raises(LadybotError, match="SHA-256"):
        load_run(trained_run, "cpu")
    log_before = (trained_run / "log.jsonl").read_bytes()
    with pytest.raises(LadybotError, match="SHA-256"):
        _train(trained_run, small_data[0], fake_encoder, epochs=3)
    assert (trained_run / "log.jsonl").read_bytes() == log_before  # refused before anything was written


def test_nan_and_inf_weights_are_refused_even_with_a_matching_checksum(trained_run):
    tensors = load_file(str(weights_path(trained_run)))
    name = next(k for k in tensors if k.endswith("weight"))
    for bad in (float("nan"), float("inf")):
        t = dict(tensors)
        t[name] = t[name].clone()
        t[name][0, 0] = bad
        _forge(trained_run, t)
        with pytest.raises(LadybotError, match="NaN or infinite"):
            load_run(trained_run, "cpu")


def test_unfitted_or_swapped_normaliser_is_refused(trained_run):
    tensors = load_file(str(weights_path(trained_run)))
    _forge(trained_run, {**tensors, "fitted": torch.zeros(())})
    with pytest.raises(LadybotError, match="no fitted input normaliser"):
        load_run(trained_run, "cpu")
    _forge(trained_run, {**tensors, "in_std": tensors["in_std"] * 2})
    with pytest.raises(LadybotError, match="normaliser does not match"):
        load_run(trained_run, "cpu")


def test_huge_finite_weights_give_no_output_that_reaches_json_or_the_arm(trained_run):
    from ladybot.data.episodes import TabletopDataConfig, generate_episodes
    from ladybot.predictors.network import predict

    tensors = load_file(str(weights_path(trained_run)))
    _forge(trained_run, {k: (v * 1e37 if k.endswith("weight") else v) for k, v in tensors.items()})
    run = load_run(trained_run, "cpu")  # finite weights load ...
    e = generate_episodes(TabletopDataConfig(episodes=2, seed=5))
    w = tabletop_windows(e.positions, e.classes, np.random.default_rng(0), TABLETOP_WINDOW)
    with pytest.raises(LadybotError, match="NaN or infinite outputs"):
        predict(run.model, w, np.ones(run.spec.embed_dim, np.float32) / np.sqrt(run.spec.embed_dim), run.device)
    # ... but their outputs overflow: refused, so no NaN reaches JSON, a table or the arm


def test_files_copied_in_from_another_run_are_refused(small_data, fake_encoder, tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    _train(a, small_data[0], fake_encoder, epochs=1)
    _train(b, small_data[0], fake_encoder, epochs=1, seed=7)
    # only the weights: checksum
    weights_path(a).write_bytes(weights_path(b).read_bytes())
    with pytest.raises(LadybotError, match="SHA-256"):
        load_run(a, "cpu")
    # weights and manifest: they belong to another config
    for p in b.iterdir():
        if p.name.startswith(("weights-", "optimiser-", MANIFEST)):
            (a / p.name).write_bytes(p.read_bytes())
    with pytest.raises(LadybotError, match="not the config these weights were trained with"):
        load_run(a, "cpu")
    with pytest.raises(LadybotError, match="not the config these weights were trained with"):
        _train(a, small_data[0], fake_encoder, epochs=2)


def test_optimiser_state_of_another_model_is_refused_before_anything_is_written(trained_run, small_data, fake_encoder):
    ckpt = read_checkpoint(trained_run, need_optimiser=True)
    other = torch.nn.Linear(3, 2)
    opt = torch.optim.Adam(other.parameters())
    other(torch.ones(1, 3)).sum().backward()
    opt.step()
    torch.save({"epoch": 2, "optimiser": opt.state_dict()}, ckpt.optimiser)
    m = json.loads((trained_run / MANIFEST).read_text())
    m["optimiser"]["sha256"] = file_sha256(ckpt.optimiser)
    (trained_run / MANIFEST).write_text(json.dumps(m))
    before = {p.name: p.read_bytes() for p in trained_run.iterdir()}
    with pytest.raises(LadybotError, match="optimiser state of another model"):
        _train(trained_run, small_data[0], fake_encoder, epochs=3)
    after = {p.name: p.read_bytes() for p in trained_run.iterdir() if p.name != ".lock"}
    assert after == {k: v for k, v in before.items() if k != ".lock"}  # the log kept every finished epoch


@pytest.mark.parametrize("content", [b"[1, 2]", b"{}", b'{"format": "ladybot-checkpoint", "epoch": "2"}',
                                     b"\xff\xfe not utf-8", b"{not json"])
def test_malformed_manifest_is_a_clear_error(trained_run, content):
    (trained_run / MANIFEST).write_bytes(content)
    with pytest.raises(LadybotError):
        load_run(trained_run, "cpu")


def test_edited_log_in_the_manifest_is_refused_and_a_damaged_log_file_is_rewritten(trained_run, small_data, fake_encoder):
    (trained_run / "log.jsonl").write_bytes(b"\xff garbage\n[1]\n")
    _train(trained_run, small_data[0], fake_encoder, epochs=2)  # nothing to train; the log is rebuilt
    assert _log_epochs(trained_run) == [1, 2]
    m = json.loads((trained_run / MANIFEST).read_text())
    m["log"][0]["loss"] = 0.0
    (trained_run / MANIFEST).write_text(json.dumps(m))
    with pytest.raises(LadybotError, match="loss log does not match"):
        load_run(trained_run, "cpu")


def test_divergence_stops_with_an_error_and_keeps_the_last_good_epoch(trained_run, small_data, fake_encoder):
    eps = load_split(small_data[0], "train")

    def absurd(rng):
        w = tabletop_windows(eps.positions, eps.classes, rng, TABLETOP_WINDOW)
        w.x[:] = 1e38
        return w

    _, cfg = _setup(small_data[0], 3)
    with pytest.raises(LadybotError, match="diverged in epoch 3.*epoch 2 is kept"):
        train_fold(trained_run, TT, absurd, load_bags("tabletop"), fake_encoder, cfg, {"name": "tabletop"}, progress=False)
    assert read_checkpoint(trained_run).epoch == 2
    assert _log_epochs(trained_run) == [1, 2]
    load_run(trained_run, "cpu")


# --------------------------------------------------------------------------- concurrent writers, full and read-only disks


def test_a_second_writer_of_a_run_folder_is_refused(trained_run, small_data, fake_encoder):
    with folder_lock(trained_run):
        with pytest.raises(LadybotError, match=f"is in use by pid {os.getpid()}"):
            _train(trained_run, small_data[0], fake_encoder, epochs=3)
    assert read_checkpoint(trained_run).epoch == 2
    _train(trained_run, small_data[0], fake_encoder, epochs=3)  # released: the next run goes on
    assert read_checkpoint(trained_run).epoch == 3


def test_lock_held_by_another_process_names_its_pid_and_dies_with_it(tmp_path):
    folder = tmp_path / "f"
    code = (f"import sys, time; sys.path.insert(0, {str(Path(__file__).parents[1] / 'src')!r});"
            f"from ladybot.lock import folder_lock\nwith folder_lock({str(folder)!r}):\n"
            "    print('held', flush=True); time.sleep(60)")
    p = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE)
    try:
        assert p.stdout.readline().strip() == b"held"
        with pytest.raises(LadybotError, match=f"is in use by pid {p.pid}"):
            with folder_lock(folder):
                pass
    finally:
        p.kill()
        p.wait()
    with folder_lock(folder):  # a killed holder leaves no stale lock
        pass


def test_disk_full_during_a_checkpoint_keeps_the_previous_epoch(trained_run, small_data, fake_encoder, monkeypatch):
    real = checkpoint.save_file

    def full(tensors, path):
        with open(path, "wb") as f:
            f.write(b"\0" * 100)
        raise OSError(errno.ENOSPC, "No space left on device", str(path))

    monkeypatch.setattr(checkpoint, "save_file", full)
    with pytest.raises(OSError, match="No space left"):
        _train(trained_run, small_data[0], fake_encoder, epochs=3)
    monkeypatch.setattr(checkpoint, "save_file", real)
    assert read_checkpoint(trained_run).epoch == 2
    assert not [p for p in trained_run.iterdir() if p.name.endswith(".tmp") or p.name.startswith("weights-0003")]
    load_run(trained_run, "cpu")


def test_cli_disk_full_and_read_only_are_one_line_and_leave_nothing(tmp_path, capsys, monkeypatch):
    import tempfile

    from ladybot.cli import main

    out = tmp_path / "data"
    real_savez = np.savez

    def full(f, **arrays):
        f.write(b"\0" * 10)
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(np, "savez", full)
    assert main(["data", "tabletop", "--out", str(out), "--episodes", "10"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("ladybot: error: ") and "No space left" in err[-1] and "Traceback" not in "".join(err)
    assert not [p for p in out.iterdir() if p.is_file()]  # nothing half-written
    monkeypatch.setattr(np, "savez", real_savez)
    calls = {"n": 0}

    def full_on_second(f, **arrays):  # train.npz fits, test.npz does not
        calls["n"] += 1
        if calls["n"] == 2:
            raise OSError(errno.ENOSPC, "No space left on device")
        real_savez(f, **arrays)

    monkeypatch.setattr(np, "savez", full_on_second)
    assert main(["data", "tabletop", "--out", str(out), "--episodes", "10"]) == 2
    assert sorted(p.name for p in out.iterdir()) == ["train.npz"]  # complete files only, no meta.json
    monkeypatch.setattr(np, "savez", real_savez)
    assert main(["data", "tabletop", "--out", str(out), "--episodes", "10"]) == 0  # the re-run finishes it
    assert (out / "meta.json").is_file()
    capsys.readouterr()

    def read_only(*a, **k):
        raise PermissionError(errno.EROFS, "Read-only file system", str(tmp_path / "ro"))

    monkeypatch.setattr(tempfile, "mkstemp", read_only)
    assert main(["data", "tabletop", "--out", str(tmp_path / "ro"), "--episodes", "10"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("ladybot: error: ") and "Read-only file system" in err[-1]


@pytest.mark.skipif(os.geteuid() == 0, reason="root ignores folder permissions")
def test_real_read_only_folder(tmp_path, capsys):
    from ladybot.cli import main

    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        assert main(["data", "tabletop", "--out", str(ro / "d"), "--episodes", "10"]) == 2
        assert "Permission denied" in capsys.readouterr().err
    finally:
        ro.chmod(0o755)


def test_written_files_have_normal_permissions(trained_run):
    mask = os.umask(0)
    os.umask(mask)
    for p in trained_run.iterdir():
        if p.name != ".lock":
            assert p.stat().st_mode & 0o777 == 0o666 & ~mask, p.name


def test_a_refitted_grounder_record_resumes_the_run(small_data, fake_encoder, tmp_path):
    run = tmp_path / "run"
    make, cfg = _setup(small_data[0], 1)

    def fold(grounding: dict, epochs: int = 1):
        return train_fold(run, TT, make, load_bags("tabletop"), fake_encoder, with_overrides(cfg, epochs=epochs),
                          {"name": "tabletop", "grounding": grounding}, progress=False)

    fold({"score": None})
    w = _weights(run)
    fold({"score": "margin"})  # the grounder refitted with another setting: the same network, nothing to train
    assert json.loads((run / "config.json").read_text())["task"]["grounding"] == {"score": "margin"}
    assert _equal(_weights(run), w) and _log_epochs(run) == [1]
    fold({"score": "margin"}, epochs=2)
    assert _log_epochs(run) == [1, 2]
    cfg_path = run / "config.json"
    edited = json.loads(cfg_path.read_text())
    edited["task"]["name"] = "another"
    cfg_path.write_text(json.dumps(edited))
    with pytest.raises(LadybotError, match="not the config these weights were trained with"):
        load_run(run, "cpu")
