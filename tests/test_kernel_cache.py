"""The compiled kernels' on-disk cache does not go stale when a module a kernel depends on changes.

numba's own ``cache=True`` checks only the file a kernel is defined in, so a cached caller keeps an
edited callee of another module, or an offset it read from another module, as it was compiled.
Here the packages are copied to a temporary folder, a caller runs in a subprocess on the copy
(twice: the cache is written, then read), a callee or a layout is edited in the copy, and the caller
runs again: its result must follow the edit.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("avis_mb", "controllers", "identification")

CALLER_FF = r'''
import json
import numpy as np
from avis_mb.model.kernel import P_SIZE, mass_bias_into
from avis_mb.model.layout import PARAMETERS
from controllers._ff_kernel import CW_SIZE, EPS, subtree_tau_rate

# a caller in another module than its callee: the feedforward's subtree inverse dynamics on mass_bias_into
P = np.zeros(P_SIZE)
P[PARAMETERS["masses"].slice] = [300.0, 20.0, 10.0]
P[PARAMETERS["inertias"].slice] = np.stack([np.diag([30.0, 40.0, 50.0]), np.diag([1.0, 2.0, 3.0]),
                                            np.diag([0.5, 0.6, 0.7])]).ravel()
P[PARAMETERS["offsets"].slice] = [0.12, 0.05, 9.81]
q_b = np.array([1e-4, -2e-4, 3e-4, 1e-3, -2e-3, 3e-3])
v_b = np.array([1e-3, 2e-3, -1e-3, 2e-2, 1e-2, -3e-2])
a_b = np.array([0.1, -0.2, 0.3, 0.4, -0.5, 0.6])
r = (0.01, 0.2, 3.0, 40.0)
tau, rate, cw = np.zeros(6), np.zeros(6), np.zeros(CW_SIZE, dtype=complex)
subtree_tau_rate(P, q_b, v_b, a_b, *r, tau, rate, cw)
# the same through mass_bias_into called directly, with the same complex coordinates
q, v = np.zeros(8, dtype=complex), np.zeros(8, dtype=complex)
q[:6], v[:6] = q_b + 1j * EPS * v_b, v_b + 1j * EPS * a_b
q[6], v[6] = r[0] + 1j * EPS * r[1], r[1] + 1j * EPS * r[2]
M, h, w = np.zeros((8, 8), dtype=complex), np.zeros(8, dtype=complex), np.zeros(64, dtype=complex)
mass_bias_into(q, v, P[PARAMETERS["masses"].slice], P[PARAMETERS["inertias"].slice].reshape(3, 3, 3),
               P[PARAMETERS["offsets"].slice], M, h, w, 6)
a6 = r[2] + 1j * EPS * r[3]
direct = [(h[i] + M[6, i] * a6).real for i in range(6)]

stats = [sum(subtree_tau_rate.stats.cache_hits.values()), sum(subtree_tau_rate.stats.cache_misses.values())]
print(json.dumps({"tau": tau.tolist(), "direct": direct, "stats": stats}))
'''

CALLER_ROW = r'''
import json
import numpy as np
from avis_mb.io.loop import fill_row
from avis_mb.io.runlog import COLUMNS, ROW_WIDTH

# a kernel whose offsets are module globals read from the layout module: one log row
row = np.full(ROW_WIDTH, np.nan)
fill_row(row, 1.5, np.arange(6) + 1.0, np.arange(6) + 11.0, 21.0, np.array([31.0, 32.0, 33.0, 34.0]),
         np.arange(6) + 41.0, 51.0, False, np.array([61.0, 62.0, 63.0]), np.arange(6) + 71.0, np.arange(19) + 81.0)
columns = {name: [None if np.isnan(x) else x for x in np.atleast_1d(row[sl]).tolist()]  # NaN: None in json
           for name, sl in COLUMNS.items()}

stats = [sum(fill_row.stats.cache_hits.values()), sum(fill_row.stats.cache_misses.values())]
print(json.dumps({"columns": columns, "stats": stats}))
'''

EXPECTED_ROW = {"t": [1.5], "a_i_meas": list(np.arange(6) + 1.0), "a_f_meas": list(np.arange(6) + 11.0),
                "x_m_meas": [21.0], "r": [31.0, 32.0, 33.0, 34.0], "u_base": list(np.arange(6) + 41.0),
                "u_stage": [51.0], "bad_sample": [0.0], "stage_theta": [61.0, 62.0, 63.0],
                "e_filt_base": list(np.arange(6) + 71.0), "a_i_true": list(np.arange(6) + 81.0),
                "a_f_true": list(np.arange(6) + 87.0), "q_i_true": list(np.arange(6) + 93.0), "x_m_true": [99.0],
                "stage_error": [31.0 - 99.0]}


def _edit(path: Path, old: str, new: str) -> None:
    text = path.read_text()
    assert text.count(old) == 1, f"{path.name}: the text to edit is not there once: {old!r}"
    path.write_text(text.replace(old, new))


@pytest.fixture
def tree(tmp_path: Path) -> tuple[Path, dict[str, str]]:
    """A copy of the packages and the environment that runs a script on it with its own kernel cache."""
    src = tmp_path / "src"
    for name in PACKAGES:
        shutil.copytree(ROOT / name, src / name, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    env = {k: v for k, v in os.environ.items() if not k.startswith(("NUMBA_", "AVIS_"))}
    env.update(PYTHONPATH=str(src), AVIS_CACHE_DIR=str(tmp_path / "cache"), PYTHONDONTWRITEBYTECODE="1")
    return src, env


def _run(tree: tuple[Path, dict[str, str]], caller: str) -> dict:
    src, env = tree
    done = subprocess.run([sys.executable, "-c", caller], env=env, cwd=src.parent, capture_output=True, text=True,
                          timeout=600)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout.strip().splitlines()[-1])


@pytest.mark.slow
def test_an_edited_callee_reaches_its_cached_caller(tree):
    """mass_bias_into (avis_mb.model.kernel) edited under the feedforward kernel that calls it (controllers)."""
    src, _ = tree
    first = _run(tree, CALLER_FF)
    assert first["stats"][1] >= 1  # compiled
    np.testing.assert_array_equal(first["tau"], first["direct"])
    second = _run(tree, CALLER_FF)
    assert second["stats"] == [1, 0]  # loaded from the cache
    assert second["tau"] == first["tau"]

    # the base's gravity term doubled
    _edit(src / "avis_mb/model/kernel.py", "    h[2] += masses[0] * g\n", "    h[2] += 2.0 * masses[0] * g\n")
    edited = _run(tree, CALLER_FF)
    change = np.subtract(edited["tau"], first["tau"])
    np.testing.assert_allclose(change, [0.0, 0.0, 300.0 * 9.81, 0.0, 0.0, 0.0], atol=1e-9)
    np.testing.assert_array_equal(edited["tau"], edited["direct"])  # as the edited callee computes directly
    assert edited["stats"][1] >= 1  # compiled again
    assert _run(tree, CALLER_FF) == {**edited, "stats": [1, 0]}  # and cached again


@pytest.mark.slow
def test_an_edited_layout_reaches_the_kernels_that_read_it(tree):
    """A channel inserted into the log row's layout (avis_mb.model.layout) under fill_row (avis_mb.io.loop)."""
    src, _ = tree
    first = _run(tree, CALLER_ROW)
    assert first["columns"] == EXPECTED_ROW
    assert _run(tree, CALLER_ROW) == {**first, "stats": [1, 0]}  # loaded from the cache

    # every column of the row moves by two
    _edit(src / "avis_mb/model/layout.py", '    ("t", (), "s", "time of the sample"),\n',
          '    ("spare", (2,), "1", "a spare channel"),\n    ("t", (), "s", "time of the sample"),\n')
    moved = _run(tree, CALLER_ROW)
    assert moved["columns"] == {"spare": [None, None], **EXPECTED_ROW}  # the spare channel stays NaN (None)
    assert moved["stats"][1] >= 1


