"""The generated C controller (avis export-controller) against the Python controller, sample for sample.

Each test writes the library of a scenario's controller, compiles it with the system C compiler
(``cc -O2 -std=c99 -ffp-contract=off -shared -fPIC``), loads it with ctypes and replays a logged
run's measurements (:class:`avis_mb.io.replay_io.ReplayIO`) through it and through a fresh Python
controller (:func:`avis_mb.app.scenarios.build_controller`).  The kernels keep the Python kernels'
operation order, so the commands agree to the bit (the issue asks 1e-12 relative); the quick tests
replay a 0.1 s log with bad samples planted, the slow ones 10 s of each scenario's own run.
"""

from __future__ import annotations

import shutil
import subprocess

import numpy as np
import pytest

from avis_mb.app.cli import main
from avis_mb.app.export_c import EXPORTED_SCENARIOS, CController, build_library, export_controller, generate
from avis_mb.app.scenarios import SimulationConfig, build_controller, simulate
from avis_mb.io.replay_io import ReplayIO
from avis_mb.model.errors import ConfigError

pytestmark = pytest.mark.skipif(shutil.which("cc") is None and shutil.which("gcc") is None,
                                reason="no C compiler")

BAD = {40: ("floor_acc", 2, np.nan), 41: ("base_acc", 0, np.inf), 600: ("stage_position", None, np.nan),
       601: ("floor_acc", 5, -np.inf)}
"""Samples whose measurement is made non-finite: the command must hold in both."""


@pytest.fixture(scope="module")
def short_log(tmp_path_factory):
    out = tmp_path_factory.mktemp("replay")
    simulate(SimulationConfig(scenario="fb+ff-nonlinear", duration=0.1), out, progress=False, loop="io")
    return out / "run.h5"


def _library(config: SimulationConfig, folder, text_edit=None) -> CController:
    folder.mkdir(parents=True, exist_ok=True)
    for name, text in generate(config).items():
        if text_edit is not None and name == "avis_controller.c":
            text = text_edit(text)
        (folder / name).write_text(text)
    return CController(build_library(folder, extra_flags=("-Wall", "-Wextra", "-pedantic", "-Werror")))


def _replay(log, config: SimulationConfig, lib: CController, bad: dict | None = None, n: int | None = None):
    """Step a fresh Python controller and the library on the log's measurements: (python, c) commands (N, 7)."""
    ctrl = build_controller(config)
    io = ReplayIO(log)
    io.activate()
    n = io.n if n is None else min(n, io.n)
    py, c = np.empty((n, 7)), np.empty((n, 7))
    r = np.zeros(4)
    for k in range(n):
        m = io.read()
        if bad and k in bad:
            name, i, value = bad[k]
            if i is None:
                setattr(m, name, value)
            else:
                getattr(m, name)[i] = value
        cmd = ctrl.step(m, r)
        py[k, :6], py[k, 6] = cmd.base_voltage, cmd.stage_current
        io.write(cmd)
        v, i_stage, ok = lib.step(m.floor_acc, m.base_acc, m.stage_position, m.time, k)
        c[k, :6], c[k, 6] = v, i_stage
        assert ok == (not ctrl.last_bad), f"sample {k}: C says {'good' if ok else 'bad'}"
    return py, c, ctrl


def _only_sin_and_cos(library) -> None:
    """The library calls nothing outside itself but sin and cos (gcc may merge a pair into glibc's sincos)."""
    nm = shutil.which("nm")
    if nm is None:
        return
    listing = subprocess.run([nm, "-D", "--undefined-only", str(library)], capture_output=True, text=True, check=True)
    called = {line.split()[-1].split("@")[0] for line in listing.stdout.splitlines() if line.split()[0] == "U"}
    assert called <= {"sin", "cos", "sincos"}, called


def _largest_relative(py: np.ndarray, c: np.ndarray) -> float:
    scale = np.maximum(np.abs(py), np.finfo(float).tiny)
    return float(np.max(np.abs(c - py) / scale))


