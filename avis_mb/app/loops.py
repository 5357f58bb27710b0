"""The closed loops as python-control systems, and their export to MATLAB (``avis export-lti``).

One loop model: the plant of :mod:`avis_mb.model.lti` (:meth:`avis_mb.AvisModel.linearize` with the
VCMs), the controllers' blocks of :mod:`controllers.lti` and the paths' delays of
:class:`avis_mb.model.delays.IoDelays`, joined by ``control.interconnect`` with named signals.
:func:`controllers.loop_analysis.base_responses` evaluates the same plant and blocks on a
frequency grid with the delays exact there.  The delay takes one of three forms here:

``"exact"``
    Discrete, dt = 1 / fs: the plant sampled as the loop sees it (commands held over a sample,
    the base accelerometers' mean over the sample just ended, the encoder a point sample:
    :func:`avis_mb.model.lti.sampled_plant_lti`), the controller's own discrete blocks, and the
    ADC's and DAC's whole samples as z^-n.  Sample for sample the linear twin of the simulated loop.
``"pade"``
    Continuous: every sample of transport e^{-sT} and every one-sample boxcar (the DAC's hold,
    the accelerometers' mean) by a Pade approximant of ``pade_order``.
``"none"``
    Continuous without delays.

Where the delays sit (as in :class:`avis_mb.model.delays.IoDelays`): the ADC's ``adc`` samples
on the measurements (base accelerations, encoder; the PID+ compares the encoder with the reference
of as many samples ago, :attr:`~avis_mb.model.delays.IoDelays.reference_lag_s`), the DAC's ``dac``
samples and its hold on the commands, the accelerometers' mean on the base accelerations.

The closed base loop (:func:`base_loop`): inputs ``a_f[<axis>]`` (floor acceleration),
``d_v[<axis>]`` (a voltage added to the command, before the DAC), ``r`` (stage reference) and
``d_i`` (a current added to the stage command); outputs ``a_i[<axis>]`` (at the base; the mean
over the sample in the exact form), ``a_i_meas[<axis>]`` (as the controller reads it), ``x_m``,
``u_sky[<axis>]`` (the skyhook's voltages) and ``i_pid`` (the PID+'s current).
"""

from __future__ import annotations

import argparse
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import control as ct
import numpy as np
import scipy.optimize as opt
from numpy.typing import NDArray

from avis_mb.model.coordinates import AXES
from avis_mb.model.delays import IoDelays
from avis_mb.model.errors import ConfigError
from avis_mb.model.lti import (axis_signals, boxcar_lti, plant_lti, response_function, sampled_plant_lti,
                               stage_plant_lti, transport_lti)
from avis_mb.model.multibody import AvisModel
from avis_mb.model.parameters import AvisParameters
from controllers.lti import noise_shaping_lti, pid_plus_lti, skyhook_lti, weak_integrator_lti
from controllers.tuning import Tunings

__all__ = ["DELAY_FORMS", "DEFAULT_PADE_ORDER", "base_loop", "base_loop_gain", "stage_loop", "LoopMargins",
           "loop_margins", "lti_systems", "export_lti", "add_commands"]

Array = NDArray[np.float64]

DELAY_FORMS = ("exact", "pade", "none")
"""The delay's forms: discrete z^-n, continuous Pade, none."""
DEFAULT_PADE_ORDER = 3
"""Pade order per sample of transport and per boxcar: phase error of e^{-sT} below 1e-6 rad up to
1 kHz at 9 kHz (about (w T)^7 / 100800)."""


def _check_delay(delay: str, pade_order: int) -> None:
    if delay not in DELAY_FORMS:
        raise ConfigError(f"delay must be one of {', '.join(DELAY_FORMS)}, got {delay!r}")
    if delay == "pade" and not (isinstance(pade_order, (int, np.integer)) and pade_order >= 1):
        raise ConfigError(f"the Pade order must be a whole number >= 1, got {pade_order!r}")


