"""The size rules of the packages the loop, the harness and the experiment live in: modules under ~350
lines, functions under ~60 (issue 11). Measured with ``ast`` (a function's lines include its docstring)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("vla_lie_head/training", "vla_lie_head/experiment", "vla_lie_head/cli", "libero_eval")
MAX_MODULE_LINES = 350
MAX_FUNCTION_LINES = 60
EXCEPTIONS: dict[str, int] = {}  # "path:function" -> a larger limit, with the reason beside it


def _files() -> list[Path]:
    return sorted(p for pkg in PACKAGES for p in (ROOT / pkg).rglob("*.py"))


@pytest.mark.parametrize("path", _files(), ids=lambda p: p.relative_to(ROOT).as_posix())
def test_module_and_function_sizes(path):
    rel = path.relative_to(ROOT).as_posix()
    source = path.read_text()
    assert len(source.splitlines()) <= MAX_MODULE_LINES, f"{rel}: {len(source.splitlines())} lines"
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            n = node.end_lineno - node.lineno + 1
            limit = EXCEPTIONS.get(f"{rel}:{node.name}", MAX_FUNCTION_LINES)
            assert n <= limit, f"{rel}:{node.lineno} {node.name} has {n} lines (limit {limit})"