@pytest.mark.parametrize("scenario", EXPORTED_SCENARIOS)
def test_the_c_controller_computes_the_python_controllers_commands(scenario, short_log, tmp_path):
    config = SimulationConfig(scenario=scenario)
    lib = _library(config, tmp_path / "lib")
    assert lib.scenario == scenario
    py, c, ctrl = _replay(short_log, config, lib, bad=BAD)
    assert np.all(np.isfinite(c)) and np.any(c != 0.0)
    np.testing.assert_allclose(c, py, rtol=1e-12, atol=0.0)
    assert np.array_equal(c, py), f"{scenario}: largest relative difference {_largest_relative(py, c):.3g}"
    for k in BAD:  # the bad samples held the previous command
        assert np.array_equal(c[k], c[k - 1])
    assert lib.bad_samples == ctrl.bad_samples == len(BAD)
    _only_sin_and_cos(tmp_path / "lib" / "libavis_controller.so")
    theta, W = lib.parameters()  # the extended form's W_psi of the last re-linearisation included
    view = ctrl.block_view()
    assert np.array_equal(theta, view["theta"]) and np.array_equal(W, view["W"])
    lib.reset()  # starts over: the first samples again
    assert np.array_equal(_replay(short_log, config, lib, bad=BAD, n=100)[1], c[:100])


def test_a_planted_change_in_the_generated_numbers_is_detected(short_log, tmp_path):
    config = SimulationConfig(scenario="fb+ff-linear")
    tables = generate(config)["avis_controller.c"]
    start = tables.index("AVIS_W0[")
    number = tables[tables.index("{", start) + 1:].split(",")[0].strip()
    planted = repr(float(number) * (1.0 + 1e-9))

    def plant(text: str) -> str:  # one gain of W, by one part in 1e9
        head, tail = text[:start], text[start:]
        return head + tail.replace(number, planted, 1)

    lib = _library(config, tmp_path / "planted", text_edit=plant)
    py, c, _ = _replay(short_log, config, lib, n=400)
    assert not np.array_equal(c, py)
    assert _largest_relative(py, c) > 1e-12
    assert generate(config)["avis_controller.c"] == tables  # the generator itself is deterministic


def test_the_generated_numbers_follow_the_configuration():
    linear = generate(SimulationConfig(scenario="fb+ff-linear"))
    lagged = generate(SimulationConfig(scenario="fb+ff-linear", floor_prediction=False))
    assert "#define AVIS_LEAD 0.0 " in lagged["avis_controller.c"]
    digest = [f["avis_controller.h"].split('AVIS_CONFIG_DIGEST "')[1][:64] for f in (linear, lagged)]
    assert digest[0] != digest[1]
    stroke = generate(SimulationConfig(scenario="fb+ff-linear", stroke=1e-3))
    assert stroke["avis_controller.c"] != linear["avis_controller.c"]


def test_the_command_writes_a_library_and_refuses_misuse(tmp_path, capsys):
    cfg = tmp_path / "run.toml"
    cfg.write_text('[run]\nscenario = "fb"\n')
    out = tmp_path / "lib"
    assert main(["export-controller", "--config", str(cfg), "--out", str(out)]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["Makefile", "README.txt", "avis_controller.c", "avis_controller.h",
                                                   "avis_rt.c"]
    assert "avis_step" in (out / "README.txt").read_text()
    capsys.readouterr()
    assert main(["export-controller", "--config", str(cfg), "--out", str(out)]) == 2
    assert "is not empty" in capsys.readouterr().err
    bad = tmp_path / "adaptive.toml"
    bad.write_text('[run]\nscenario = "adaptive"\n')
    assert main(["export-controller", "--config", str(bad), "--out", str(tmp_path / "a")]) == 2
    err = capsys.readouterr().err
    assert str(bad) in err and "[run] scenario = 'adaptive'" in err
    typo = tmp_path / "typo.toml"
    typo.write_text('[run]\nscenari = "fb"\n')
    assert main(["export-controller", "--config", str(typo), "--out", str(tmp_path / "b")]) == 2
    assert "scenari" in capsys.readouterr().err
    experiment = tmp_path / "experiment.toml"
    experiment.write_text('[run]\nscenario = "fb"\nplant = "experiment"\n')
    with pytest.raises(ConfigError, match="plant = 'experiment'"):
        export_controller(experiment, tmp_path / "c")
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists() and not (tmp_path / "c").exists()


@pytest.mark.slow
@pytest.mark.parametrize("scenario", EXPORTED_SCENARIOS)
def test_ten_seconds_of_each_scenario_replay_to_the_bit(scenario, tmp_path):
    config = SimulationConfig(scenario=scenario, duration=10.0)
    simulate(config, tmp_path / "run", progress=False)
    lib = _library(config, tmp_path / "lib")
    py, c, _ = _replay(tmp_path / "run" / "run.h5", config, lib)
    assert len(c) == 90000
    np.testing.assert_allclose(c, py, rtol=1e-12, atol=0.0)
    assert np.array_equal(c, py), f"{scenario}: largest relative difference {_largest_relative(py, c):.3g}"
    logged = ReplayIO(tmp_path / "run" / "run.h5").log  # and the run's own commands
    np.testing.assert_array_equal(c[:, :6], logged["u_base"])
