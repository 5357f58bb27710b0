"""End to end: the README's main job (`avis check`) and its error handling."""

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _run(*args):
    return subprocess.run([sys.executable, "-m", "avis_mb.app.cli", *args], capture_output=True, text=True,
                          cwd=ROOT, timeout=300)


def test_check_prints_table_and_derived_feedforward():
    res = _run("check", "--n", "4")
    assert res.returncode == 0, res.stderr
    assert "12 of 12 cross-checks within tolerance." in res.stdout
    assert "FAIL" not in res.stdout
    assert "T_i,y = " in res.stdout and "[thesis: sign flipped]" in res.stdout
    assert "Natural frequencies" in res.stdout


def test_check_on_a_variant_writes_its_own_urdf():
    res = _run("check", "--n", "2", "--param", "stage.mass=0.25")
    assert res.returncode == 0, res.stderr
    assert "<urdf from parameters>" in res.stdout


def test_bad_parameter_gives_one_clear_error(tmp_path):
    res = _run("check", "--param", "stage.mas=0.25")
    assert res.returncode == 2
    assert "unknown parameter key 'stage.mas'" in res.stderr
    assert "Traceback" not in res.stderr


def test_urdf_command_writes_the_shipped_file(tmp_path):
    out = tmp_path / "avis.urdf"
    res = _run("urdf", "--out", str(out))
    assert res.returncode == 0, res.stderr
    assert out.read_text() == (ROOT / "urdf" / "avis.urdf").read_text()


def test_script_wrapper_runs():
    res = subprocess.run([sys.executable, "scripts/check_dynamics.py", "--n", "2"], capture_output=True,
                         text=True, cwd=ROOT, timeout=300)
    assert res.returncode == 0, res.stderr
    assert "cross-checks within tolerance" in res.stdout
