"""Every public function and class has a numpydoc docstring (in the spirit of python-control's docstring test).

Read from the source with ``ast``: public modules are those without an underscored component;
public names do not start with an underscore.  A function or method that takes arguments has a
``Parameters`` section and one that returns a value a ``Returns`` (or ``Yields``) section;
properties need a docstring only.  A class whose constructor takes arguments documents them
(``Parameters`` or, for dataclasses, ``Attributes``) in its own docstring or its ``__init__``'s.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("avis_mb", "controllers", "identification")


def _section(doc: str | None, *names: str) -> bool:
    return bool(doc) and any(re.search(rf"^\s*{n}\s*\n\s*-{{3,}}", doc, re.M) for n in names)


def _arguments(fn: ast.FunctionDef | ast.AsyncFunctionDef) -> list[str]:
    a = fn.args
    names = [x.arg for x in a.posonlyargs + a.args + a.kwonlyargs]
    names += [x.arg for x in (a.vararg, a.kwarg) if x is not None]
    return [n for n in names if n not in ("self", "cls")]


def _returns_value(fn: ast.FunctionDef | ast.AsyncFunctionDef) -> bool:
    if fn.returns is not None:
        return not (isinstance(fn.returns, ast.Constant) and fn.returns.value is None)
    todo, found = list(fn.body), False
    while todo:  # return statements of this function, not of nested ones
        node = todo.pop()
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef, ast.Lambda)):
            continue
        if isinstance(node, ast.Return) and node.value is not None and not (
                isinstance(node.value, ast.Constant) and node.value.value is None):
            found = True
        todo.extend(ast.iter_child_nodes(node))
    return found


def _decorators(fn: ast.AST) -> set[str]:
    return {ast.unparse(d).split("(")[0].split(".")[-1] for d in getattr(fn, "decorator_list", [])}


def _check_function(fn, where: str, out: list[str]) -> None:
    doc = ast.get_docstring(fn)
    decos = _decorators(fn)
    if not doc:
        out.append(f"{where}: no docstring")
        return
    if decos & {"property", "cached_property", "setter"}:
        return
    if _arguments(fn) and not _section(doc, "Parameters"):
        out.append(f"{where}: takes {', '.join(_arguments(fn))} but has no Parameters section")
    if _returns_value(fn) and not _section(doc, "Returns", "Yields"):
        out.append(f"{where}: returns a value but has no Returns section")


def _check_class(cls: ast.ClassDef, where: str, out: list[str]) -> None:
    doc = ast.get_docstring(cls)
    if not doc:
        out.append(f"{where}: no docstring")
    body = {n.name: n for n in cls.body if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef))}
    init = body.get("__init__")
    dataclass = "dataclass" in _decorators(cls)
    fields = [n for n in cls.body if isinstance(n, ast.AnnAssign)]
    if init is not None and _arguments(init):
        if not (_section(doc, "Parameters") or _section(ast.get_docstring(init), "Parameters")):
            out.append(f"{where}: the constructor takes {', '.join(_arguments(init))} but no Parameters are documented")
    elif dataclass and fields and not _section(doc, "Parameters", "Attributes"):
        out.append(f"{where}: a dataclass without Parameters or Attributes")
    for name, fn in body.items():
        if not name.startswith("_"):
            _check_function(fn, f"{where}.{name}", out)


def missing(root: Path) -> list[str]:
    """Every public function, method or class without the numpydoc sections it needs."""
    out: list[str] = []
    for pkg in PACKAGES:
        for path in sorted((root / pkg).rglob("*.py")):
            rel = path.relative_to(root)
            if "__pycache__" in rel.parts or any(p.startswith("_") and p != "__init__.py" for p in rel.parts):
                continue
            tree = ast.parse(path.read_text(), str(path))
            for node in tree.body:
                if getattr(node, "name", "_").startswith("_"):
                    continue
                where = f"{rel}:{node.lineno} {node.name}" if hasattr(node, "name") else ""
                if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                    _check_function(node, where, out)
                elif isinstance(node, ast.ClassDef):
                    _check_class(node, where, out)
    return out


def test_every_public_function_and_class_has_a_numpydoc_docstring():
    found = missing(ROOT)
    assert not found, f"{len(found)} docstrings missing or incomplete:\n" + "\n".join(found)


def test_the_docstring_checker_flags_what_it_should(tmp_path):
    pkg = tmp_path / "controllers"
    pkg.mkdir()
    (pkg / "demo.py").write_text('''
def good(x: float) -> float:
    """Twice x.

    Parameters
    ----------
    x : float

    Returns
    -------
    float
    """
    return 2 * x


def no_params(x):
    """Twice x."""
    return 2 * x


def undocumented():
    pass


class Thing:
    """A thing."""

    def __init__(self, n: int) -> None:
        self.n = n

    @property
    def size(self) -> int:
        """Its size."""
        return self.n
''')
    found = missing(tmp_path)
    assert len(found) == 4, found
    assert any("no_params" in f and "Parameters" in f for f in found)
    assert any("no_params" in f and "Returns" in f for f in found)
    assert any("undocumented" in f and "no docstring" in f for f in found)
    assert any("Thing" in f and "constructor" in f for f in found)
