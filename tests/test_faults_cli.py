"""Hostile but realistic command lines and files: each is one line ``ladybot: error: ...`` and
exit 2 (or a correct result), checked before work starts; ``reproduce`` tells the truth."""

from __future__ import annotations

import io
import json
import shutil
import time
from pathlib import Path

import numpy as np
import pytest
from safetensors.torch import load_file, save_file

from ladybot.cli import main
from ladybot.data.episodes import dataset_hash
from ladybot.errors import LadybotError
from ladybot.io import file_sha256, hash_arrays
from ladybot.lock import folder_lock
from ladybot.training.checkpoint import MANIFEST
from ladybot.training.runs import weights_path


def _err(capsys) -> str:
    cap = capsys.readouterr()
    err = cap.err.strip().splitlines()
    assert err, "expected an error message"
    assert err[-1].startswith("ladybot: error: "), err
    assert "Traceback" not in cap.err
    return err[-1]


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    d = tmp_path_factory.mktemp("faults-cli")
    assert main(["data", "tabletop", "--out", str(d / "data"), "--episodes", "10", "--seed", "1"]) == 0
    assert main(["train", "tabletop", "--data", str(d / "data"), "--out", str(d / "run"), "--profile", "quick",
                 "--epochs", "1", "--device", "cpu", "--threads", "1", "--variant", "bag"]) == 0
    return d


PREDICT = ["--episode", "0", "--frame", "120", "--lookahead", "0.25", "--instruction", "the sliding box", "--device", "cpu"]


@pytest.mark.parametrize("extra,msg", [
    (["--seed", "-1"], "--seed must be in"),
    (["--lr", "nan"], "--lr must be a finite number"),
    (["--lr", "-1"], "--lr must be in"),
    (["--lam", "nan"], "--lam must be a finite number"),
    (["--threads", "-1"], "--threads must be in"),
    (["--text-mix", "5"], "--text-mix must be in [0.0, 1.0]"),
    (["--text-noise", "inf"], "--text-noise must be a finite"),
    (["--epochs", "0"], "--epochs must be in"),
    (["--batch-size", "0"], "--batch-size must be in"),
])
def test_bad_training_options_are_refused_before_work(extra, msg, tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["train", "tabletop", "--data", str(tmp_path / "nodata"), "--out", str(out), *extra]) == 2
    assert msg in _err(capsys)
    assert not out.exists()  # nothing was started
    assert main(["train", "hands", "--data", str(tmp_path / "nodata"), "--out", str(out), *extra]) == 2
    assert msg in _err(capsys)


@pytest.mark.parametrize("argv,msg", [
    (["reproduce", "--workers", "0"], "--workers must be in"),
    (["reproduce", "--seeds", "0"], "--seeds must be in"),
    (["reproduce", "--epochs", "0"], "--epochs must be in"),
    (["reproduce", "--only", "hands", "--fphab", "/no/such/fphab"], "does not exist"),
    (["data", "tabletop", "--episodes", "1"], "--episodes must be in"),
    (["data", "tabletop", "--seed", "-3"], "--seed must be in"),
    (["data", "hands", "--subjects", "0"], "--subjects must be in"),
    (["grasp", "--run", "r", "--data", "d", "--sequences", "0"], "--sequences must be in"),
])
def test_bad_options_of_other_commands(argv, msg, tmp_path, capsys):
    out = tmp_path / "out"
    if argv[0] in ("reproduce", "data"):
        argv = [*argv[:2], "--out", str(out), *argv[2:]] if argv[0] == "data" else [argv[0], "--out", str(out), *argv[1:]]
    assert main(argv) == 2
    assert msg in _err(capsys)
    assert not out.exists()


def test_lookahead_nan_and_non_utf8_arguments(trained, capsys):
    base = ["predict", "--run", str(trained / "run"), "--data", str(trained / "data")]
    argv = [*base, *PREDICT]
    argv[argv.index("0.25")] = "nan"
    assert main(argv) == 2
    assert "--lookahead must be a finite number" in _err(capsys)
    assert main(["train", "tabletop", "--data", "caf\udce9", "--out", "x"]) == 2  # b'caf\xe9' from a Latin-1 shell
    assert "not valid UTF-8" in _err(capsys)


