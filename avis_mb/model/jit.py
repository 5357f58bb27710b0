"""Compiled kernels whose on-disk cache cannot go stale: numba's ``njit(cache=True)`` keyed on our sources.

numba's ``cache=True`` checks only the source file a function is defined in.  A
kernel that calls a kernel of another module, or reads a module global
computed from another module (a buffer offset), keeps its compiled code when
that other module changes, and silently computes with the old callee or the
old offset.  :func:`kernel` puts each module's cache in a directory named by
a hash of the module's source and of the source of every module of ours
(packages :data:`PACKAGES`) that it imports, transitively (found with
:mod:`ast`, relative imports resolved).  An edit anywhere in that closure
changes the directory, so the kernel compiles afresh; an unchanged tree finds
its cache again.

The cache lives under :func:`cache_root`: ``$AVIS_CACHE_DIR`` if set, else
``$NUMBA_CACHE_DIR/avis`` if set, else the user cache directory
(``~/.cache/avis/numba``, or under ``$XDG_CACHE_HOME``), with the hash as a
subfolder.  numba's global configuration is left as it was: its
user-provided cache locator reads ``numba.config.CACHE_DIR`` when a
dispatcher enables caching (inside ``njit(cache=True)(func)``), and only
for that call is it pointed at the kernel's directory.
"""

from __future__ import annotations

import ast
import functools
import hashlib
import importlib.util
import os
import sys
import tempfile
import threading
import warnings
from pathlib import Path
from typing import Any, Callable

import numba

__all__ = ["PACKAGES", "kernel", "cache_root", "cache_dir", "source_closure", "source_hash"]

PACKAGES = ("avis_mb", "controllers", "identification")
"""The top-level packages whose modules enter a kernel's source hash."""

_LOCK = threading.Lock()


def cache_root() -> Path:
    """The base directory of the kernels' caches (read from the environment at each call).

    Returns
    -------
    Path
        ``$AVIS_CACHE_DIR`` if set, else ``$NUMBA_CACHE_DIR/avis`` if set, else
        ``$XDG_CACHE_HOME/avis/numba`` (default ``~/.cache/avis/numba``).
    """
    if os.environ.get("AVIS_CACHE_DIR"):
        return Path(os.environ["AVIS_CACHE_DIR"]).expanduser()
    if os.environ.get("NUMBA_CACHE_DIR"):
        return Path(os.environ["NUMBA_CACHE_DIR"]).expanduser() / "avis"
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base).expanduser() / "avis" / "numba"