def _path(delay: str, samples: int, holds: int, dt: float, inputs: list[str], outputs: list[str], pade_order: int,
          name: str, holds_first: bool = False) -> ct.StateSpace:
    """A path's delay: ``samples`` of transport and (Pade form only) ``holds`` boxcars.

    In the exact form the boxcars are in the sampled plant; ``holds_first`` puts them before the
    transport (the accelerometers' mean precedes the ADC), else after (the DAC's hold follows it).
    """
    m = len(inputs)
    if delay == "none":
        return ct.ss(np.zeros((0, 0)), np.zeros((0, m)), np.zeros((m, 0)), np.eye(m), inputs=inputs, outputs=outputs,
                     name=name)
    if delay == "exact":
        return transport_lti(samples, dt, inputs, outputs, name=name)
    mid = [f"{name}_mid{i}" for i in range(m)]
    if holds == 0:
        return transport_lti(samples, dt, inputs, outputs, pade_order=pade_order, name=name)
    if holds_first:
        first = boxcar_lti(dt, inputs, mid, pade_order, holds, name="box")
        second = transport_lti(samples, dt, mid, outputs, pade_order=pade_order, name="tr")
    else:
        first = transport_lti(samples, dt, inputs, mid, pade_order=pade_order, name="tr")
        second = boxcar_lti(dt, mid, outputs, pade_order, holds, name="box")
    sys = second * first
    return ct.ss(sys.A, sys.B, sys.C, sys.D, inputs=inputs, outputs=outputs, name=name)