def test_output_paths_that_are_files_or_hold_a_data_set(trained, tmp_path, capsys):
    f = tmp_path / "file"
    f.write_text("mine")
    for argv in (["data", "tabletop", "--out", str(f)], ["data", "hands", "--out", str(f)],
                 ["reproduce", "--out", str(f)],
                 ["train", "tabletop", "--data", str(trained / "data"), "--out", str(f)]):
        assert main(argv) == 2
        assert "file" in _err(capsys)
    assert f.read_text() == "mine"
    before = (trained / "data" / "meta.json").read_bytes()
    assert main(["data", "tabletop", "--out", str(trained / "data"), "--seed", "5"]) == 2
    assert "already exists" in _err(capsys)
    assert (trained / "data" / "meta.json").read_bytes() == before


def test_run_folders_of_the_other_task_are_refused(trained, tmp_path, capsys):
    hdata = tmp_path / "hdata"
    assert main(["data", "hands", "--out", str(hdata), "--subjects", "2", "--sequences-per-action", "1"]) == 0
    before = sorted(p.name for p in (trained / "run").iterdir())
    assert main(["train", "hands", "--data", str(hdata), "--out", str(trained / "run"), "--epochs", "1"]) == 2
    assert "holds a single-split (table-top) run" in _err(capsys)
    assert sorted(p.name for p in (trained / "run").iterdir()) == before
    hands = tmp_path / "hrun"
    hands.mkdir()
    (hands / "run.json").write_text("{}")
    assert main(["train", "tabletop", "--data", str(trained / "data"), "--out", str(hands)]) == 2
    assert "holds a run with folds (hand run)" in _err(capsys)
    other = tmp_path / "thesis"
    other.mkdir()
    (other / "chapter1.tex").write_text("x")
    assert main(["train", "tabletop", "--data", str(trained / "data"), "--out", str(other)]) == 2
    assert "not a ladybot run" in _err(capsys)


def _copy_data(trained, tmp_path) -> tuple[Path, dict]:
    d = tmp_path / "data"
    shutil.copytree(trained / "data", d)
    with np.load(d / "test.npz") as z:
        return d, {k: z[k] for k in z.files}


def _write_split(d: Path, arrays: dict, fix_hash: bool = True) -> None:
    np.savez(d / "test.npz", **arrays)
    if fix_hash:  # a consistent forgery of the split: only the data checks can catch it
        meta = json.loads((d / "meta.json").read_text())
        meta["splits"]["test"]["hash"] = hash_arrays(arrays)
        meta["hash"] = dataset_hash(meta)
        (d / "meta.json").write_text(json.dumps(meta))


def test_forged_meta_hash_is_refused(trained, tmp_path, capsys):
    d, arrays = _copy_data(trained, tmp_path)
    arrays["positions"] = arrays["positions"] + 0.01
    np.savez(d / "test.npz", **arrays)
    meta = json.loads((d / "meta.json").read_text())
    meta["splits"]["test"]["hash"] = hash_arrays(arrays)  # the split hash updated, the top-level one kept
    (d / "meta.json").write_text(json.dumps(meta))
    for cmd in (["eval", "tabletop", "--run", str(trained / "run"), "--data", str(d)],
                ["predict", "--run", str(trained / "run"), "--data", str(d), *PREDICT]):
        assert main(cmd) == 2
        assert "does not follow from its splits' hashes" in _err(capsys)


