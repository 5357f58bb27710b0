"""Parameter files: loading, variants, and clear errors for bad input."""

import numpy as np
import pytest

from avis_mb import ParameterError, load_parameters, nominal_parameters
from avis_mb.model.parameters import NOMINAL_PATH


def test_nominal_has_thesis_stage_values(params):
    assert params.stage.body.mass == 0.1689
    assert params.stage.damping == 3.6671
    assert params.stage.stiffness == 614.4
    assert params.floor.height == params.base.height  # h_f = h_i (fig. 3.2b)


def test_base_first_mode_near_35_hz(model):
    f = model.natural_frequencies()
    stage_mode = np.sqrt(614.4 / 0.1689) / (2 * np.pi)
    base_modes = f[np.abs(f - stage_mode) > 0.5]
    assert 33.0 < base_modes.min() < 37.0


def test_variant_file_extends_nominal(tmp_path):
    variant = tmp_path / "heavy_stage.toml"
    variant.write_text('extends = "nominal"\n[stage]\nmass = 0.2\n')
    p = load_parameters(variant)
    assert p.stage.body.mass == 0.2
    assert p.base.mass == nominal_parameters().base.mass


def test_variant_extends_relative_path(tmp_path):
    (tmp_path / "a.toml").write_text(NOMINAL_PATH.read_text())
    (tmp_path / "b.toml").write_text('extends = "a.toml"\ngravity = 9.0\n')
    assert load_parameters(tmp_path / "b.toml").gravity == 9.0


def test_with_values_changes_only_named_keys(params):
    p = params.with_values({"vcm.resistance": 4.8, "suspension.stiffness": [1e6] * 6})
    assert p.vcm.resistance == 4.8
    assert np.all(p.suspension.stiffness == 1e6)
    assert p.vcm.inductance == params.vcm.inductance
    assert params.vcm.resistance == 4.0  # the original is untouched


def _write(tmp_path, text):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    return path


@pytest.mark.parametrize("text, key", [
    ('extends = "nominal"\n[stage]\nmas = 0.2\n', "stage.mas"),
    ('extends = "nominal"\nfoo = 1\n', "foo"),
    ('extends = "nominal"\n[stage]\nmass = -0.1\n', "stage.mass"),
    ('extends = "nominal"\n[base]\nmass = nan\n', "base.mass"),
    ('extends = "nominal"\n[base]\nmass = "heavy"\n', "base.mass"),
    ('extends = "nominal"\n[suspension]\nstiffness = [1.0, 2.0]\n', "suspension.stiffness"),
    ('extends = "nominal"\n[suspension]\ndamping = [1, 1, 1, -1, 1, 1]\n', "suspension.damping[3]"),
    ('extends = "nominal"\n[base]\ninertia = [1.0, -1.0, 1.0]\n', "base.inertia"),
    ('extends = "nominal"\n[base]\ninertia_products = [2.0, 0.0, 0.0]\n', "base.inertia"),
    ('extends = "nominal"\n[base]\ninertia = [0.1, 0.1, 1.0]\n', "base.inertia"),
])
def test_bad_values_name_file_and_key(tmp_path, text, key):
    path = _write(tmp_path, text)
    with pytest.raises(ParameterError) as exc:
        load_parameters(path)
    assert str(path) in str(exc.value)
    assert f"'{key}" in str(exc.value)


def test_missing_key_is_named(tmp_path):
    text = "\n".join(line for line in NOMINAL_PATH.read_text().splitlines() if not line.startswith("inductance"))
    path = _write(tmp_path, text)
    with pytest.raises(ParameterError, match=r"bad\.toml: missing parameter key 'vcm\.inductance'"):
        load_parameters(path)


def test_malformed_toml_names_file(tmp_path):
    path = _write(tmp_path, "[stage\nmass = 1\n")
    with pytest.raises(ParameterError, match=r"bad\.toml: not valid TOML"):
        load_parameters(path)


def test_missing_file_is_named(tmp_path):
    with pytest.raises(ParameterError, match="nothere.toml: cannot read"):
        load_parameters(tmp_path / "nothere.toml")


def test_unknown_dotted_change_is_named(params):
    with pytest.raises(ParameterError, match="unknown parameter key 'stage.massx'"):
        params.with_values({"stage.massx": 1.0})
