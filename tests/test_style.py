"""House rules a reader relies on: every function of the package fits a screen (40 lines, after the
formatter), and no module of sami_ray/algo branches on a context kind's name (the kinds are classes)."""

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "sami_ray"
MAX_LINES = 40
KIND_NAMES = {"none", "lstm", "lstm_per_network", "gaussian"}


def test_every_function_in_the_package_is_at_most_40_lines():
    long = [
        f"{path.relative_to(PACKAGE.parent)}:{node.lineno} {node.name} ({node.end_lineno - node.lineno + 1} lines)"
        for path in sorted(PACKAGE.rglob("*.py"))
        for node in ast.walk(ast.parse(path.read_text()))
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and node.end_lineno - node.lineno + 1 > MAX_LINES
    ]
    assert long == []


def test_no_context_kind_string_is_compared_in_algo():
    def compares_a_kind(node: ast.AST) -> bool:
        return isinstance(node, ast.Compare) and any(
            isinstance(side, ast.Constant) and side.value in KIND_NAMES for side in (node.left, *node.comparators)
        )

    hits = [
        f"{path.name}:{node.lineno}"
        for path in sorted((PACKAGE / "algo").glob("*.py"))
        for node in ast.walk(ast.parse(path.read_text()))
        if compares_a_kind(node)
    ]
    assert hits == []
