"""Every option of every script in scripts/ has a help text that gives its default.

The scripts are read, not run: each ``add_argument`` call in ``scripts/*.py`` (found with
:mod:`ast`) must have a non-empty ``help`` keyword, and that help must say the option's default
("default ...") or that it is required.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

SCRIPTS = sorted((Path(__file__).resolve().parents[1] / "scripts").glob("*.py"))


def _text(node: ast.expr) -> str | None:
    """The string a help keyword gives: a constant, an f-string's literal parts, a sum of those; else None."""
    if isinstance(node, ast.Constant) and isinstance(node.value, str):
        return node.value
    if isinstance(node, ast.JoinedStr):
        return "".join(v.value if isinstance(v, ast.Constant) else "{}" for v in node.values)
    if isinstance(node, ast.BinOp) and isinstance(node.op, ast.Add):
        left, right = _text(node.left), _text(node.right)
        return None if left is None or right is None else left + right
    return None


def options(path: Path) -> list[tuple[str, int, dict[str, ast.expr]]]:
    """Per ``add_argument`` call of a script: the option's name, its line and its keywords."""
    found = []
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.func.attr == "add_argument":
            names = [a.value for a in node.args if isinstance(a, ast.Constant) and isinstance(a.value, str)]
            found.append((names[0] if names else "?", node.lineno, {k.arg: k.value for k in node.keywords if k.arg}))
    return found


def missing_help(path: Path) -> list[str]:
    """The options of a script without a help text, or whose help names neither a default nor 'required'."""
    bad = []
    for name, line, kw in options(path):
        text = _text(kw["help"]) if "help" in kw else None
        if not (text or "").strip():
            bad.append(f"{path.name}:{line} {name}: no help text")
        elif "default" not in text and "required" not in text:
            bad.append(f"{path.name}:{line} {name}: the help does not give the default")
    return bad


def test_the_scripts_have_options():
    counted = {p.name: len(options(p)) for p in SCRIPTS}
    assert counted["adaptation_montecarlo.py"] >= 9 and counted["compare_plants.py"] >= 5
    assert sum(counted.values()) > 80


@pytest.mark.parametrize("path", SCRIPTS, ids=lambda p: p.name)
def test_every_option_has_a_help_with_its_default(path):
    assert missing_help(path) == []


def test_a_removed_help_is_found(tmp_path):
    script = tmp_path / "s.py"
    script.write_text("import argparse\np = argparse.ArgumentParser()\n"
                      "p.add_argument('--a', type=int, default=1, help='a count (default 1)')\n"
                      "p.add_argument('--b', type=int, default=2)\n"
                      "p.add_argument('--c', help='')\n"
                      "p.add_argument('--d', default=3, help='no word on what it is by default'.upper().lower()[:5])\n"
                      "p.add_argument('--e', default=4, help='a number')\n"
                      "p.add_argument('--f', required=True, help=f'a folder {1} (required)')\n")
    assert [m.split(" ", 1)[1] for m in missing_help(script)] == [
        "--b: no help text", "--c: no help text", "--d: no help text", "--e: the help does not give the default"]