def base_loop(model: AvisModel, controller_params: AvisParameters | None = None, delay: str = "exact",
              pade_order: int = DEFAULT_PADE_ORDER, skyhook: bool = True, stage_control: bool = True,
              open_axis: str | None = None, floor: bool = True, tunings: Tunings | None = None) -> ct.StateSpace:
    """The closed base loop: the plant with skyhook (3.19) on its six axes and the stage's PID+ (3.22).

    The loops of :func:`controllers.loop_analysis.base_responses` (without the feedforwards):
    ``u_v = skyhook(a_i)`` over the skyhook path (adc + dac samples, the DAC's hold and the
    accelerometers' mean: 3 samples by default), ``i_m = K (r - x_m)`` over the stage feedback path
    (adc + dac, the hold: 2.5).

    Parameters
    ----------
    model : AvisModel
        The plant (true parameters; its ``io`` gives fs and the ADC and DAC delays).
    controller_params : AvisParameters, optional
        The controller's parameter set (skyhook gains, VCM constants, m_eq); default the plant's.
    delay : {"exact", "pade", "none"}
        The delays' form (module notes): discrete at dt = 1 / fs, continuous Pade, none.
    pade_order : int
        Order per sample of transport and per boxcar (``delay="pade"``).
    skyhook, stage_control : bool
        Close the skyhook (on every axis) and the stage loop.
    open_axis : str, optional
        An axis whose skyhook is computed but not fed back: its voltage is the output
        ``u_sky[<axis>]``, and ``d_v[<axis>]`` alone drives that VCM; the loop gain broken there is
        ``-u_sky / d_v`` (:func:`base_loop_gain`).
    floor : bool
        Floor accelerations as inputs (default).  The plant then carries the floor's pose and
        velocity as twelve states (:func:`avis_mb.model.lti.plant_lti`), poles at s = 0 (z = 1) that
        no loop moves; without the floor (False) every pole is the loops' own.
    tunings : controllers.tuning.Tunings, optional
        The controller's tunings (its ``skyhook`` and ``pid_plus``; default the thesis's).

    Returns
    -------
    control.StateSpace
        A ``LinearICSystem`` named ``base_loop``: inputs ``a_f[<axis>]`` [m/s^2, rad/s^2],
        ``d_v[<axis>]`` [V], ``r`` [m] and ``d_i`` [A] (``a_f`` only with the floor, ``r`` only with
        the stage loop); outputs ``a_i[<axis>]``, ``a_i_meas[<axis>]`` [m/s^2, rad/s^2], ``x_m`` [m],
        ``u_sky[<axis>]`` [V]
        (with the skyhook), ``i_pid`` [A] (with the stage loop).

    Raises
    ------
    ConfigError
        An unknown delay form or a bad Pade order, an unknown ``open_axis``.
    """
    _check_delay(delay, pade_order)
    if open_axis is not None and open_axis not in AXES:
        raise ConfigError(f"open_axis must be one of {', '.join(AXES)}, got {open_axis!r}")
    cmodel = model if controller_params is None else AvisModel(controller_params)
    t = tunings or Tunings()
    d = IoDelays.from_params(model.params)
    dt = 1.0 / d.fs_hz
    sdt = dt if delay == "exact" else None
    fl = "acceleration" if floor else "none"
    plant = sampled_plant_lti(model, floor=fl) if delay == "exact" else plant_lti(model, floor=fl)
    a_i, a_m, cmd, u_v = (axis_signals(s) for s in ("a_i", "a_i_meas", "u_cmd", "u_v"))
    systems = [plant,
               _path(delay, d.adc_samples, 1, dt, a_i, a_m, pade_order, "meas_a", holds_first=True),
               _path(delay, d.dac_samples, 1, dt, cmd, u_v, pade_order, "act_v"),
               _path(delay, d.dac_samples, 1, dt, ["i_cmd"], ["i_m"], pade_order, "act_i")]
    conn = [[f"meas_a.{a}", f"plant.{a}"] for a in a_i] + [[f"plant.{u}", f"act_v.{u}"] for u in u_v]
    conn.append(["plant.i_m", "act_i.i_m"])
    inplist, inputs = ([f"plant.{s}" for s in axis_signals("a_f")], axis_signals("a_f")) if floor else ([], [])
    inplist += [f"act_v.{c}" for c in cmd]
    inputs += axis_signals("d_v")
    outlist = [f"plant.{a}" for a in a_i] + [f"meas_a.{a}" for a in a_m] + ["plant.x_m"]
    outputs = a_i + a_m + ["x_m"]
    if skyhook:
        sky = skyhook_lti(cmodel, t.skyhook, dt=sdt)
        systems.append(sky)
        conn += [[f"skyhook.{a}", f"meas_a.{m}"] for a, m in zip(a_i, a_m)]
        conn += [[f"act_v.{c}", f"skyhook.{u}"] for ax, c, u in zip(AXES, cmd, u_v) if ax != open_axis]
        outlist += [f"skyhook.{u}" for u in u_v]
        outputs += axis_signals("u_sky")
    if stage_control:
        systems += [pid_plus_lti(cmodel.params, t.pid_plus, dt=sdt),
                    _path(delay, d.adc_samples, 0, dt, ["x_m"], ["x_m_meas"], pade_order, "meas_x"),
                    _path(delay, d.adc_samples, 0, dt, ["r"], ["r_lag"], pade_order, "r_lag")]
        conn += [["meas_x.x_m", "plant.x_m"], ["pid_plus.e_m", "r_lag.r_lag", "-meas_x.x_m_meas"],
                 ["act_i.i_cmd", "pid_plus.i_m"]]
        inplist.append("r_lag.r")
        inputs.append("r")
        outlist.append("pid_plus.i_m")
        outputs.append("i_pid")
    inplist.append("act_i.i_cmd")
    inputs.append("d_i")
    return ct.interconnect(systems, connections=conn, inplist=inplist, outlist=outlist, inputs=inputs,
                           outputs=outputs, name="base_loop")


def base_loop_gain(model: AvisModel, axis: str, controller_params: AvisParameters | None = None,
                   delay: str = "exact", pade_order: int = DEFAULT_PADE_ORDER,
                   stage_control: bool = True, tunings: Tunings | None = None) -> ct.StateSpace:
    """The skyhook's loop gain on one axis, broken at its command, every other loop closed.

    Parameters
    ----------
    model, controller_params, delay, pade_order, stage_control, tunings
        As for :func:`base_loop`.
    axis : str
        The axis (:data:`avis_mb.model.coordinates.AXES`).

    Returns
    -------
    control.StateSpace
        L = -u_sky / d_v on that axis (SISO, input ``d_v[<axis>]`` [V], output ``-u_sky[<axis>]``
        [V]) in the convention of ``control.stability_margins``: the loop is stable with margins
        when 1 + L has them.
    """
    cl = base_loop(model, controller_params, delay=delay, pade_order=pade_order, stage_control=stage_control,
                   open_axis=axis, floor=False, tunings=tunings)
    i, o = cl.input_labels.index(f"d_v[{axis}]"), cl.output_labels.index(f"u_sky[{axis}]")
    return ct.ss(cl.A, cl.B[:, [i]], -cl.C[[o]], -cl.D[[o]][:, [i]], cl.dt, inputs=f"d_v[{axis}]",
                 outputs=f"-u_sky[{axis}]", name=f"skyhook_loop_gain_{axis}")