@pytest.mark.parametrize("change,msg", [
    (lambda a: a.update(positions=a["positions"].astype(str)), "positions must be numbers"),
    (lambda a: a["classes"].__setitem__((0, 0), 7), "classes must be in 0..2"),
    (lambda a: a["positions"].__setitem__((0, 0, 60, 0), 1e39), "not physically plausible"),
    (lambda a: a["positions"].__setitem__((1, 1, 70, 2), 1e30), "not physically plausible"),
    (lambda a: a.update(speed=np.full_like(a["speed"], np.inf)), "speed must be finite"),
])
def test_absurd_data_is_refused_before_evaluating(trained, tmp_path, capsys, change, msg):
    d, arrays = _copy_data(trained, tmp_path)
    change(arrays)
    _write_split(d, arrays)
    assert main(["predict", "--run", str(trained / "run"), "--data", str(d), "--split", "test", *PREDICT]) == 2
    assert msg in _err(capsys)


@pytest.mark.parametrize("content,msg", [
    (b"[1, 2, 3]", "expected a JSON object, got list"),
    (b'{"format": "ladybot-tabletop"}', "fps must be a positive number"),
    (b'{"format": "ladybot-tabletop", "fps": 240, "splits": []}', "'splits' must map"),
    (b"\xff\xfe\x00binary", "not UTF-8"),
    (b'"just a string"', "expected a JSON object"),
])
def test_malformed_meta_json(trained, tmp_path, capsys, content, msg):
    d, _ = _copy_data(trained, tmp_path)
    (d / "meta.json").write_bytes(content)
    assert main(["predict", "--run", str(trained / "run"), "--data", str(d), *PREDICT]) == 2
    assert msg in _err(capsys)


def test_utf8_bom_in_meta_json_and_tsv_is_tolerated(trained, tmp_path, capsys):
    d, _ = _copy_data(trained, tmp_path)
    (d / "meta.json").write_bytes(b"\xef\xbb\xbf" + (d / "meta.json").read_bytes())
    assert main(["predict", "--run", str(trained / "run"), "--data", str(d), *PREDICT]) == 0
    capsys.readouterr()
    from ladybot.language.instructions import read_instruction_file

    tsv = tmp_path / "bom.tsv"
    tsv.write_bytes("\ufefflinear\tthe sliding one\ncircular\tthe spinning one\n".encode())
    assert [i.cls for i in read_instruction_file(tsv, ("linear", "circular"))] == ["linear", "circular"]


@pytest.mark.parametrize("content,msg", [
    (b"[]", "expected a JSON object"),
    (b"{}", "no valid model section"),
    (b"\xc3\x28 not utf-8", "not UTF-8"),
])
def test_malformed_config_json(trained, tmp_path, capsys, content, msg):
    run = tmp_path / "run"
    shutil.copytree(trained / "run", run)
    (run / "config.json").write_bytes(content)
    assert main(["predict", "--run", str(run), "--data", str(trained / "data"), *PREDICT]) == 2
    assert msg in _err(capsys)


def test_non_finite_outputs_never_reach_json(trained, tmp_path, capsys):
    run = tmp_path / "run"
    shutil.copytree(trained / "run", run)
    w = weights_path(run)
    t = load_file(str(w))
    save_file({k: (v * 1e37 if k.endswith("weight") else v) for k, v in t.items()}, str(w))
    m = json.loads((run / MANIFEST).read_text())
    m["weights"]["sha256"] = file_sha256(w)  # forged consistently: the output check is what stops it
    (run / MANIFEST).write_text(json.dumps(m))
    assert main(["predict", "--run", str(run), "--data", str(trained / "data"), *PREDICT]) == 2
    assert "NaN or infinite outputs" in _err(capsys)
    assert capsys.readouterr().out == ""
    assert main(["eval", "tabletop", "--run", str(run), "--data", str(trained / "data"), "--device", "cpu"]) == 2
    assert "NaN or infinite outputs" in _err(capsys)


def test_hand_joints_of_absurd_magnitude_are_refused(tmp_path):
    from ladybot.data.fphab import read_skeleton

    row = " ".join(["1"] + ["100.0"] * 63)
    f = tmp_path / "skeleton.txt"
    f.write_text(row + "\n" + row.replace("100.0", "1e300", 1) + "\n")
    with pytest.raises(LadybotError, match="beyond 10000 mm at row 2"):
        read_skeleton(f)
    f.write_bytes(b"\xef\xbb\xbf" + (row + "\n").encode())
    assert read_skeleton(f).shape == (1, 21, 3)


