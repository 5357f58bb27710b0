"""A run from one configuration file: stored in the log, rerun bit for bit, options over the file, bad files refused."""

from __future__ import annotations

import numpy as np
import pytest

from avis_mb.app import cli
from avis_mb.app.run_config import read_run_config, show
from avis_mb.io.runlog import CHANNELS, read_log
from controllers.tuning import tuning_table


def _same_log(a, b) -> bool:
    return all(np.array_equal(a[c], b[c], equal_nan=True) for c in CHANNELS)


def test_a_run_reruns_bit_for_bit_from_the_configuration_its_log_stores(tmp_path, capsys):
    """adaptive, seed 5, a tuning, a plant change and a controller change: avis config show --log gives a file
    from which avis simulate --config repeats every sample; the file holds the parameter values, so editing
    the change away on the command line is what makes a different run."""
    args = ["--scenario", "adaptive", "--duration", "0.3", "--adapt-start", "0.15", "--seed", "5", "--tuning", "skyhook.zeta=0.5",
            "--plant-param", "stage.mass=0.18", "--controller-param", "vcm.resistance=4.2", "--quiet", "--no-figures"]
    assert cli.main(["simulate", *args, "--out", str(tmp_path / "a")]) == 0
    capsys.readouterr()
    assert cli.main(["config", "show", "--log", str(tmp_path / "a" / "run.h5")]) == 0
    (tmp_path / "run.toml").write_text(capsys.readouterr().out)
    assert cli.main(["simulate", "--config", str(tmp_path / "run.toml"), "--out", str(tmp_path / "b"), "--quiet",
                     "--no-figures"]) == 0
    assert not (tmp_path / "a" / "identifiability.png").exists()  # --no-figures
    a, b = read_log(tmp_path / "a" / "run.h5"), read_log(tmp_path / "b" / "run.h5")
    assert _same_log(a, b)
    assert b["attrs"]["parameters"]["stage"]["mass"] == 0.18 and b["attrs"]["controller_parameters"]["vcm"]["resistance"] == 4.2
    assert b["attrs"]["controller_parameters"]["stage"]["mass"] != 0.18  # the plant's change stays the plant's
    spec = read_run_config(tmp_path / "run.toml")
    assert spec.config.tuning["skyhook.zeta"] == 0.5 and spec.config.scenario == "adaptive"
    # an option given on the command line wins over the file
    assert cli.main(["simulate", "--config", str(tmp_path / "run.toml"), "--tuning", "skyhook.zeta=0.7",
                     "--duration", "0.25", "--out", str(tmp_path / "c"), "--quiet", "--no-figures"]) == 0
    c = read_log(tmp_path / "c" / "run.h5")
    assert len(c["t"]) == 2250 and not np.array_equal(c["u_base"], a["u_base"][:2250])


def test_controller_params_give_the_controller_alone_its_file(tmp_path):
    """--controller-params FILE (e.g. the identification's identified.toml): the plant stays the truth."""
    (tmp_path / "identified.toml").write_text('extends = "nominal"\n[stage]\nmass = 0.17\n')
    cfg = tmp_path / "run.toml"
    cfg.write_text('[run]\nduration = 0.2\nscenario = "fb"\n[controller]\nparams = "identified.toml"\n')
    assert cli.main(["simulate", "--config", str(cfg), "--out", str(tmp_path / "r"), "--quiet"]) == 0
    attrs = read_log(tmp_path / "r" / "run.h5")["attrs"]
    assert attrs["controller_parameters"]["stage"]["mass"] == 0.17
    assert attrs["parameters"]["stage"]["mass"] == 0.1689  # nominal.toml's
    assert attrs["config"]["scenario"] == "fb" and len(read_log(tmp_path / "r" / "run.h5")["t"]) == 1800


@pytest.mark.parametrize("text, message", [
    ("[run]\ndurration = 2\n", "unknown key 'durration' in [run]"),
    ("[runs]\nduration = 2\n", "unknown section [runs]"),
    ("[tuning.skyhook]\nzeta = 'high'\n", "tuning 'skyhook.zeta' must be a finite float"),
    ("[tuning.skyhok]\nzeta = 0.5\n", "unknown tuning block 'skyhok'"),
    ("[run]\nduration = \n", "not valid TOML"),
    ("[run]\nduration = -1.0\n", "duration must be a finite number > 0 s"),
    ("[plant]\nset = {\"stage.mas\" = 0.2}\n", "unknown parameter key 'stage.mas'"),
    ("[controller]\nparams = \"missing.toml\"\n", "missing.toml: cannot read parameter file"),
])
def test_a_bad_configuration_is_one_line_naming_the_file_and_key(tmp_path, capsys, text, message):
    (tmp_path / "bad.toml").write_text(text)
    assert cli.main(["simulate", "--config", str(tmp_path / "bad.toml"), "--out", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and message in err and not (tmp_path / "r").exists(), err
    if "TOML" in message or "unknown" in message and "parameter" not in message:
        assert "bad.toml" in err


def test_config_show_lists_every_key_and_every_tuning_with_unit_and_source(capsys):
    """The resolved configuration: each tuning of controllers.tuning once, with its unit and source; the
    text reads back to the same configuration."""
    assert cli.main(["config", "show", "--scenario", "adaptive", "--tuning", "law.lms_eps=1e-10"]) == 0
    text = capsys.readouterr().out
    for name, value, unit, source in tuning_table():
        block, _, attr = name.partition(".")
        line = next(x for x in text.splitlines() if x.lstrip("# ").startswith(f"{attr} = ")
                    and f"; {source}" in x)
        assert f"# {unit}; " in line, line
    assert "(changed)" in next(x for x in text.splitlines() if x.startswith("lms_eps = "))
    from avis_mb.app.run_config import read_text

    spec = read_text(text)
    assert spec.config.scenario == "adaptive" and spec.config.tuning["law.lms_eps"] == 1e-10
    assert show(spec) == text