def stage_loop(params: AvisParameters, delay: str = "exact", pade_order: int = DEFAULT_PADE_ORDER,
               holds: int = 1, transport_samples: int | None = None,
               pid_method: str = "bilinear", tunings: Tunings | None = None) -> tuple[ct.StateSpace, ct.StateSpace]:
    """The stage loop of P_nom (3.20) and the PID+ (3.22) with its delay: loop gain and closed loop.

    Parameters
    ----------
    params : AvisParameters
        The stage (plant and controller alike) and the I/O rates and delays.
    delay : {"exact", "pade", "none"}
        Discrete (P_nom sampled with the DAC's hold, the PID+ block, z^-n), continuous Pade, none.
    pade_order : int
        Order per sample and per boxcar (``delay="pade"``).
    holds : int
        Boxcars on the path in the Pade form: 1 the DAC's hold (the sampled loop, 2.5 samples by
        default); 0 the thesis's continuous loop K P e^{-s n T} of
        :func:`controllers.loop_analysis.stage_margins`.
    transport_samples : int, optional
        Whole samples of transport (default ADC + DAC), put on the command's side; the ADC's
        share is on the encoder otherwise.  1 with ``pid_method="zoh"`` and ``delay="exact"``: the
        thesis's sampled loop (ZOH-discretised K and P, one sample of delay).
    pid_method : str
        The PID+'s discretisation in the exact form ("bilinear", the controller's; "zoh").
    tunings : controllers.tuning.Tunings, optional
        The PID+'s tuning (default the thesis's).

    Returns
    -------
    loop_gain : control.StateSpace
        L from ``e_m`` [m] to ``x_m_meas`` [m]: the loop broken at the error, negative feedback
        (``control.stability_margins`` convention).
    closed_loop : control.StateSpace
        Inputs ``r`` [m], ``d_i`` [A]; outputs ``x_m`` [m], ``e_m`` (the PID+'s input) [m], ``i_m`` [A].
    """
    _check_delay(delay, pade_order)
    d = IoDelays.from_params(params)
    dt = 1.0 / d.fs_hz
    adc, dac = (d.adc_samples, d.dac_samples) if transport_samples is None else (0, int(transport_samples))
    P = stage_plant_lti(params)
    if delay == "exact":
        P = ct.sample_system(P, dt, "zoh", name="stage_plant")
    pid = pid_plus_lti(params, (tunings or Tunings()).pid_plus, dt=dt if delay == "exact" else None,
                       method=pid_method)
    act = _path(delay, dac, holds, dt, ["i_cmd"], ["i_m"], pade_order, "act_i")
    meas = _path(delay, adc, 0, dt, ["x_m"], ["x_m_meas"], pade_order, "meas_x")
    rlag = _path(delay, adc, 0, dt, ["r"], ["r_lag"], pade_order, "r_lag")
    conn = [["act_i.i_cmd", "pid_plus.i_m"], ["stage_plant.i_m", "act_i.i_m"], ["meas_x.x_m", "stage_plant.x_m"]]
    L = ct.interconnect([P, pid, act, meas], connections=conn, inplist=["pid_plus.e_m"], outlist=["meas_x.x_m_meas"],
                        inputs="e_m", outputs="x_m_meas", name="stage_loop_gain")
    cl = ct.interconnect([P, pid, act, meas, rlag],
                         connections=conn + [["pid_plus.e_m", "r_lag.r_lag", "-meas_x.x_m_meas"]],
                         inplist=["r_lag.r", "act_i.i_cmd"], outlist=["stage_plant.x_m", "pid_plus.e_m", "act_i.i_m"],
                         inputs=["r", "d_i"], outputs=["x_m", "e_m", "i_m"], name="stage_loop")
    return L, cl


