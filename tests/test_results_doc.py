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
    name = "grounding_test.json"
    if not (copy / name).exists():
        pytest.skip(f"no {name}")
    before = gen.generate(copy)
    d = json.loads((copy / name).read_text())
    d["test"]["linear"] = 0.123456
    (copy / name).write_text(json.dumps(d))
    after = gen.generate(copy)
    assert after != before and "0.123" in after and "0.123" not in before
