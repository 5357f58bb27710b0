"""Identification experiments on the simulated plant, and the identified parameter file.

The simulated plant runs open loop (controllers off, floor still or moving,
sensor noise on) with multisines played on the actuators through the same
loop runner and log format as every other run, so the estimation reads logs
and works the same on files recorded on hardware.
"""

from __future__ import annotations

import contextlib
import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from avis_mb.model.coordinates import AXES, DYNAMIC
from avis_mb.model.delays import IoDelays
from avis_mb.io.loop import run_loop
from avis_mb.model.multibody import AvisModel
from avis_mb.model.parameters import AvisParameters
from avis_mb.sim.plant import Plant
from avis_mb.io.runlog import RunLog, StorageError, git_revision, read_log
from avis_mb.io.sim_io import SimulatedIO

from .excitation import ExcitationController, Multisine, multisine
from .fit import BaseFit, StageFit, fit_base, fit_stage
from .frf import FRF, IdentificationError, periodic, signals_from_log

__all__ = ["run_excitation", "identify_stage", "identify_base", "true_base_p2", "write_identified", "p2_base_toml", "load_p2_base",
           "Identified", "check_amplitude", "make_plant", "PLANTS", "poor_fits", "MAX_RESIDUAL"]

MAX_RESIDUAL = 0.1
"""A fit is poor when its relative residual exceeds this: the stage fit's, or any diagonal entry of the
base fit's (RMS of |model - measured| / |measured| over the fitted band, coherence-weighted)."""

PLANTS = ("ideal", "experiment")
"""The simulated plants identification runs on: the controller's own model, or the experiment-like one."""

Array = NDArray[np.float64]


class _Still:
    def __init__(self) -> None:
        self.r = np.zeros(4)

    def step(self) -> Array:
        return self.r


def make_plant(params: AvisParameters, plant: str = "ideal"):
    """The simulated plant of ``params`` at its static equilibrium, ready for :class:`SimulatedIO`.

    Parameters
    ----------
    params : AvisParameters
        Parameter set of the simulated plant (for "experiment" with ``[legs]``,
        ``[mounting_errors]`` and ``[accelerometers]``, e.g. ``experiment.toml``).
    plant : {"ideal", "experiment"}, optional
        :class:`avis_mb.sim.plant.Plant` (base readings and voltages in the base's axes) or
        :class:`avis_mb.sim.experiment.ExperimentPlant` (readings and voltages per leg).

    Returns
    -------
    Plant or ExperimentPlant
        The plant, at rest at its static equilibrium.

    Raises
    ------
    IdentificationError
        If ``plant`` is not one of :data:`PLANTS`.
    """
    if plant == "ideal":
        sim = Plant(AvisModel(params), params.io.fs_hz)
    elif plant == "experiment":
        from avis_mb.sim.experiment import ExperimentPlant

        sim = ExperimentPlant(params, params.io.fs_hz)
    else:
        raise IdentificationError(f"--plant must be one of {', '.join(PLANTS)}, got '{plant}'")
    sim.static_equilibrium()
    return sim


def check_amplitude(value: float, limit: float, option: str, key: str, source: str) -> None:
    """Refuse an excitation whose peak exceeds the amplifier's limit (nothing is clipped silently).

    Parameters
    ----------
    value : float
        Peak of the excitation [V or A].
    limit : float
        The amplifier's limit from the parameter set [V or A].
    option : str
        The option or argument that set ``value`` (named in the error), e.g. ``"--base-amplitude"``.
    key : str
        The parameter key of the limit, e.g. ``"vcm.voltage_limit"``.
    source : str
        The parameter file (named in the error).

    Raises
    ------
    IdentificationError
        If ``value`` is not finite and > 0, or exceeds ``limit``.
    """
    if not (np.isfinite(value) and value > 0):
        raise IdentificationError(f"{option} must be a finite peak > 0, got {value}")
    if value > limit:
        raise IdentificationError(f"{option} = {value:g} exceeds the amplifier's limit {key} = {limit:g} of {source}: "
                                  f"the plant would clip the excitation; give a peak <= {limit:g}")


