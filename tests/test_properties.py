"""Property-based tests (hypothesis) of the file readers and argument checks: whatever the
bytes or values, the answer is a valid result or a LadybotError, never another exception."""

from __future__ import annotations

import json
import math
from types import SimpleNamespace

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ladybot.errors import LadybotError
from ladybot.io import read_json

# derandomize: the same examples on every run, so CI is repeatable; raise max_examples locally to search wider
FAST = settings(max_examples=40, deadline=None, derandomize=True,
                suppress_health_check=[HealthCheck.function_scoped_fixture])

json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats(allow_nan=False) | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=6), inner, max_size=4),
    max_leaves=12,
)


@FAST
@given(data=st.binary(max_size=200))
def test_read_json_on_any_bytes(tmp_path, data):
    p = tmp_path / "f.json"
    p.write_bytes(data)
    try:
        obj = read_json(p)
    except LadybotError:
        return
    assert isinstance(obj, dict)


@FAST
@given(meta=st.dictionaries(st.sampled_from(["format", "fps", "splits", "hash", "x"]), json_values, max_size=5))
def test_read_meta_on_any_object(tmp_path, meta):
    from ladybot.data.episodes import read_meta

    meta.setdefault("format", "ladybot-tabletop")
    (tmp_path / "meta.json").write_text(json.dumps(meta))
    try:
        out = read_meta(tmp_path)
    except LadybotError:
        return
    assert out["fps"] > 0 and isinstance(out["splits"], dict)


@FAST
@given(text=st.text(alphabet=st.sampled_from("linearcicu \t\n#\ufeffx"), max_size=80))
def test_instruction_file_on_any_text(tmp_path, text):
    from ladybot.language.instructions import read_instruction_file

    p = tmp_path / "i.tsv"
    p.write_text(text, encoding="utf-8")
    try:
        ins = read_instruction_file(p, ("linear", "circular"))
    except LadybotError:
        return
    assert ins and all(i.cls in ("linear", "circular") and i.text.strip() for i in ins)


@FAST
@given(rows=st.lists(st.lists(st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.just("x")),
                              min_size=63, max_size=65), max_size=3))
def test_read_skeleton_on_any_table(tmp_path, rows):
    from ladybot.data.fphab import MAX_JOINT_MM, read_skeleton

    p = tmp_path / "skeleton.txt"
    p.write_text("\n".join(" ".join(str(v) for v in r) for r in rows))
    try:
        joints = read_skeleton(p)
    except LadybotError:
        return
    assert joints.shape[1:] == (21, 3) and (joints.size == 0 or abs(joints).max() <= MAX_JOINT_MM / 1000)


numbers = st.one_of(st.integers(-10**12, 10**12), st.floats(allow_nan=True, allow_infinity=True), st.none())


@FAST
@given(values=st.fixed_dictionaries({k: numbers for k in ("seed", "episodes", "workers", "lookahead", "frame")}))
def test_check_args_accepts_only_what_the_rules_allow(values):
    from ladybot.validate import ARG_RULES, check_args

    ok = True
    for k, v in values.items():
        if v is None:
            continue
        kind, lo, hi = ARG_RULES[k]
        if kind == "int":
            ok &= isinstance(v, int) and lo <= v and (hi is None or v <= hi)
        else:
            ok &= isinstance(v, (int, float)) and math.isfinite(v) and lo < v <= hi
    try:
        check_args(SimpleNamespace(**values))
    except LadybotError:
        assert not ok
        return
    assert ok


@FAST
@given(lr=st.floats(allow_nan=True, allow_infinity=True), mix=st.floats(allow_nan=True, allow_infinity=True),
       seed=st.integers(-5, 2**40), threads=st.integers(-3, 10))
def test_resolve_config_never_lets_a_bad_number_through(lr, mix, seed, threads):
    from ladybot.tasks import get_task
    from ladybot.training.config import resolve_config

    try:
        cfg = resolve_config(get_task("tabletop"), "quick", lr=lr, text_mix=mix, seed=seed, threads=threads)
    except LadybotError:
        return
    assert 0 < cfg.optim.lr <= 10 and 0 <= cfg.language.text_mix <= 1 and 0 <= cfg.seed < 2**31 and cfg.runtime.threads >= 0


@FAST
@given(value=st.text(max_size=12))
def test_cli_number_options_on_any_text(tmp_path, capsys, value):
    from ladybot.cli import main

    try:
        rc = main(["train", "tabletop", "--data", str(tmp_path / "none"), "--out", str(tmp_path / "r"),
                   "--lr", value, "--epochs", "1"])
    except SystemExit as e:  # argparse: not a number at all
        assert e.code == 2
        return
    assert rc == 2  # a number out of range, or (valid) then the missing data: one clean line
    assert capsys.readouterr().err.strip().splitlines()[-1].startswith("ladybot: error: ")



@FAST
@given(data=st.data())
def test_split_validation_on_any_arrays(data):
    """Arbitrary dtypes, shapes and values for every array of a split: valid, or a LadybotError."""
    from hypothesis.extra import numpy as hnp

    from ladybot.data.episodes import ARRAY_KEYS, Episodes, validate

    dtypes = st.sampled_from([np.float64, np.float32, np.int8, np.int64, np.bool_, "U3"])
    e = data.draw(st.integers(1, 3))
    arrays = {}
    for k in ARRAY_KEYS:
        shape = {"positions": (e, 3, 52, 3), "classes": (e, 3)}.get(k, (e,))
        if data.draw(st.booleans()):
            shape = data.draw(hnp.array_shapes(min_dims=0, max_dims=4, max_side=3))
        arrays[k] = data.draw(hnp.arrays(data.draw(dtypes), shape))
    try:
        validate(Episodes(**arrays), "split")
    except LadybotError:
        return
    p = arrays["positions"]
    assert p.shape[-1] == 3 and np.all(np.isfinite(p)) and np.abs(p).max() <= 100.0
