"""The shape issue #28 gave the trainer: short functions in train/ and cli/, an env-step
loop that fits a screen, TD3 readable in autograd and torch's private API only in the
fast path."""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "robotkit"

LONGEST_FUNCTION = 80
LONGEST_LOOP = 60


def _functions(path: Path) -> list[tuple[str, int]]:
    """(qualified name, lines) of every function in ``path``, methods and nested ones too."""
    found = []

    def visit(node: ast.AST, prefix: str) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
                name = f"{prefix}{child.name}"
                if not isinstance(child, ast.ClassDef):
                    assert child.end_lineno is not None
                    found.append((name, child.end_lineno - child.lineno + 1))
                visit(child, name + ".")
            else:
                visit(child, prefix)

    visit(ast.parse(path.read_text(encoding="utf-8")), "")
    return found


def test_no_function_in_train_or_the_cli_is_over_80_lines() -> None:
    long = [
        f"{path.relative_to(PACKAGE.parent)}:{name} ({lines} lines)"
        for folder in ("train", "cli")
        for path in sorted((PACKAGE / folder).rglob("*.py"))
        for name, lines in _functions(path)
        if lines > LONGEST_FUNCTION
    ]
    assert not long, long


def test_the_env_step_loop_fits_a_screen() -> None:
    lengths = dict(_functions(PACKAGE / "train" / "loop.py"))
    assert lengths["Trainer._loop"] <= LONGEST_LOOP


def test_td3_is_autograd_and_torch_private_api_stays_in_the_fast_path() -> None:
    assert "backward()" in (PACKAGE / "agents" / "td3.py").read_text(encoding="utf-8")
    private = [
        f"{path.relative_to(PACKAGE.parent)}:{number}"
        for path in sorted(PACKAGE.rglob("*.py"))
        if (PACKAGE / "agents" / "fast") not in path.parents
        for number, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1)
        if "torch._" in line
    ]
    assert not private, private