def run_excitation(params: AvisParameters, out: Path, base: Array | None = None, stage: Array | None = None,
                   seed: int = 0, noise: bool = True, plant: str = "ideal") -> Path:
    """Play the signals on the simulated plant (open loop, floor still); returns the log's path.

    The plant of ``params`` starts at its static equilibrium, runs at ``params.io.fs_hz`` with the
    stage reference zero for as many samples as the signals have, and logs every sample
    (:class:`avis_mb.io.runlog.RunLog`, scenario "identification").  On the experiment plant
    ``base`` holds the leg voltages and the log's ``a_i_meas`` / ``a_f_meas`` the six base /
    floor readings along the legs.

    Parameters
    ----------
    params : AvisParameters
        Parameter set of the simulated plant.
    out : Path
        Run log to write (overwritten).
    base : ndarray, shape (N, 6), optional
        Base VCM voltages per sample [V]; zero if omitted.
    stage : ndarray, shape (N,), optional
        Stage current per sample [A]; zero if omitted.  At least one of ``base`` and ``stage`` is
        needed; N is taken from ``base`` if given.
    seed : int, optional
        Seed of the simulated sensor noise.
    noise : bool, optional
        Sensor noise and encoder quantisation on.
    plant : {"ideal", "experiment"}, optional
        Which simulated plant (:func:`make_plant`).

    Returns
    -------
    Path
        ``out``.

    Raises
    ------
    IdentificationError
        If a signal's peak exceeds the amplifier's limit (``vcm.voltage_limit``,
        ``stage.current_limit``): the plant would clip it.
    avis_mb.io.runlog.StorageError
        The log cannot be written (a read-only folder, a full disk); the message names it and the cause.
    KeyboardInterrupt
        Ctrl-C (or SIGTERM under :class:`avis_mb.app.cli.StopSignals`) stopped the excitation: the
        log keeps the samples played, marked ``complete = False`` and ``interrupted``, and nothing
        is estimated from it.
    """
    n = len(base) if base is not None else len(stage)
    if base is not None and np.size(base):
        check_amplitude(float(np.max(np.abs(base))), params.vcm.voltage_limit, "base excitation peak",
                        "vcm.voltage_limit", str(params.source))
    if stage is not None and np.size(stage):
        check_amplitude(float(np.max(np.abs(stage))), params.stage.current_limit, "stage excitation peak",
                        "stage.current_limit", str(params.source))
    sim = make_plant(params, plant)
    io = SimulatedIO(sim, None, seed=seed, noise=noise)
    path = Path(out)
    meta = {"scenario": "identification", "seed": seed, "fs_hz": params.io.fs_hz, "parameters": params.to_dict(),
            "git_revision": git_revision(), "plant": plant}
    result = run_loop(io, ExcitationController(base, stage), _Still(), n, RunLog(path, meta))
    if result.interrupted:  # the log says so (complete = False); no FRF or fit from a cut-short excitation
        raise KeyboardInterrupt
    return path


def _ms(params: AvisParameters, f_lo: float, f_hi: float, amplitude: float, seed: int) -> Multisine:
    fs = params.io.fs_hz
    return multisine(f_lo, f_hi, amplitude, fs, period=int(fs), seed=seed)


