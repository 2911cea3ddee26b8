"""Rooms of a size one can hold: no class over 200 lines and no function over 80 in the package."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).parents[1] / "src" / "ladybot"
MAX_CLASS = 200
MAX_FUNCTION = 80


def _too_long(tree: ast.AST, where: str) -> list[str]:
    out = []
    for node in ast.walk(tree):
        limit = MAX_CLASS if isinstance(node, ast.ClassDef) else (
            MAX_FUNCTION if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef) else None)
        if limit is not None and (n := node.end_lineno - node.lineno + 1) > limit:
            out.append(f"{where}:{node.lineno} {node.name} is {n} lines (at most {limit})")
    return out


def test_no_class_over_200_lines_and_no_function_over_80():
    files = sorted(SRC.rglob("*.py"))
    assert len(files) > 50
    found = [m for p in files for m in _too_long(ast.parse(p.read_text("utf-8")), str(p.relative_to(SRC)))]
    assert not found, "\n".join(found)


@pytest.mark.parametrize("body,kind", [("    x = 1\n" * 81, "def"), ("    x = 1\n" * 200, "class")])
def test_the_check_sees_an_overlong_function_or_class(body, kind):
    src = f"{kind} big{'()' if kind == 'def' else ''}:\n{body}"
    assert _too_long(ast.parse(src), "x.py")
