"""The layering of the package, read from the source with ``ast`` (function-local imports included).

Layers import only downward (README, Architecture):

- ``avis_mb.model``: nothing of ours above it;
- ``avis_mb.derivation``: the model;
- ``avis_mb.sim``: the model;
- ``avis_mb.io``: the model and the simulation (the simulated back-end, the plant server);
- ``avis_mb.viewer``: the model and the run logs;
- ``controllers``: the model and the I/O interface (``Measurement``, ``Command``);
- ``identification``: the model, the simulation and the I/O;
- ``avis_mb.app`` and ``scripts``: anything (the one layer that wires controllers,
  identification and a plant together).

No module imports another package's private module (``controllers._kernels``) or a private name
(``_helper``) from another layer.
"""

from __future__ import annotations

import ast
import functools
import shutil
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("avis_mb", "controllers", "identification")

ALLOWED: dict[str, tuple[str, ...]] = {
    "avis_mb.model": (),
    "avis_mb.derivation": ("avis_mb.model",),
    "avis_mb.sim": ("avis_mb.model",),
    "avis_mb.io": ("avis_mb.model", "avis_mb.sim"),
    "avis_mb.viewer": ("avis_mb.model", "avis_mb.io.runlog"),
    "controllers": ("avis_mb.model", "avis_mb.io.interface"),
    "identification": ("avis_mb.model", "avis_mb.sim", "avis_mb.io"),
    "avis_mb.app": ("avis_mb", "controllers", "identification"),
    "scripts": ("avis_mb", "controllers", "identification"),
    "avis_mb": ("avis_mb.model",),  # the package's __init__ re-exports the model
}
"""Layer -> what it may import besides itself (prefixes of dotted module names)."""


def _within(name: str, prefix: str) -> bool:
    return name == prefix or name.startswith(prefix + ".")


def layer_of(module: str) -> str:
    """The layer a module belongs to: the longest key of ALLOWED that is a prefix of it."""
    return max((k for k in ALLOWED if _within(module, k)), key=len)


def module_name(path: Path, root: Path) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _is_module(name: str, root: Path) -> bool:
    base = root.joinpath(*name.split("."))
    return base.with_suffix(".py").is_file() or (base / "__init__.py").is_file()


@functools.lru_cache(maxsize=None)
def _nodes(text: str, kinds: tuple[type, ...]) -> tuple[ast.AST, ...]:
    """The nodes of these kinds in a source text, parsed once per text (the planted copies share the rest)."""
    return tuple(node for node in ast.walk(ast.parse(text)) if isinstance(node, kinds))


def imports_of(path: Path, root: Path) -> list[tuple[int, str, str | None]]:
    """(line, imported module, imported name or None) of every import in a file, ours only.

    Relative imports are resolved; ``from package import submodule`` counts as an import of the
    submodule.
    """
    module = module_name(path, root)
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    out = []
    for node in _nodes(path.read_text(), (ast.Import, ast.ImportFrom)):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name, None) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            for a in node.names:
                sub = f"{target}.{a.name}"
                out.append((node.lineno, sub, None) if _is_module(sub, root) else (node.lineno, target, a.name))
    return [x for x in out if x[1].split(".")[0] in PACKAGES]


def violations(root: Path) -> list[str]:
    """Every import against the layering or of another layer's private module or name."""
    found = []
    files = [p for pkg in PACKAGES for p in (root / pkg).rglob("*.py")] + sorted((root / "scripts").glob("*.py"))
    for path in files:
        if "__pycache__" in path.parts:
            continue
        module = module_name(path, root)
        layer = layer_of(module)
        where = f"{path.relative_to(root)}"
        for line, target, name in imports_of(path, root):
            t_layer = layer_of(target)
            if t_layer != layer and not any(_within(target, a) for a in ALLOWED[layer]):
                found.append(f"{where}:{line}: layer {layer} imports {target} (layer {t_layer})")
            if t_layer != layer:
                private = [p for p in target.split(".") if p.startswith("_") and not p.startswith("__")]
                if private:
                    found.append(f"{where}:{line}: imports the private module {target} of layer {t_layer}")
                if name is not None and name.startswith("_"):
                    found.append(f"{where}:{line}: imports the private name {name} from {target}")
    return found


def test_every_import_respects_the_layers():
    found = violations(ROOT)
    assert not found, "imports against the layering:\n" + "\n".join(found)


def test_the_checker_sees_the_layers_it_guards():
    """Every package file maps to a declared layer, and the checker reads function-local imports."""
    layers = {layer_of(module_name(p, ROOT)) for pkg in PACKAGES for p in (ROOT / pkg).rglob("*.py")}
    assert layers == set(ALLOWED) - {"scripts"}
    local = [t for _, t, _ in imports_of(ROOT / "avis_mb" / "app" / "cli.py", ROOT)]
    assert "avis_mb.derivation.check" in local  # imported inside a function there


PLANTED = {
    "avis_mb/model/kernel.py": "    from avis_mb.app import scenarios  # planted\n",
    "avis_mb/sim/plant.py": "    from controllers.skyhook import Skyhook  # planted\n",
    "controllers/skyhook.py": "    from avis_mb.sim.plant import Plant  # planted\n",
    "identification/fit.py": "    from controllers import _kernels  # planted\n",
    "avis_mb/viewer/view.py": "    from ..io.sim_io import SimulatedIO  # planted\n",
}


def test_a_planted_upward_import_fails(tmp_path):
    """A copy of the source with one upward import inside a function in each of five files: each is caught,
    naming its file and line, and nothing else is."""
    for pkg in (*PACKAGES, "scripts"):
        shutil.copytree(ROOT / pkg, tmp_path / pkg, ignore=shutil.ignore_patterns("__pycache__"))
    for victim, line in PLANTED.items():
        path = tmp_path / victim
        path.write_text(path.read_text() + "\n\ndef _planted() -> None:\n" + line)
    found = violations(tmp_path)
    for victim in PLANTED:
        assert any(f.startswith(victim) for f in found), (victim, found)
    assert all(any(f.startswith(v) for v in PLANTED) for f in found), found


def private_reaches(root: Path) -> list[str]:
    """Every ``obj._name`` where ``obj`` is not ``self`` or ``cls``: reaching into another object's state."""
    found = []
    for pkg in PACKAGES:
        for path in (root / pkg).rglob("*.py"):
            if "__pycache__" in path.parts:
                continue
            for node in _nodes(path.read_text(), (ast.Attribute,)):
                if (isinstance(node, ast.Attribute) and node.attr.startswith("_") and not node.attr.startswith("__")
                        and not (isinstance(node.value, ast.Name) and node.value.id in ("self", "cls"))):
                    found.append(f"{path.relative_to(root)}:{node.lineno}: {ast.unparse(node)}")
    return found


def test_no_object_reaches_into_another_objects_private_state():
    found = private_reaches(ROOT)
    assert not found, "access to another object's underscored attributes:\n" + "\n".join(found)


def test_a_planted_private_reach_fails(tmp_path):
    for pkg in PACKAGES:
        shutil.copytree(ROOT / pkg, tmp_path / pkg, ignore=shutil.ignore_patterns("__pycache__"))
    path = tmp_path / "avis_mb" / "io" / "sim_io.py"
    path.write_text(path.read_text() + "\n\ndef _planted(plant):\n    return plant._S\n")
    found = private_reaches(tmp_path)
    assert len(found) == 1 and "plant._S" in found[0], found