def identify_stage(params: AvisParameters, out_dir: Path, amplitude: float = 0.05, periods: int = 5,
                   seed: int = 0, noise: bool = True, plant: str = "ideal",
                   period_s: float = 1.0) -> tuple[StageFit, FRF]:
    """Multisine on the stage current (1-1000 Hz, 1 Hz lines), exact-bin FRF to the encoder, fit (3.20).

    Parameters
    ----------
    params : AvisParameters
        Parameter set of the simulated plant.
    out_dir : Path
        Folder of the run log ``stage_excitation.h5``.
    amplitude : float, optional
        Peak stage current of the multisine [A].
    periods : int, optional
        Periods of 1 s played; the first is left out of the FRF as transient.
    seed : int, optional
        Seed of the multisine phases and of the sensor noise.
    noise : bool, optional
        Sensor noise and encoder quantisation on.
    plant : {"ideal", "experiment"}, optional
        Which simulated plant (:func:`make_plant`).  The encoder sees the stage's motion
        relative to the base; with the base floating on its suspension above the suspension
        modes, the fitted m_eq is that of the relative motion (the reduced mass, about
        m_m M / (m_m + M) over k_f,m), not the stage's own mass.
    period_s : float, optional
        Period of the multisine [s] (its line spacing is 1 / period_s); default 1 s.

    Returns
    -------
    fit : StageFit
        The fit of :func:`~identification.fit.fit_stage`.
    frf : FRF
        The measured FRF from ``u_stage`` [A] to ``x_m_meas`` [m] at the excited lines.

    Raises
    ------
    IdentificationError
        If ``amplitude`` exceeds ``stage.current_limit`` (option ``--stage-amplitude``).
    """
    check_amplitude(amplitude, params.stage.current_limit, "--stage-amplitude", "stage.current_limit",
                    str(params.source))
    fs = params.io.fs_hz
    ms = multisine(max(1.0, 1.0 / period_s), 1000.0, amplitude, fs, period=int(round(period_s * fs)), seed=seed)
    path = run_excitation(params, Path(out_dir) / "stage_excitation.h5", stage=ms.repeat(periods), seed=seed,
                          noise=noise, plant=plant)
    log = read_log(path)
    frf = periodic(signals_from_log(log, "u_stage"), signals_from_log(log, "x_m_meas"), ms.period, ms.bins,
                   params.io.fs_hz, inputs=("u_stage",), outputs=("x_m_meas",))
    return fit_stage(frf, params.io.fs_hz), frf


def identify_base(params: AvisParameters, out_dir: Path, amplitude: float = 1.0, periods: int = 4, seed: int = 0,
                  noise: bool = True) -> tuple[BaseFit, FRF]:
    """One multisine experiment per VCM (2-1000 Hz, 1 Hz lines), exact-bin 6x6 FRF, fit (3.24)-(3.26).

    The VCMs are excited one at a time with the same multisine; each experiment gives one column
    of the FRF matrix.  The actuator constants of the fit are those of ``params.vcm``.

    Parameters
    ----------
    params : AvisParameters
        Parameter set of the simulated plant.
    out_dir : Path
        Folder of the run logs ``base_excitation_<axis>.h5``.
    amplitude : float, optional
        Peak VCM voltage of the multisine [V].
    periods : int, optional
        Periods of 1 s played per experiment; the first is left out of the FRF as transient.
    seed : int, optional
        Seed of the multisine phases; experiment j uses ``seed + j`` for the sensor noise.
    noise : bool, optional
        Sensor noise on.

    Returns
    -------
    fit : BaseFit
        The fit of :func:`~identification.fit.fit_base`.
    frf : FRF
        The measured 6x6 FRF from ``u_base`` [V] to ``a_i_meas`` [m/s^2, rad/s^2], with variances.

    Raises
    ------
    IdentificationError
        If ``amplitude`` exceeds ``vcm.voltage_limit`` (option ``--base-amplitude``).
    """
    check_amplitude(amplitude, params.vcm.voltage_limit, "--base-amplitude", "vcm.voltage_limit", str(params.source))
    fs = params.io.fs_hz
    cols, covs, coh = [], [], []
    ms = _ms(params, 2.0, 1000.0, amplitude, seed)
    for j in range(6):
        u = np.zeros((ms.period * periods, 6))
        u[:, j] = ms.repeat(periods)
        path = run_excitation(params, Path(out_dir) / f"base_excitation_{AXES[j]}.h5", base=u, seed=seed + j,
                              noise=noise)
        log = read_log(path)
        col = periodic(signals_from_log(log, "u_base", [j]), signals_from_log(log, "a_i_meas"), ms.period, ms.bins,
                       fs)
        cols.append(col.H[:, :, 0])
        covs.append(col.variance[:, :, 0])
        coh.append(col.coherence[:, :, 0])
    frf = FRF(f_hz=ms.frequencies, H=np.stack(cols, axis=2), coherence=np.stack(coh, axis=2),
              variance=np.stack(covs, axis=2), inputs=tuple(f"u_base[{a}]" for a in AXES),
              outputs=tuple(f"a_i_meas[{a}]" for a in AXES))
    vcm = params.vcm
    return fit_base(frf, fs, vcm.force_constant, vcm.inductance, vcm.resistance), frf