@dataclass(frozen=True)
class LoopMargins:
    """Every gain and phase crossover of a loop gain L (negative feedback).

    Attributes
    ----------
    gain_crossover_hz : tuple of float
        Frequencies where |L| = 1 [Hz], ascending.
    phase_margins_deg : tuple of float
        180 deg + angle L there, wrapped to (-180, 180] (MATLAB's and python-control's convention)
        [deg]; a loop whose phase leads (the skyhook below the base mode) crosses in the upper
        half-plane and reads negative there: the distance to -1 is the absolute value.
    phase_crossover_hz : tuple of float
        Frequencies where L is real and negative [Hz], ascending.
    gain_margins_db : tuple of float
        -20 log10 |L| there [dB] (> 0: the gain may rise by as much; < 0: may fall).
    """

    gain_crossover_hz: tuple[float, ...]
    phase_margins_deg: tuple[float, ...]
    phase_crossover_hz: tuple[float, ...]
    gain_margins_db: tuple[float, ...]


def loop_margins(L: ct.StateSpace, f_hz: Array | None = None) -> LoopMargins:
    """The gain and phase margins of a SISO loop gain at every crossover.

    On a grid (:func:`avis_mb.model.lti.response_function`), each crossing then refined by Brent's
    method on the system's own response evaluated by a solve per point (|L| = 1; Im L = 0 with
    Re L < 0), so the frequencies and margins do not depend on the grid's spacing once it separates
    the crossings.

    Parameters
    ----------
    L : control.StateSpace
        SISO loop gain, negative-feedback convention (continuous or discrete).
    f_hz : ndarray, optional
        Increasing grid [Hz] (default 2000 points log-spaced from 0.1 Hz to 4 kHz, or to 0.999 of
        Nyquist for a discrete loop if that is lower).

    Returns
    -------
    LoopMargins
        Every crossover on the grid's span.
    """
    if f_hz is None:
        top = 4000.0 if not L.isdtime(strict=True) else min(4000.0, 0.999 / (2 * L.dt))
        f_hz = np.geomspace(0.1, top, 2000)
    f = np.asarray(f_hz, dtype=float)
    h = response_function(L)(f)[:, 0, 0]  # the scan: fast, to 1e-8 or better
    lf = np.log(f)
    discrete = L.isdtime(strict=True)

    def at(x: float) -> complex:  # the refinement: a solve per point, to rounding
        w = 2 * np.pi * np.exp(x)
        return complex(np.ravel(L(np.exp(1j * w * L.dt) if discrete else 1j * w))[0])

    mag = np.log(np.abs(h))
    fc, pms = [], []
    for i in np.flatnonzero(np.sign(mag[:-1]) != np.sign(mag[1:])):
        x = opt.brentq(lambda x: np.log(abs(at(x))), lf[i], lf[i + 1], xtol=1e-14)
        pm = float(np.degrees(np.angle(at(x))) + 180.0)
        fc.append(float(np.exp(x)))
        pms.append(pm if pm <= 180.0 else pm - 360.0)
    fp, gms = [], []
    for k in np.flatnonzero(np.sign(h.imag[:-1]) != np.sign(h.imag[1:])):
        if h.real[k] < 0 and h.real[k + 1] < 0:
            x = opt.brentq(lambda x: at(x).imag, lf[k], lf[k + 1], xtol=1e-14)
            fp.append(float(np.exp(x)))
            gms.append(float(-20 * np.log10(abs(at(x)))))
    return LoopMargins(gain_crossover_hz=tuple(fc), phase_margins_deg=tuple(pms), phase_crossover_hz=tuple(fp),
                       gain_margins_db=tuple(gms))