def test_figure_paths(tmp_path):
    from ladybot.io import figure_path

    assert figure_path(tmp_path, "figure4.png") == tmp_path / "figure4.png"
    assert figure_path(str(tmp_path / "new") + "/", "figure4.png") == tmp_path / "new" / "figure4.png"
    assert figure_path(tmp_path / "fig", "figure4.png") == tmp_path / "fig.png"
    assert figure_path(tmp_path / "fig.pdf", "figure4.png") == tmp_path / "fig.pdf"
    with pytest.raises(LadybotError, match="figures are written as"):
        figure_path(tmp_path / "fig.gif", "figure4.png")


# --------------------------------------------------------------------------- reproduce


def _broken(out, d, cfg):
    raise LadybotError("this stage is broken on purpose")


def _fine(out, d, cfg):
    from ladybot import progress

    for e in range(1, 3):
        progress.report(epoch=e, epochs=2, eta_s=0.0)
    return {"v": cfg["v"]}


def test_reproduce_exits_non_zero_after_writing_the_report_when_a_stage_failed(tmp_path, capsys, monkeypatch):
    import multiprocessing as mp

    from ladybot.pipeline import backends, engine, stages

    g = engine.Graph()
    g.add(engine.Job("a", f"{__name__}:_fine", {"v": 1}))
    g.add(engine.Job("b", f"{__name__}:_broken", {}))
    g.add(engine.Job("c", f"{__name__}:_fine", {"v": 2}, deps=("b",)))
    monkeypatch.setattr(stages, "build_graph", lambda cfg: g)

    def fork_backend(name, workers=None):
        b = backends.LocalBackend(1)
        b.ctx = mp.get_context("fork")  # forked workers share this test module as imported by pytest
        return b

    monkeypatch.setattr(backends, "make_backend", fork_backend)
    out = tmp_path / "out"
    assert main(["reproduce", "--out", str(out), "--only", "tabletop"]) == 1
    err = capsys.readouterr().err
    assert "[b] FAILED: this stage is broken on purpose" in err and "[c] not run: b failed" in err
    assert "ladybot: error: 2 stage(s) failed" in err.strip().splitlines()[-1]
    assert (out / "report.md").is_file() and "Failed stages" in (out / "report.md").read_text()
    assert json.loads((out / "a" / "manifest.json").read_text())["result"] == {"v": 1}  # what could finish, did


def test_a_second_reproduce_on_one_folder_is_refused(tmp_path, capsys):
    from ladybot.pipeline.engine import check_out

    out = tmp_path / "out"
    check_out(out)
    with folder_lock(out):
        assert main(["reproduce", "--out", str(out), "--only", "tabletop", "--episodes", "10", "--epochs", "1"]) == 2
        assert "is in use by pid" in _err(capsys)


def test_stage_view_plain_lines_and_live_table(tmp_path):
    from ladybot.pipeline.view import StageView

    (tmp_path / "train-x").mkdir()
    stream = io.StringIO()
    view = StageView(tmp_path, ["train-x", "eval-x"], live=False, stream=stream)
    view.t0 = 0
    view.log("[train-x] queued")
    (tmp_path / "train-x" / "progress.json").write_text(json.dumps({"epoch": 3, "epochs": 15, "eta_s": 120, "t": time.time()}))
    view.poll()
    view.event("train-x", "done", "done in 3.0 s")
    lines = stream.getvalue().splitlines()
    assert lines == ["[train-x] queued", "[train-x] running", "[train-x] epoch 3/15, ETA 2 min"]

    stream = io.StringIO()
    with StageView(tmp_path, ["train-x", "eval-x"], live=True, stream=stream) as live:
        live.t0 = 0
        live.poll()
        live.event("eval-x", "failed", "FAILED: boom")
    text = stream.getvalue()
    assert "train-x" in text and "epoch 3/15" in text and "failed" in text and "FAILED: boom" in text