CALLER_LINEAR = r'''
import json
import numpy as np
import controllers._ff_kernel as ffk
from avis_mb.app.scenarios import SimulationConfig, build_controller
from avis_mb.io.interface import Measurement

meas = Measurement(floor_acc=np.full(6, 1e-3), base_acc=np.full(6, -1e-3), stage_position=1e-6, sample=9, time=0.001)
out = {}
for name in ("passive", "fb", "fb+ff-linear"):
    ctrl = build_controller(SimulationConfig(scenario=name))
    ctrl.step(meas, np.array(ctrl.reference.at(meas.time)))
    out[name] = {k: len(getattr(ffk, k).signatures) for k in ("nonlinear_voltage", "subtree_tau_rate", "_evaluate")}
print(json.dumps(out))
'''


@pytest.mark.slow
def test_the_linear_scenarios_do_not_compile_the_nonlinear_feedforward(tmp_path):
    """The controller of passive, fb and fb+ff-linear runs without compiling the nonlinear feedforward kernels.

    On an empty cache: a cached caller loads without compiling its callees, so only a cold run shows it.
    """
    env = {k: v for k, v in os.environ.items() if not k.startswith(("NUMBA_", "AVIS_"))}
    env["AVIS_CACHE_DIR"] = str(tmp_path / "cache")
    done = subprocess.run([sys.executable, "-c", CALLER_LINEAR], env=env, cwd=ROOT, capture_output=True, text=True,
                          timeout=600)
    assert done.returncode == 0, done.stderr
    compiled = json.loads(done.stdout.strip().splitlines()[-1])
    assert compiled == {name: {"nonlinear_voltage": 0, "subtree_tau_rate": 0, "_evaluate": 0}
                        for name in ("passive", "fb", "fb+ff-linear")}


def test_the_cache_root_follows_the_environment(monkeypatch, tmp_path):
    """$AVIS_CACHE_DIR, else $NUMBA_CACHE_DIR/avis, else the user cache; numba's own setting untouched."""
    import numba

    from avis_mb.model import jit

    before = numba.config.CACHE_DIR
    monkeypatch.setenv("AVIS_CACHE_DIR", str(tmp_path / "a"))
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "n"))
    assert jit.cache_root() == tmp_path / "a"
    monkeypatch.delenv("AVIS_CACHE_DIR")
    assert jit.cache_root() == tmp_path / "n" / "avis"
    monkeypatch.delenv("NUMBA_CACHE_DIR")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "x"))
    assert jit.cache_root() == tmp_path / "x" / "avis" / "numba"

    def twice(x):
        return 2.0 * x

    monkeypatch.setenv("AVIS_CACHE_DIR", str(tmp_path / "a"))
    compiled = jit.kernel(twice)
    assert compiled(1.5) == 3.0
    assert numba.config.CACHE_DIR == before
    assert Path(compiled.stats.cache_path).is_relative_to(tmp_path / "a")