def lti_systems(model: AvisModel, delay: str = "exact", pade_order: int = DEFAULT_PADE_ORDER,
                tunings: Tunings | None = None) -> dict[str, ct.StateSpace]:
    """Every system :func:`export_lti` writes, by the name it gets in the file.

    Parameters
    ----------
    model : AvisModel
        The plant, whose parameters are also the controller's.
    delay : {"exact", "pade", "none"}
        The closed loops' delay form.
    pade_order : int
        Pade order (``delay="pade"``).
    tunings : controllers.tuning.Tunings, optional
        The controllers' tunings (default the thesis's).

    Returns
    -------
    dict of str to control.StateSpace
        ``plant`` (continuous, :func:`avis_mb.model.lti.plant_lti`), ``plant_sampled``
        (:func:`~avis_mb.model.lti.sampled_plant_lti`), ``stage_plant`` (P_nom (3.20)), the
        controllers continuous and discrete (suffix ``_d``, dt = 1 / fs): ``skyhook``, ``pid_plus``,
        ``weak_integrator_floor`` (the feedforward's, [H, H^2] per axis), ``noise_shaping_base``,
        ``noise_shaping_stage``; the closed loops ``base_loop`` and ``stage_loop`` and the stage's
        loop gain ``stage_loop_gain`` in the chosen delay form.
    """
    _check_delay(delay, pade_order)
    p, t = model.params, tunings or Tunings()
    dt = 1.0 / p.io.fs_hz
    out = {"plant": plant_lti(model), "plant_sampled": sampled_plant_lti(model), "stage_plant": stage_plant_lti(p)}
    ff = t.feedforward
    for d, suffix in ((None, ""), (dt, "_d")):
        out["skyhook" + suffix] = skyhook_lti(model, t.skyhook, dt=d)
        out["pid_plus" + suffix] = pid_plus_lti(p, t.pid_plus, dt=d)
        out["weak_integrator_floor" + suffix] = weak_integrator_lti(
            "a_f", order=ff.weak_integrator_order, cutoff_rad_s=2 * np.pi * ff.weak_integrator_hz, dt=d)
        out["noise_shaping_base" + suffix] = noise_shaping_lti("base", t.noise_shaping, dt=d)
        out["noise_shaping_stage" + suffix] = noise_shaping_lti("stage", t.noise_shaping, dt=d)
    out["base_loop"] = base_loop(model, delay=delay, pade_order=pade_order, tunings=t)
    out["stage_loop_gain"], out["stage_loop"] = stage_loop(p, delay=delay, pade_order=pade_order, tunings=t)
    return out


def _cells(names: Sequence[str]) -> NDArray[np.object_]:
    """A column cell array of MATLAB strings."""
    cells = np.empty((len(names), 1), dtype=object)
    for i, n in enumerate(names):
        cells[i, 0] = str(n)
    return cells


def export_lti(path: str | Path, plant: str = "ideal", delay: str = "exact", pade_order: int = DEFAULT_PADE_ORDER,
               model: AvisModel | None = None, tunings: Tunings | None = None) -> Path:
    """Write the plant, the controllers and the closed loops to a MATLAB .mat file.

    Each system of :func:`lti_systems` is a struct of that name with fields ``A``, ``B``, ``C``,
    ``D`` (double matrices), ``dt`` (the sample time [s], 0 for a continuous system, as MATLAB's
    ``Ts``), ``InputName``, ``OutputName``, ``StateName`` (column cell arrays of strings), so that
    ``s = load('F.mat'); P = ss(s.plant.A, s.plant.B, s.plant.C, s.plant.D, s.plant.dt,
    'InputName', s.plant.InputName, 'OutputName', s.plant.OutputName)`` rebuilds it.  A struct
    ``info`` records fs_hz, the delay form, the Pade order, the plant, the axes, the list of
    systems and the tunings changed from the thesis's.

    Parameters
    ----------
    path : str or Path
        The .mat file to create; an existing file is refused, its folder must exist.
    plant : {"ideal"}
        The plant (the controller's model, nominal parameters unless ``model`` is given).
    delay : {"exact", "pade", "none"}
        The closed loops' delay form (module notes).
    pade_order : int
        Pade order (``delay="pade"``).
    model : AvisModel, optional
        The model (default :meth:`avis_mb.AvisModel.default`).
    tunings : controllers.tuning.Tunings, optional
        The controllers' tunings (default the thesis's); the ones changed are listed in
        ``info.tuning`` as "block.field=value" strings.

    Returns
    -------
    Path
        ``path``.

    Raises
    ------
    ConfigError
        An existing file, a missing folder, an unknown plant or delay form.
    StorageError
        The file cannot be written.
    """
    import scipy.io

    from avis_mb.io.runlog import StorageError

    if plant != "ideal":
        raise ConfigError(f"export-lti linearises the ideal plant only (--plant ideal), got {plant!r}")
    _check_delay(delay, pade_order)
    path = Path(path)
    if path.exists() or path.is_symlink():
        raise ConfigError(f"{path} exists: export-lti does not overwrite a file, name a new one")
    if not path.parent.is_dir():
        raise ConfigError(f"{path.parent} is not a folder: export-lti writes into an existing folder")
    model = AvisModel.default() if model is None else model
    t = tunings or Tunings()
    systems = lti_systems(model, delay, pade_order, t)
    data: dict[str, object] = {}
    for name, sys in systems.items():
        data[name] = {"A": np.asarray(sys.A, dtype=float), "B": np.asarray(sys.B, dtype=float),
                      "C": np.asarray(sys.C, dtype=float), "D": np.asarray(sys.D, dtype=float),
                      "dt": float(sys.dt) if sys.isdtime(strict=True) else 0.0,
                      "InputName": _cells(sys.input_labels), "OutputName": _cells(sys.output_labels),
                      "StateName": _cells(sys.state_labels)}
    data["info"] = {"fs_hz": float(model.params.io.fs_hz), "delay": delay, "pade_order": float(pade_order),
                    "plant": plant, "axes": _cells(AXES), "systems": _cells(list(systems)),
                    "tuning": _cells([f"{k}={v}" for k, v in t.changes().items()])}
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        scipy.io.savemat(str(tmp), data, format="5", oned_as="column", long_field_names=True)
        from .scenarios import publish_new

        publish_new(tmp, path, f"{path} exists: export-lti does not overwrite a file, name a new one")
    except OSError as exc:
        raise StorageError(f"{path}: cannot write the export ({exc.strerror or exc})") from None
    finally:
        tmp.unlink(missing_ok=True)
    return path


