"""docs/parameters.md: generated from the shipped parameter files, up to date, every key listed once."""

from __future__ import annotations

import re

from avis_mb.app.scenarios import EXPERIMENT_PATH
from avis_mb.model.parameters import NOMINAL_PATH, load_parameters


def _keys(tree, prefix=""):
    for k, v in tree.items():
        if isinstance(v, dict):
            yield from _keys(v, f"{prefix}{k}.")
        else:
            yield f"{prefix}{k}"


def test_the_parameter_reference_is_up_to_date_and_lists_every_key(run_script):
    """`scripts/parameter_reference.py --check` passes on the committed file (regenerate it after editing a
    parameter file), and its tables hold each key of both shipped sets, with its value."""
    res = run_script("scripts/parameter_reference.py", "--check")
    assert res.returncode == 0, res.stderr
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "docs" / "parameters.md").read_text()
    listed = re.findall(r"^\| `([^`]+)` \| `([^`]+)` \|", text, flags=re.M)
    keys = [k for k, _ in listed]
    nominal = set(_keys(load_parameters(NOMINAL_PATH).to_dict()))
    experiment = set(_keys(load_parameters(EXPERIMENT_PATH).to_dict()))
    assert nominal <= set(keys) and experiment <= set(keys), (nominal | experiment) - set(keys)
    values = dict(listed)
    assert values["stage.mass"] == "0.1689"