def true_base_p2(params: AvisParameters, f_hz: Array) -> Array:
    """P2,i (F, 6, 6) of the linearised model at rest with stage and compliant mode free, the I/O delays, the
    DAC's hold and the accelerometers' mean over a sample.

    The reference for the base fit: (3.24) with G from :meth:`AvisModel.linearize
    <avis_mb.model.multibody.AvisModel.linearize>` about q = 0 (gravity compensated) and P_a of (3.26).

    Parameters
    ----------
    params : AvisParameters
        Parameter set of the model.
    f_hz : ndarray, shape (F,)
        Frequencies [Hz].

    Returns
    -------
    ndarray of complex, shape (F, 6, 6)
        Response from VCM voltages [V] to base accelerations [(m/s^2)/V, (rad/s^2)/V].
    """
    model = AvisModel(params)
    q0 = np.zeros(14)
    lin = model.linearize(q0, q0, model.bias_forces(q0, q0)[DYNAMIC])
    vcm = params.vcm
    out = np.zeros((len(f_hz), 6, 6), dtype=complex)
    lag = IoDelays.from_params(params).base_secondary.response(f_hz)  # exp(-s (adc + dac) T) ZOH^2
    for q, f in enumerate(f_hz):
        s = 2j * np.pi * f
        x = np.linalg.solve(s * np.eye(16) - lin.A, lin.B[:, :6])  # generalised forces on the base -> state
        out[q] = s * x[8:14] * (vcm.force_constant / (vcm.inductance * s + vcm.resistance)) * lag[q]
    return out


@dataclass
class Identified:
    """What an identification run found, for :func:`write_identified`.

    Attributes
    ----------
    stage : StageFit or None
        The stage fit, None if the stage was not identified.
    base : BaseFit or None
        The base fit, None if the base was not identified.
    """

    stage: StageFit | None
    base: BaseFit | None


def write_identified(out_dir: Path, params: AvisParameters, ident: Identified,
                     extends: str = "nominal") -> tuple[Path, Path | None]:
    """Write what was identified as files the controllers load; returns their paths.

    ``identified.toml`` is a parameter file (``extends = "nominal"``) with the stage's mass,
    damping and stiffness (the stage feedforward and the stage adaptation's P2_hat read them);
    ``p2_base.toml`` holds M, D, K (6x6) and the delay of the base's P2_hat for the base
    adaptation's filtered error (:func:`load_p2_base`).

    Parameters
    ----------
    out_dir : Path
        Folder for the files (created if missing).
    params : AvisParameters
        Parameter set whose stage force constant [N/A] turns the stage fit into mass [kg],
        damping [N s/m] and stiffness [N/m].
    ident : Identified
        The fits; ``identified.toml`` is written in any case (without a ``[stage]`` table if there
        is no stage fit), ``p2_base.toml`` only with a base fit.
    extends : str, optional
        The parameter set ``identified.toml`` extends: ``"nominal"`` or a file's path (the
        experiment plant's, so that its legs come along).

    Returns
    -------
    parameters : Path
        ``out_dir / "identified.toml"``.
    p2_base : Path or None
        ``out_dir / "p2_base.toml"``, None without a base fit.

    Raises
    ------
    avis_mb.io.runlog.StorageError
        The folder or a file cannot be written (the message names it and the cause); then neither
        file is written, so a reader never finds one without the other or half of one.
    """
    out_dir = Path(out_dir)
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise StorageError(f"{out_dir}: cannot create the folder ({exc.strerror or exc})") from None
    lines = ["# identified by avis identify", f"extends = {json.dumps(str(extends))}", ""]
    if ident.stage is not None:
        phys = ident.stage.physical(params.stage.force_constant)
        lines += ["# m_eq k_f,m: the mass of the stage's motion relative to the base that the encoder sees (with the",
                  "# base floating, the reduced mass, about m_m M / (m_m + M)), not the stage body's own mass;",
                  "# it is what the stage feedforward needs.",
                  "[stage]", f"mass = {phys['mass']:.8g}", f"damping = {phys['damping']:.8g}",
                  f"stiffness = {phys['stiffness']:.8g}", ""]
    files = {out_dir / "identified.toml": "\n".join(lines)}
    p2 = None
    if ident.base is not None:
        b = ident.base
        p2 = out_dir / "p2_base.toml"
        files[p2] = p2_base_toml(b.M, b.D, b.K, b.resonators, delay_samples=b.delay_samples,
                                 rel_residual=np.diag(b.rel_residual))
    _write_all(files)
    return out_dir / "identified.toml", p2


