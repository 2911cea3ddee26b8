"""The committed measurements (``results/*.json``) and the page generated from them (``docs/results.md``).

A result file that no document cites is dead weight, and a figure in ``docs/results.md`` that
differs from its JSON is wrong: both fail here. Regenerate the page with ``make results-doc``.
"""

from __future__ import annotations

import importlib.util
import json
import shutil
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "results"


def _generator():
    """``tools/results_doc.py`` as a module (tools/ is not a package)."""
    spec = importlib.util.spec_from_file_location("results_doc", ROOT / "tools" / "results_doc.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _result_files() -> list[Path]:
    return sorted(RESULTS.glob("*.json"))


def test_there_are_results_and_each_records_its_command_and_commit() -> None:
    files = _result_files()
    assert files, "results/ holds no JSON"
    for f in files:
        d = json.loads(f.read_text())
        assert isinstance(d.get("command"), str) and d["command"].strip(), f"{f.name}: no command"
        assert isinstance(d.get("commit"), str) and d["commit"].strip(), f"{f.name}: no commit"


def test_every_result_file_is_cited_by_the_readme_or_a_doc() -> None:
    """Cited means named (``results/NAME.json``) or linked (``results.md#NAME``) outside the generated page."""
    texts = [(ROOT / "README.md").read_text()] + [
        p.read_text() for p in sorted((ROOT / "docs").glob("*.md")) if p.name != "results.md"]
    uncited = [f.name for f in _result_files()
               if not any(f"results/{f.name}" in t or f"results.md#{f.stem}" in t for t in texts)]
    assert not uncited, f"cited nowhere (README.md, docs/): {uncited}; cite them or delete them"


def test_results_page_is_what_the_generator_writes_now() -> None:
    doc = ROOT / "docs" / "results.md"
    assert doc.exists(), "docs/results.md is missing: run make results-doc"
    assert doc.read_text() == _generator().generate(RESULTS), "docs/results.md is stale: run make results-doc"


def test_every_file_has_a_section_with_its_command_and_commit() -> None:
    text = (ROOT / "docs" / "results.md").read_text()
    for f in _result_files():
        d = json.loads(f.read_text())
        section = text.split(f'<a id="{f.stem}"></a>', 1)
        assert len(section) == 2, f"no section for {f.name}"
        body = section[1].split("<a id=", 1)[0]
        assert d["command"] in body and d["commit"] in body


def test_a_changed_figure_changes_the_page(tmp_path: Path) -> None:
    """The comparison above catches an edited figure: the page is made from the numbers, not copied."""
    gen = _generator()
    copy = tmp_path / "results"
    shutil.copytree(RESULTS, copy)
    name = "grounder_test.json"
    if not (copy / name).exists():
        pytest.skip(f"no {name}")
    before = gen.generate(copy)
    d = json.loads((copy / name).read_text())
    d["test"]["linear"] = 0.123456  # a skip would be a silent pass: the file is committed
    (copy / name).write_text(json.dumps(d))
    after = gen.generate(copy)
    assert after != before and "0.123" in after and "0.123" not in before


def _bench_env_output(evaluate: bool) -> dict:
    """A result with the keys benchmarks/bench_env.py writes now: the env alone (no bare loop),
    ``repeats_agree``, and ``gt_policy_eval`` only with ``--evaluate``."""
    committed = json.loads((RESULTS / "env_overhead.json").read_text())
    env = {"episode_median_s": 0.1, "per_frame_median_ms": 0.34, "cpu_per_frame_median_ms": 0.1717,
           "real_time_factor": 12.31, "control_steps": 6072, "step_latency_median_ms": 0.0468,
           "step_latency_p99_ms": 4.1}
    d = {"command": "python benchmarks/bench_env.py --episodes 2", "commit": "abc1234", "ladybot_version": "0.1.0",
         "python": "3.11.7", "cpus": 2, "loadavg_before": [1.5, 1.0, 0.5], "loadavg_after": [1.6, 1.0, 0.5],
         "episodes": 2, "repeats": 1, "noise": "high", "torch_threads": 1, "env": env, "repeats_agree": True,
         "success": 2, "render": {"64x48_ms": 30.0, "320x240_ms": 80.0},
         "mp4_10s": {"wall_s": 2.5, "bytes": 14000, "video_frames": 240, "slowdown": 9.0, "size": [64, 48], "hold": 4}}
    if evaluate:
        d["gt_policy_eval"] = committed["gt_policy_eval"]
    return d


@pytest.mark.parametrize("evaluate", [False, True])
def test_the_env_section_renders_what_bench_env_writes_now(evaluate: bool) -> None:
    section = _generator().render("env_overhead", _bench_env_output(evaluate))
    assert "bare loop" not in section and "0.172" in section and "12.3" in section
    assert "2 of 2 grasped; every repeat of an episode gives the same outcome: yes" in section
    assert ("Wilson 95 %" in section) == evaluate


def test_the_env_section_of_a_file_with_the_bare_loop_shows_both_columns() -> None:
    d = json.loads((RESULTS / "env_overhead.json").read_text())
    if "run_episode" not in d:
        pytest.skip("the committed file has no bare-loop figures")
    section = _generator().render("env_overhead", d)
    assert "| figure | env | bare loop |" in section
    assert f"{d['run_episode']['cpu_per_frame_median_ms']:.3f}" in section
