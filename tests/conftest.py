"""Shared fixtures: the default model and its parameter set."""

import sys

# Keep the compiled test modules (pytest's assertion rewriting, 4-5 s per worker) and the package's
# bytecode between runs even where the environment sets PYTHONDONTWRITEBYTECODE: the caches sit in the
# git-ignored __pycache__ folders and are rebuilt whenever a source changes.
sys.dont_write_bytecode = False

import numpy as np  # noqa: E402
import pytest

from avis_mb import AvisModel, nominal_parameters


@pytest.fixture(scope="session")
def params():
    return nominal_parameters()


@pytest.fixture(scope="session")
def model():
    return AvisModel.default()


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


@pytest.fixture
def run_script(capsys, monkeypatch):
    """Run one of the scripts in this process (as ``python scripts/x.py args``): returncode, stdout, stderr.

    In-process saves the interpreter start and the imports a subprocess would pay; the
    scripts' command-line entry points are still what runs.
    """
    import runpy
    import sys
    from pathlib import Path
    from types import SimpleNamespace

    root = Path(__file__).resolve().parent.parent

    def run(script: str, *args) -> SimpleNamespace:
        monkeypatch.setattr(sys, "argv", [script, *map(str, args)])
        monkeypatch.chdir(root)
        code = 0
        try:
            runpy.run_path(str(root / script), run_name="__main__")
        except SystemExit as exc:
            code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
        out = capsys.readouterr()
        return SimpleNamespace(returncode=code, stdout=out.out, stderr=out.err)

    return run