def _write_all(files: dict[Path, str]) -> None:
    """Write every file or none: each to a temporary file first, then all renamed into place.

    Raises
    ------
    avis_mb.io.runlog.StorageError
        A file cannot be written (a read-only folder, a full disk): the message names it and the
        cause, and no file of ``files`` nor a temporary one is left behind.
    """
    tmp = {path: path.with_name(path.name + ".tmp") for path in files}
    current, placed = None, []
    try:
        for path, text in files.items():
            current = path
            tmp[path].write_text(text)
        for path in files:
            current = path
            os.replace(tmp[path], path)
            placed.append(path)
    except OSError as exc:
        for t in [*tmp.values(), *placed]:
            with contextlib.suppress(OSError):
                t.unlink(missing_ok=True)
        raise StorageError(f"{current}: cannot write ({exc.strerror or exc})") from None


def poor_fits(ident: Identified, max_residual: float = MAX_RESIDUAL) -> list[str]:
    """The fits too poor to write as parameter files, one sentence each (empty: all good).

    Poor: the stage fit's relative residual, or a diagonal entry's of the base fit, above
    ``max_residual`` (:data:`MAX_RESIDUAL` by default).

    Parameters
    ----------
    ident : Identified
        The fits.
    max_residual : float, optional
        Threshold of the relative residual [-].

    Returns
    -------
    list of str
        What is poor and by how much.
    """
    out = []
    if ident.stage is not None and not ident.stage.rel_residual <= max_residual:
        out.append(f"stage fit relative residual {ident.stage.rel_residual:.3g} > {max_residual:g}")
    if ident.base is not None:
        diag = np.diag(ident.base.rel_residual)
        for j in np.nonzero(~(diag <= max_residual))[0]:
            out.append(f"base fit axis {AXES[j]} relative residual {diag[j]:.3g} > {max_residual:g}")
    return out