def _cmd_export_lti(args: argparse.Namespace) -> int:
    from .cli import parse_changes

    tunings = Tunings().with_values(parse_changes(args.tuning, "--tuning"), "--tuning")
    path = export_lti(args.out, plant=args.plant, delay=args.delay, pade_order=args.pade_order, tunings=tunings)
    print(f"wrote {path}: plant, controllers and closed loops ({args.delay} delay) for MATLAB")
    return 0


def add_commands(sub: Any) -> None:
    """Register ``avis export-lti`` on the command line's subparsers.

    ``avis export-lti --out F.mat [--plant ideal] [--delay exact|pade|none] [--pade-order N]
    [--tuning BLOCK.FIELD=VALUE ...]``
    writes :func:`export_lti`'s file; an existing ``--out`` is refused (one line, exit 2).

    Parameters
    ----------
    sub : argparse subparsers object
        What ``ArgumentParser.add_subparsers`` returned; the command's handler is its ``func`` default
        (``args.func(args)`` returns the exit status).
    """
    p = sub.add_parser("export-lti", help="write the plant, controllers and closed loops as state spaces to a "
                                          "MATLAB .mat file",
                       description="Write the linearised plant, the controllers (continuous and discrete) and "
                                   "the closed loops (skyhook + PID+) with named signals to a .mat file "
                                   "(scipy.io.savemat): per system a struct with A, B, C, D, dt (0: "
                                   "continuous), InputName, OutputName, StateName.")
    p.add_argument("--out", type=Path, required=True, help="the .mat file to create (an existing file is refused)")
    p.add_argument("--plant", choices=("ideal",), default="ideal", help="the plant (default ideal: the model)")
    p.add_argument("--delay", choices=DELAY_FORMS, default="exact",
                   help="the closed loops' I/O delay: exact (discrete, z^-n at 1/fs; default), pade "
                        "(continuous), none")
    p.add_argument("--pade-order", type=int, default=DEFAULT_PADE_ORDER,
                   help=f"Pade order per sample and per boxcar with --delay pade (default {DEFAULT_PADE_ORDER})")
    p.add_argument("--tuning", action="append", default=[], metavar="BLOCK.FIELD=VALUE",
                   help="change a controller tuning, e.g. skyhook.zeta=0.5 (repeatable)")
    p.set_defaults(func=_cmd_export_lti)