@functools.lru_cache(maxsize=None)
def _read(path: str, mtime_ns: int, size: int) -> tuple[bytes, tuple[tuple[int, str | None, tuple[str, ...]], ...]]:
    """Source bytes of ``path`` and its imports as (level, module, names) (keyed on mtime and size)."""
    data = Path(path).read_bytes()
    imports = []
    for node in ast.walk(ast.parse(data, filename=path)):
        if isinstance(node, ast.Import):
            imports.extend((0, alias.name, ()) for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            imports.append((node.level, node.module, tuple(alias.name for alias in node.names)))
    return data, tuple(imports)


def _source(path: Path) -> tuple[bytes, tuple[tuple[int, str | None, tuple[str, ...]], ...]]:
    st = path.stat()
    return _read(str(path), st.st_mtime_ns, st.st_size)


def _roots(module: str, path: Path) -> list[Path]:
    """Directories holding our top-level packages: first the one ``module`` was loaded from."""
    parts = module.split(".")
    depth = len(parts) if path.name == "__init__.py" else len(parts) - 1
    resolved = path.resolve()
    roots = [resolved.parents[depth]] if depth < len(resolved.parents) else []
    for top in PACKAGES:
        try:
            spec = importlib.util.find_spec(top)
        except (ImportError, ValueError):
            spec = None
        for loc in (spec.submodule_search_locations or []) if spec is not None else []:
            root = Path(loc).resolve().parent
            if root not in roots:
                roots.append(root)
    return roots


def _module_file(name: str, roots: list[Path]) -> Path | None:
    """The source file of module ``name`` of ours, or None (not ours, or not found)."""
    parts = name.split(".")
    if parts[0] not in PACKAGES:
        return None
    for root in roots:
        base = root.joinpath(*parts)
        if base.with_suffix(".py").is_file():
            return base.with_suffix(".py")
        if (base / "__init__.py").is_file():
            return base / "__init__.py"
    return None


def _imported(module: str, path: Path, roots: list[Path]) -> list[tuple[str, Path]]:
    """The modules of ours that the source of ``module`` (at ``path``) imports, anywhere in it."""
    package = module.split(".") if path.name == "__init__.py" else module.split(".")[:-1]
    out = []
    for level, name, names in _source(path)[1]:
        if level:
            if level - 1 > len(package):
                continue
            base = package[:len(package) - (level - 1)] + (name.split(".") if name else [])
            base_name = ".".join(base)
        else:
            base_name = name or ""
        candidates = []
        all_submodules = bool(names) and names != ("*",)
        for alias in names:  # `from pkg import mod` imports the submodule
            sub = f"{base_name}.{alias}"
            sub_file = _module_file(sub, roots)
            if sub_file is not None:
                candidates.append((sub, sub_file))
            else:
                all_submodules = False
        if not all_submodules:
            base_file = _module_file(base_name, roots)
            if base_file is not None:
                candidates.append((base_name, base_file))
        out.extend(candidates)
    return out


def source_closure(module: str, path: str | os.PathLike) -> dict[str, Path]:
    """Module ``module`` (source at ``path``) and every module of ours it imports, transitively.

    Parameters
    ----------
    module : str
        Dotted name of the module.
    path : path-like
        Its source file.

    Returns
    -------
    dict of str to Path
        Module name -> source file, the module itself included.
    """
    path = Path(path).resolve()
    roots = _roots(module, path)
    seen = {module: path}
    todo = [(module, path)]
    while todo:
        name, file = todo.pop()
        for dep, dep_file in _imported(name, file, roots):
            if dep not in seen:
                seen[dep] = dep_file.resolve()
                todo.append((dep, seen[dep]))
    return seen


def source_hash(module: str, path: str | os.PathLike) -> str:
    """A hash of the source of ``module`` and of the modules of :func:`source_closure`.

    Parameters
    ----------
    module : str
        Dotted name of the module.
    path : path-like
        Its source file.

    Returns
    -------
    str
        20 hexadecimal digits (SHA-256 over the sorted module names and their sources).
    """
    h = hashlib.sha256()
    for name, file in sorted(source_closure(module, path).items()):
        data = _source(file)[0]
        h.update(name.encode() + b"\0" + str(len(data)).encode() + b"\0" + data)
    return h.hexdigest()[:20]


def cache_dir(module: str, path: str | os.PathLike) -> Path:
    """The cache directory of the kernels of ``module``: ``cache_root() / source_hash(module, path)``.

    Parameters
    ----------
    module : str
        Dotted name of the module.
    path : path-like
        Its source file.

    Returns
    -------
    Path
    """
    return cache_root() / source_hash(module, path)


def _writable(path: Path) -> bool:
    try:
        path.mkdir(parents=True, exist_ok=True)
        tempfile.TemporaryFile(dir=path).close()
        return True
    except OSError:
        return False


def kernel(func: Callable | None = None, /, **options: Any) -> Any:
    """Compile a function with ``numba.njit(cache=True, **options)``, its cache keyed on our sources.

    Use as ``@kernel`` or ``@kernel(fastmath=False, ...)``.  The cache directory is
    :func:`cache_dir` of the function's module: an edit of that module or of any module of
    ours it imports, transitively (a callee kernel, a layout of :mod:`avis_mb.model.layout`),
    gives a new directory and so a fresh compilation.  If the directory cannot be written, the
    kernel compiles without a cache (with a warning) rather than fall back to numba's cache
    next to the source, which could be stale.

    Parameters
    ----------
    func : callable, optional
        The function (when used without parentheses).
    **options
        Options of :func:`numba.njit` (``fastmath``, ``error_model``, ...); not ``cache``.

    Returns
    -------
    numba dispatcher, or a decorator returning one
        Compiled lazily, at the first call, as with :func:`numba.njit`.
    """
    if "cache" in options:
        raise TypeError("kernel() always caches; do not pass cache")

    def decorate(f: Callable) -> Any:
        module = f.__module__
        path = Path(f.__code__.co_filename)
        mod = sys.modules.get(module)
        if mod is not None and getattr(mod, "__file__", None):
            path = Path(mod.__file__)
        directory = cache_dir(module, path)
        if not _writable(directory):
            warnings.warn(f"kernel cache {directory} is not writable; {module}.{f.__qualname__} compiles "
                          "without a cache", RuntimeWarning, stacklevel=3)
            return numba.njit(cache=False, **options)(f)
        config = numba.config
        with _LOCK:
            saved_dir = config.CACHE_DIR
            saved_locators = getattr(config, "CACHE_LOCATOR_CLASSES", None)
            config.CACHE_DIR = str(directory)
            if saved_locators is not None:
                config.CACHE_LOCATOR_CLASSES = ""  # numba's own locators: the user-provided one comes first
            try:
                dispatcher = numba.njit(cache=True, **options)(f)
            finally:
                config.CACHE_DIR = saved_dir
                if saved_locators is not None:
                    config.CACHE_LOCATOR_CLASSES = saved_locators
        return dispatcher

    return decorate if func is None else decorate(func)