def p2_base_toml(M: Array, D: Array, K: Array, modes: dict[int, tuple[float, float, float]] | None = None,
                 delay_samples: float | None = None, rel_residual: Array | None = None) -> str:
    """The text of a ``p2_base.toml`` (:func:`load_p2_base` reads it back).

    Parameters
    ----------
    M, D, K : ndarray, shape (6, 6)
        Mass, damping and stiffness of G^-1 [kg, kg m, kg m^2; N s/m ...; N/m ...].
    modes : dict of int to (float, float, float), optional
        Local modes {axis index: (mass, damping, stiffness)}.
    delay_samples : float, optional
        The identified delay [samples] (informative; the adaptation's delay comes from the I/O
        parameters).
    rel_residual : ndarray, shape (6,), optional
        The fit's relative residual per axis [-] (informative).

    Returns
    -------
    str
        TOML with a ``[base]`` table and one ``[base.resonator.<axis>]`` per mode.
    """
    def mat(a: Array) -> str:
        return "[" + ", ".join("[" + ", ".join(f"{v:.10g}" for v in row) + "]" for row in a) + "]"

    lines = ["# base secondary path P2 = ZOH^2 exp(-s n T) s^2 (M s^2 + D s + K)^-1 k_f / (L s + R)", "[base]"]
    if delay_samples is not None:
        lines.append(f"delay_samples = {delay_samples}")
    lines += [f"M = {mat(M)}", f"D = {mat(D)}", f"K = {mat(K)}"]
    if rel_residual is not None:
        lines.append(f"rel_residual_diagonal = [{', '.join(f'{v:.4g}' for v in rel_residual)}]")
    lines.append("")
    return "\n".join(lines + [f"[base.resonator.{AXES[j]}]\nmass = {m:.8g}\ndamping = {d:.8g}\nstiffness = {k:.8g}\n"
                              for j, (m, d, k) in (modes or {}).items()])


def load_p2_base(path: Path) -> tuple[Array, Array, Array, dict[int, tuple[float, float, float]]]:
    """M, D, K and the local modes {axis: (m, d, k)} of an identified base P2_hat (:func:`write_identified`).

    The local modes are the masses the fit attached (``[base.resonator.<axis>]``); the base
    adaptation adds them to G^-1 as the model's compliant mode is
    (:class:`controllers.base_adaptation.BaseAdaptation`).

    Parameters
    ----------
    path : Path
        A ``p2_base.toml`` as :func:`write_identified` writes it.

    Returns
    -------
    M : ndarray, shape (6, 6)
        Mass matrix of G^-1 [kg, kg m, kg m^2].
    D : ndarray, shape (6, 6)
        Damping matrix [N s/m, N s, N m s/rad].
    K : ndarray, shape (6, 6)
        Stiffness matrix [N/m, N, N m/rad].
    modes : dict of int to (float, float, float)
        Per axis index (into ``AXES``): mass [kg], damping [N s/m], stiffness [N/m] of the attached
        mass (kg m^2, N m s/rad, N m/rad on a rotation); empty if there is none.

    Raises
    ------
    IdentificationError
        Naming the file and the key when it is unreadable or a matrix is not 6x6 and finite, or a
        local mode names an unknown axis or lacks a positive mass and finite, non-negative damping
        and stiffness.
    """
    import tomllib

    from .frf import IdentificationError

    path = Path(path)
    try:
        tree = tomllib.loads(path.read_text())
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise IdentificationError(f"{path}: cannot read the identified P2 ({exc})") from exc
    out = []
    for key in ("M", "D", "K"):
        try:
            a = np.array(tree["base"][key], dtype=float)
        except (KeyError, TypeError, ValueError):
            raise IdentificationError(f"{path}: missing or malformed key 'base.{key}'") from None
        if a.shape != (6, 6) or not np.isfinite(a).all():
            raise IdentificationError(f"{path}: 'base.{key}' must be a finite 6x6 matrix, got shape {a.shape}")
        out.append(a)
    modes = {}
    for axis, res in tree["base"].get("resonator", {}).items():
        try:
            j = AXES.index(axis)
            mdk = tuple(float(res[key]) for key in ("mass", "damping", "stiffness"))
        except (ValueError, KeyError, TypeError):
            raise IdentificationError(f"{path}: malformed 'base.resonator.{axis}' (an axis of {AXES} with mass, "
                                      "damping and stiffness)") from None
        if not all(np.isfinite(v) and v >= 0 for v in mdk) or mdk[0] == 0:
            raise IdentificationError(f"{path}: 'base.resonator.{axis}' needs a positive mass and finite, "
                                      f"non-negative damping and stiffness, got {mdk}")
        modes[j] = mdk
    return out[0], out[1], out[2], modes
