"""``avis export-controller``: the configured controller as a self-contained C99 library.

The generator builds the Python controller exactly as a run does
(:func:`avis_mb.app.scenarios.run_controller` on the run configuration's
:class:`~avis_mb.app.scenarios.SimulationConfig` and controller parameters), reads its numbers
through its public views (:meth:`controllers.avis_controller.AvisController.block_view`, the
feedforward's and the reference's public attributes) and writes them as ``static const double``
tables into fixed C kernels (``avis_mb/app/c_templates``).  Those kernels mirror, statement for
statement and in the same order of floating-point operations, the compiled (numba) kernels the
Python controller runs per sample, so that the C library computes the same commands: the filter
bank, skyhook, PID+ with the stage inversion feedforward, the predicted floor state psi, the linear
base feedforward W psi, the nonlinear form's closed-form subtree dynamics by complex steps (numba's
complex arithmetic written out), the extended form's re-linearisation of W_psi every
``relinearize_every`` samples at the base estimate (the same complex-step Jacobian), the stage
reference at t + lead and t - lag, and the bad-sample rule (a non-finite measurement holds the
previous command), the adaptations, and the leg frames; ``avis_sfun.c`` wraps the library as a
Simulink S-function block.

Why a template of our own and not a code generator: the C is a fixed set of kernels whose only
variable parts are number tables and a handful of sizes and switches; what matters is that each
kernel keeps the Python kernel's operation order, which a generator from symbolic expressions
(SymPy's codegen, CasADi) would not (it reorders and simplifies), and a template engine (Jinja2)
would add a dependency for nothing but ``@NAME@`` substitutions.

Scenarios: all of them on both plants.  ``adaptive`` holds the stage and the linear base
adaptation (block filtered-error Kalman, or RLS: :class:`controllers.adaptation.FeKFBlock`) with
their guards (the divergence share, the bounds, checkpoints every ``guards.checkpoint_s``,
recovery and hold, the base's voltage-limit trip) and the base's switch-on (prior limit, drift
anchor); the Python law runs without reassociated sums, so these too agree to the bit.  On the
experiment plant the library takes the readings along the legs and returns leg voltages
(:class:`controllers.leg_frames.LegFrames`' nominal transformations), as the plant server expects.
Refused, with a message: FeLMS and the adaptation of the extended or nonlinear form's parameters.

================================ ==================================================================
function                         does
================================ ==================================================================
:func:`generate`                 the library's files (name -> text) for a config and parameters
:func:`export_controller`        reads a run configuration and writes the library into a new folder
:func:`build_library`            compiles the library with the system C compiler (shared object)
:func:`build_rt`                 compiles ``avis-rt``, the library in a paced UDP loop (``avis_rt.c``)
:func:`read_rt_log`              an ``avis-rt --log`` file as numpy arrays
:func:`rt_log_to_runlog`         the same file in the run-log format (``avis rt-log convert``)
:class:`CController`             the compiled library through :mod:`ctypes`: ``step``, ``reset``,
                                 ``parameters``, ``adaptation``, ``guard_events``
:func:`add_commands`             the ``avis export-controller`` command
================================ ==================================================================
"""

from __future__ import annotations

import argparse
import ctypes
import hashlib
import math
import shlex
import shutil
import struct
import subprocess
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from avis_mb.model.errors import ConfigError
from avis_mb.model.kernel import pack_parameters
from avis_mb.model.layout import (BASE_ERROR_BANK, BASE_ERROR_IN, CONTROLLER_BANK, CONTROLLER_IN, CONTROLLER_OUT, FF_WORK,
                                  PARAMETERS, PSI, fekf_block)
from avis_mb.model.parameters import AvisParameters

from controllers.leg_frames import LegFrames

from .scenarios import SCENARIOS, SimulationConfig, run_controller

__all__ = ["EXPORTED_SCENARIOS", "C_FLAGS", "RT_LOG_MAGIC", "RT_LOG_VERSION", "generate", "export_controller",
           "build_library", "build_rt", "read_rt_log", "rt_log_to_runlog", "CController", "add_commands"]

EXPORTED_SCENARIOS = ("passive", "fb", "fb+ff-linear", "fb+ff-nonlinear", "fb+ff-extended", "adaptive")
"""The scenarios whose controller the C library holds (all of them; ``adaptive`` with the linear base gains)."""
EXPORTED_LAWS = ("fekf", "ferls")
"""The adaptation laws of the C library: the block Kalman form and RLS (its Q = 0 case)."""
C_FLAGS = ("-O2", "-std=c99", "-ffp-contract=off", "-fPIC")
"""Compiler flags of the build: optimised, but no fused multiply-add and no value-changing
optimisation (never -ffast-math), so that the C keeps the Python kernels' rounding."""
LIBRARY = "libavis_controller.so"
RT_SOURCE = "avis_rt.c"
SFUN_SOURCE = "avis_sfun.c"
RT_PROGRAM = "avis-rt"
_FILES = ("avis_controller.h", "avis_controller.c")
_FORMS = {None: 0, "linear": 1, "extended": 2, "nonlinear": 3}
_EPS = 1e-20  # the complex step of controllers._ff_kernel (EPS): checked against its Jacobian in the tests


def _template(name: str) -> str:
    return (resources.files("avis_mb.app") / "c_templates" / name).read_text(encoding="utf-8")


def _number(x: float, what: str, infinite: bool = False) -> str:
    x = float(x)
    if infinite and math.isinf(x):  # a missing bound: INFINITY is a constant expression of math.h
        return "INFINITY" if x > 0 else "-INFINITY"
    if not math.isfinite(x):
        raise ConfigError(f"export-controller: {what} is {x}; the C library needs finite numbers")
    text = repr(x)
    return text if ("." in text or "e" in text or "n" in text) else text + ".0"


def _array(name: str, values: Any, what: str, ctype: str = "double", infinite: bool = False) -> str:
    flat = np.ravel(np.asarray(values))
    if flat.size == 0:
        flat = np.zeros(1)
    if ctype == "int":
        items = [str(int(v)) for v in flat]
    else:
        items = [_number(v, f"{what}[{i}]", infinite) for i, v in enumerate(flat)]
    rows = [", ".join(items[i:i + 6]) for i in range(0, len(items), 6)]
    body = ",\n    ".join(rows)
    return f"static const {ctype} {name}[{flat.size}] = {{\n    {body}\n}};"


def _initializer(values: Any, what: str) -> str:
    return "{" + ", ".join(_number(v, f"{what}[{i}]") for i, v in enumerate(np.ravel(values))) + "}"


def _check_config(config: SimulationConfig, source: str) -> None:
    if config.scenario not in SCENARIOS:
        raise ConfigError(f"{source}: [run] scenario = '{config.scenario}' is not a scenario; choose one of "
                          f"{', '.join(SCENARIOS)}")
    if config.scenario == "adaptive" and config.adapt_base and config.adapt_form != "linear":
        raise ConfigError(f"{source}: [adaptation] form = '{config.adapt_form}': the C library adapts the linear "
                          f"base gains W only, not the {config.adapt_form} form's parameters")
    if config.scenario == "adaptive" and config.adapt_law not in EXPORTED_LAWS:
        from controllers.adaptation import LAWS

        what = "is not exported to C" if config.adapt_law in LAWS else f"is not a law ({', '.join(LAWS)})"
        raise ConfigError(f"{source}: [adaptation] law = '{config.adapt_law}' {what}; the C library holds the "
                          f"block Kalman laws {', '.join(EXPORTED_LAWS)}")


def _law_tables(prefix: str, law: Any) -> tuple[list[str], dict[str, int]]:
    """The C tables of a block Kalman law (:class:`controllers.adaptation.FeKFBlock`, FeRLS) and its guard."""
    S, W, pd, forget, step_max, ratio, every = law.block_view()
    m, p = W.shape
    layout = fekf_block(m, p)
    g = law.guards
    t = g.tuning
    at = {k: layout.offset(k) for k in ("W", "W_before", "lo", "hi", "Q", "decay", "W_prior", "pphi", "R", "s")}
    tables = [_array(f"AVIS_{prefix}_LAW0", S, f"{prefix} law state", infinite=True)]
    if pd.size:
        tables.append(_array(f"AVIS_{prefix}_PD", pd, f"{prefix} anti-windup P_d"))
    fields = [m, p, *at.values(), _number(forget, "forgetting"), _number(step_max, "step_max"),
              f"AVIS_{prefix}_PD" if pd.size else "0", _number(ratio, "divergence_ratio"),
              _number(t.trip_share, "trip_share"), _number(t.reset_share, "reset_share"),
              _number(t.recover_p_shrink, "recover_p_shrink"), int(g.divergence_samples), int(g.bound_updates),
              int(bool(g.freeze_outside_bounds)), int(bool(g.recover)), int(t.max_recoveries), f"{int(every)}L"]
    tables.append(f"#define AVIS_{prefix}_LAW_CONST {{{', '.join(str(f) for f in fields)}}}")
    return tables, {"LAW_SIZE": S.size, "MP": m * p, "MPP": m * p * p}


def _adaptation_tables(ctrl: Any) -> tuple[list[str], dict[str, Any]]:
    """The stage and base adaptations' tables and sizes (placeholders of 1 for what the controller has not)."""
    sa, ba = ctrl.stage_adaptation, ctrl.base_adaptation
    sizes: dict[str, Any] = {f"{w}_{k}": 1 for w in "SB" for k in ("LAW_SIZE", "MP", "MPP", "RING", "BANK_X",
                                                                    "BANK_WK")}
    sizes.update(B_BANK_U=1, B_BANK_Y=1, STAGE_ADAPT=int(sa is not None), BASE_ADAPT=int(ba is not None))
    tables = [f"#define AVIS_ADAPT_FROM {_number(ctrl.adapt_from_s, 'adapt_from_s')}  /* adaptation from t >= this [s] */"]
    for which, adaptation in (("stage", sa), ("base", ba)):
        if adaptation is not None and not hasattr(adaptation.law, "block_view"):
            raise ConfigError(f"export-controller: the {which} adaptation's law {type(adaptation.law).__name__} "
                              f"is not a block Kalman law; the C library holds {', '.join(EXPORTED_LAWS)}")
    if sa is not None:
        fb, th_used, P, T, X, wk, _u, _y, _ef = sa.block_view()
        law, law_sizes = _law_tables("S", sa.law)
        tables += law + [
            _array("AVIS_S_BANK_P", P, "stage adaptation bank P"),
            _array("AVIS_S_BANK_T", T, "stage adaptation bank T", ctype="int"),
            _array("AVIS_S_BANK_X0", X, "stage adaptation bank X"),
            _array("AVIS_S_TH0", th_used, "stage theta ring"),
            f"#define AVIS_S_BANK_BLOCKS {T.shape[0]}",
            f"#define AVIS_S_MODIFIED {int(sa.modified)}  /* 1: the modified error (current theta), 0: the plain (3.46) */"]
        sizes.update({f"S_{k}": v for k, v in law_sizes.items()})
        sizes.update(S_RING=fb.size, S_BANK_X=max(X.size, 1), S_BANK_WK=max(wk.size, 1))
    if ba is not None:
        fview, _W, scale, _phis, _on, _over, n_over = ba.block_view()
        P, T, X, wk, u, y, ring, kdm, mode_axes, vmap, _ms, _ef = fview
        law, law_sizes = _law_tables("B", ba.law)
        rel = ba.drift_stationary_rel
        anchor = math.isfinite(rel) and getattr(ba.law, "P_d", None) is None
        tables += law + [
            _array("AVIS_B_BANK_P", P, "base error bank P"),
            _array("AVIS_B_BANK_T", T, "base error bank T", ctype="int"),
            _array("AVIS_B_BANK_X0", X, "base error bank X"),
            _array("AVIS_B_KDM", kdm, "[K D M]"),
            _array("AVIS_B_MODE_AXES", mode_axes, "local-mode axes", ctype="int"),
            _array("AVIS_B_VMAP", vmap, "voltage map"),
            _array("AVIS_B_SCALE", scale, "column scales"),
            f"#define AVIS_B_BANK_BLOCKS {T.shape[0]}",
            f"#define AVIS_B_N_MODES {mode_axes.size}",
            f"#define AVIS_N_KDM {kdm.shape[1]}",
            f"#define AVIS_B_VLIMIT {_number(ba.filter.v_limit, 'v_limit')}  /* the amplifiers' limit [V] */",
            f"#define AVIS_B_N_OVER {int(n_over)}L  /* samples over the limit that trip the law */",
            f"#define AVIS_B_ALPHA0 {_number(ba.filter.mean_square_alpha, 'mean_square_alpha')}",
            f"#define AVIS_B_P0_VOLTAGE {_number(ba.p0_voltage, 'p0_voltage')}  /* switch-on limit [V] */",
            f"#define AVIS_B_ANCHOR {int(anchor)}",
            f"#define AVIS_B_DRIFT_REL {_number(rel if anchor else 0.0, 'drift_stationary_rel')}",
            f"#define AVIS_BU_ACC {BASE_ERROR_IN.offset('base_acc')}",
            f"#define AVIS_BU_V {BASE_ERROR_IN.offset('voltage')}",
            f"#define AVIS_BY_KDM {BASE_ERROR_BANK.offset('kdm')}",
            f"#define AVIS_BY_NV {BASE_ERROR_BANK.offset('filtered_voltage')}",
            f"#define AVIS_BY_REG {BASE_ERROR_BANK.size}"]
        sizes.update({f"B_{k}": v for k, v in law_sizes.items()})
        sizes.update(B_RING=ring.shape[0], B_BANK_X=max(X.size, 1), B_BANK_WK=max(wk.size, 1), B_BANK_U=u.size,
                     B_BANK_Y=y.size)
        if ring.shape[1] != 6 + PSI.size:
            raise ConfigError(f"export-controller: the base adaptation's regressor has {ring.shape[1] - 6} entries, "
                              f"the C library {PSI.size}")
    return tables, sizes


def generate(config: SimulationConfig, controller_params: AvisParameters | None = None,
             source: str = "<configuration>") -> dict[str, str]:
    """The C library of the configured controller: file name -> text.

    Parameters
    ----------
    config : SimulationConfig
        The run's scenario, reference, tunings and floor prediction (what the controller reads).
    controller_params : AvisParameters, optional
        The controller's parameter set (default nominal, as :func:`avis_mb.app.scenarios.build_controller`).
    source : str
        Where the configuration came from, for messages and the files' header.

    Returns
    -------
    dict
        ``avis_controller.h``, ``avis_controller.c``, ``avis_rt.c``, ``avis_sfun.c``, ``Makefile``,
        ``README.txt``.

    Raises
    ------
    ConfigError
        A configuration the C library does not hold (the FeLMS law, form adaptation), or a non-finite
        number in the controller.
    """
    _check_config(config, source)
    outer = run_controller(config, controller_params)
    frames = outer if isinstance(outer, LegFrames) else None
    ctrl = outer.inner if frames is not None else outer
    view = ctrl.block_view()
    P, T, X, wk, u, y = view["bank"]
    form = ctrl.base_ff_form
    lead_ff, lag_err = view["offsets_s"]
    tables = [
        f"#define AVIS_FORM_NONE 0\n#define AVIS_FORM_LINEAR 1\n#define AVIS_FORM_EXTENDED 2\n#define AVIS_FORM_NONLINEAR 3",
        f"#define AVIS_FORM {_FORMS[form]}",
        f"#define AVIS_MODE {int(view['mode'])}  /* 1 skyhook, 2 W psi, 4 stage feedforward, 8 nonlinear form */",
        f"#define AVIS_LEAD {_number(view['lead_s'], 'lead_s')}  /* floor prediction [s] */",
        f"#define AVIS_REF_LEAD {_number(lead_ff, 'reference lead')}  /* reference for the feedforward: t + this [s] */",
        f"#define AVIS_REF_LAG {_number(lag_err, 'reference lag')}  /* reference for the error: t + this [s] */",
        f"#define AVIS_EPS {_number(_EPS, 'EPS')}  /* complex step */",
    ]
    offsets = {"U_ERR": CONTROLLER_IN.offset("error"), "U_BASE": CONTROLLER_IN.offset("base_acc"),
               "U_FLOOR": CONTROLLER_IN.offset("floor_acc")}
    offsets.update({f"Y_{k}": CONTROLLER_BANK.offset(n) for k, n in
                    (("PID", "pid"), ("VEL", "velocity"), ("FV", "floor_v"), ("FQ", "floor_q"), ("BV", "base_v"),
                     ("BQ", "base_q"))})
    offsets.update({f"O_{k}": CONTROLLER_OUT.offset(n) for k, n in
                    (("V", "volts"), ("I", "stage_current"), ("PID", "pid_current"), ("PSI", "psi"),
                     ("NL", "nonlinear_ff"))})
    offsets.update({f"P_{k}": PSI.offset(n) for k, n in
                    (("A", "a_f"), ("V", "v_f"), ("Q", "q_f"), ("R3", "r3"), ("R2", "r2"), ("R1", "r1"),
                     ("R0", "r0"))})
    offsets.update({f"FW_{n.upper()}": FF_WORK.offset(n) for n in ("q", "v", "a", "M", "h", "w")})
    offsets.update({f"PAR_{n.upper()}": PARAMETERS.offset(n) for n in ("masses", "inertias", "offsets")})
    tables += [f"#define AVIS_{k} {v}" for k, v in offsets.items()]
    tables += [
        _array("AVIS_BANK_P", P, "filter bank P"),
        _array("AVIS_BANK_T", T, "filter bank T", ctype="int"),
        _array("AVIS_BANK_X0", X, "filter bank X"),
        _array("AVIS_W0", view["W"], "W"),
        _array("AVIS_GAIN_V", view["gain_v"], "skyhook gains"),
        _array("AVIS_THETA0", view["theta"], "stage theta"),
        _array("AVIS_REF", ctrl.reference.kernel_params, "reference"),
    ]
    if form == "nonlinear":
        P_ff, g_ff, _cw, _rw = view["nonlinear"]
        tables += [_array("AVIS_FF_P", P_ff, "nonlinear feedforward P"),
                   _array("AVIS_FF_G", g_ff, "nonlinear feedforward gains")]
    elif form == "extended":
        ff = ctrl.base_ff
        vcm, theta = ff.params.vcm, ff.theta
        tables += [_array("AVIS_FF_P", pack_parameters(ff.model, ff.params.io.fs_hz), "extended feedforward P"),
                   _array("AVIS_EXT_JR0", ff.J[:, 18:21], "extended J"),
                   f"#define AVIS_EXT_K {_initializer(theta[10:16], 'k_s')}",
                   f"#define AVIS_EXT_D {_initializer(theta[16:22], 'd_s')}",
                   f"#define AVIS_EXT_R {_number(vcm.resistance, 'vcm.resistance')}",
                   f"#define AVIS_EXT_L {_number(vcm.inductance, 'vcm.inductance')}",
                   f"#define AVIS_EXT_KF {_number(vcm.force_constant, 'vcm.force_constant')}",
                   f"#define AVIS_EXT_EVERY {int(ff.relinearize_every)}L"]
    adapt_tables, adapt_sizes = _adaptation_tables(ctrl)
    tables += adapt_tables
    if frames is not None:
        floor_to_axes, base_to_axes, axes_to_legs = frames.block_view()[:3]
        tables += [_array("AVIS_FLOOR_TO_AXES", floor_to_axes, "floor readings to axes"),
                   _array("AVIS_BASE_TO_AXES", base_to_axes, "base readings to axes"),
                   _array("AVIS_AXES_TO_LEGS", axes_to_legs, "axis voltages to legs")]
    text = "\n".join(tables)
    digest = hashlib.sha256(text.encode()).hexdigest()
    description = (f"Scenario {config.scenario} from {source}; digest of the numbers {digest[:16]}; "
                   f"{ctrl.fs_hz:g} Hz.")
    sizes = {"N_BANK_P": P.size, "N_BANK_BLOCKS": T.shape[0], "N_BANK_X": max(X.size, 1), "N_BANK_WK": max(wk.size, 1),
             "N_BANK_U": u.size, "N_BANK_Y": y.size, "N_OUT": CONTROLLER_OUT.size, "N_PSI": PSI.size,
             "FF_WORK": FF_WORK.size, "SCENARIO": config.scenario, "FS_HZ": _number(ctrl.fs_hz, "fs_hz"),
             "DIGEST": digest, "DESCRIPTION": description, "LEGS": int(frames is not None), **adapt_sizes}

    def fill(t: str) -> str:
        for key, value in sizes.items():
            t = t.replace(f"@{key}@", str(value))
        return t

    header = fill(_template("avis_controller.h"))
    body = fill(_template("avis_controller.c")).replace("/*@TABLES@*/", text)
    rt = fill(_template(RT_SOURCE))
    sfun = fill(_template(SFUN_SOURCE))
    flags = " ".join(C_FLAGS)
    makefile = (f"# avis export-controller: {config.scenario} ({source})\n"
                f"# Keep -ffp-contract=off and never add -ffast-math: the library then computes the Python\n"
                f"# controller's commands to the last bit.\n"
                f"CC ?= cc\nCFLAGS ?= -O2\nAVIS_CFLAGS = -std=c99 -ffp-contract=off -fPIC\n\n"
                f"all: {LIBRARY} avis_controller.o {RT_PROGRAM}\n\n"
                f"{LIBRARY}: avis_controller.c avis_controller.h\n"
                f"\t$(CC) $(CFLAGS) $(AVIS_CFLAGS) -shared -o $@ avis_controller.c -lm\n\n"
                f"avis_controller.o: avis_controller.c avis_controller.h\n"
                f"\t$(CC) $(CFLAGS) $(AVIS_CFLAGS) -c -o $@ avis_controller.c\n\n"
                f"{RT_PROGRAM}: {RT_SOURCE} avis_controller.c avis_controller.h\n"
                f"\t$(CC) $(CFLAGS) $(AVIS_CFLAGS) -o $@ {RT_SOURCE} avis_controller.c -lm\n\n"
                f"clean:\n\trm -f {LIBRARY} avis_controller.o {RT_PROGRAM}\n\n.PHONY: all clean\n")
    frame = ("along the legs (the floor's and base's sensors, leg voltages out: the library turns them into "
             "the base's axes and back with the nominal leg geometry)" if frames is not None else
             "in the axes x y z theta_x theta_y theta_z")
    adapt = ("; the adaptations update from time >= "
             f"{ctrl.adapt_from_s:g} s (avis_adaptation, avis_guard_event report them)"
             if ctrl.stage_adaptation is not None or ctrl.base_adaptation is not None else "")
    readme = f"""The AVIS controller of {source}, scenario {config.scenario}, as C99 (written by avis export-controller).

Files
  avis_controller.h   the API and the state struct (fixed-size arrays, no allocation)
  avis_controller.c   the kernels and the generated numbers (digest {digest[:16]})
  {RT_SOURCE}           avis-rt: this controller against a target over the AVIS UDP protocol v1, paced
  {SFUN_SOURCE}         the controller as a Simulink S-function block (dSPACE, Speedgoat through Simulink Coder)
  Makefile            `make` builds {LIBRARY}, avis_controller.o and {RT_PROGRAM}

Build
  cc {flags} -shared -o {LIBRARY} avis_controller.c -lm
  cc -O2 -std=c99 -ffp-contract=off -o {RT_PROGRAM} {RT_SOURCE} avis_controller.c -lm

Run against a target (or `avis plant-server`), 5 s at {ctrl.fs_hz:g} Hz, logged
  ./{RT_PROGRAM} --host 127.0.0.1 --port 7300 --seconds 5 --log rt.bin [--fifo 80 --cpu 1] [--spin]
  avis rt-log convert rt.bin --out run.h5     (the run-log format of avis)
  ./{RT_PROGRAM} --help; ./{RT_PROGRAM} --bench 100000 (the cost of avis_step, no network)
  (or compile avis_controller.c into your real-time model; keep -ffp-contract=off, no -ffast-math)

Simulink (dSPACE MicroLabBox/SCALEXIO, Speedgoat)
  mex CFLAGS='$CFLAGS -std=c99 -ffp-contract=off' {SFUN_SOURCE} avis_controller.c
  an S-Function block "avis_sfun" at 1/{ctrl.fs_hz:g} s: inputs floor_acc [6], base_acc [6], stage_position;
  outputs base_voltage [6], stage_current, good; add avis_controller.c to the block's sources for the
  target build (Simulink Coder); see the comment at the top of {SFUN_SOURCE}

Use, once per sample at {ctrl.fs_hz:g} Hz
  avis_state s; avis_init(&s);
  avis_measurement m;  /* floor_acc[6], base_acc[6] [m/s^2, rad/s^2], stage_position [m], time [s] */
  avis_command c;      /* base_voltage[6] [V], stage_current [A] */
  avis_step(&s, &m, &c);   /* returns 0 for a bad (NaN/Inf) sample: c is then the previous command */
  avis_parameters(&s, theta, W);   /* stage feedforward theta (3) and base gains on psi W (6 x 22) */
  avis_adaptation(&s, AVIS_BASE, &status);   /* updates, recoveries, frozen ... of an adaptation */

The measurement is the controller's view after the ADC delay, {frame}; `time` is the sample's
time, at which the stage reference (jerk square wave) is evaluated with the controller's known
delays{adapt}.  The per-sample path calls sin and cos (nonlinear and extended forms) and sqrt
(the base adaptation's switch-on) of libm, and memcpy for the adaptations' checkpoints.
"""
    return {"avis_controller.h": header, "avis_controller.c": body, RT_SOURCE: rt, SFUN_SOURCE: sfun,
            "Makefile": makefile, "README.txt": readme}


def export_controller(config_path: str | Path, out_dir: str | Path) -> list[Path]:
    """Write the C library of the controller a run configuration describes into a new folder.

    Parameters
    ----------
    config_path : str or Path
        A run configuration (TOML, :mod:`avis_mb.app.run_config`).
    out_dir : str or Path
        The folder: created if missing; refused if it holds anything.

    Returns
    -------
    list of Path
        The files written.

    Raises
    ------
    ConfigError
        A folder that is not empty or is a file, a configuration the library does not hold.
    avis_mb.model.errors.AvisError
        A configuration that cannot be read (naming file and key).
    """
    from .run_config import read_run_config

    config_path, out = Path(config_path), Path(out_dir)
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise ConfigError(f"--out {out}: {'is a file' if not out.is_dir() else 'is not empty'}; "
                          f"export-controller writes into a new or empty folder")
    spec = read_run_config(config_path)
    _plant, controller_params = spec.parameters()
    files = generate(spec.config, controller_params, source=str(config_path))
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for name, text in files.items():
        path = out / name
        path.write_text(text, encoding="utf-8")
        written.append(path)
    return written


def build_library(folder: str | Path, cc: str | None = None, extra_flags: tuple[str, ...] = ()) -> Path:
    """Compile the library in ``folder`` with the system C compiler into a shared object.

    Parameters
    ----------
    folder : str or Path
        A folder written by :func:`export_controller` (or the files of :func:`generate`).
    cc : str, optional
        The compiler (default ``cc``, else ``gcc``).
    extra_flags : tuple of str
        More flags (e.g. ``("-Wall", "-Wextra", "-Werror")``).

    Returns
    -------
    Path
        ``folder/libavis_controller.so``.

    Raises
    ------
    ConfigError
        No C compiler found, or the compilation failed (its messages in the error).
    """
    folder = Path(folder)
    out = folder / LIBRARY
    _compile([_compiler(cc), *C_FLAGS, *extra_flags, "-shared", "-o", str(out), str(folder / "avis_controller.c"),
              "-lm"])
    return out


def _compiler(cc: str | None) -> str:
    """The C compiler: ``cc`` if given, else ``cc`` or ``gcc`` on PATH."""
    cc = cc or shutil.which("cc") or shutil.which("gcc")
    if not cc:
        raise ConfigError("no C compiler: neither cc nor gcc is on PATH")
    return cc


def _compile(cmd: list[str]) -> None:
    """Run a compiler command; its messages in a ConfigError when it fails."""
    done = subprocess.run(cmd, capture_output=True, text=True)
    if done.returncode != 0:
        raise ConfigError(f"{shlex.join(cmd)} failed:\n{done.stderr.strip()}")


def build_rt(folder: str | Path, cc: str | None = None, extra_flags: tuple[str, ...] = ()) -> Path:
    """Compile ``avis-rt`` (``avis_rt.c`` with the library) in ``folder`` with the system C compiler.

    Parameters
    ----------
    folder : str or Path
        A folder written by :func:`export_controller`.
    cc : str, optional
        The compiler (default ``cc``, else ``gcc``).
    extra_flags : tuple of str
        More flags (e.g. ``("-Wall", "-Wextra", "-Werror")``).

    Returns
    -------
    Path
        ``folder/avis-rt``, an executable.

    Raises
    ------
    ConfigError
        No C compiler found, or the compilation failed (its messages in the error).
    """
    folder = Path(folder)
    out = folder / RT_PROGRAM
    flags = tuple(f for f in C_FLAGS if f != "-fPIC")
    _compile([_compiler(cc), *flags, *extra_flags, "-o", str(out), str(folder / RT_SOURCE),
              str(folder / "avis_controller.c"), "-lm"])
    return out


RT_LOG_MAGIC = b"AVISRTLG"
"""The first 8 bytes of an ``avis-rt --log`` file."""
RT_LOG_VERSION = 1
"""The version of that file's layout this module reads."""
_RT_HEAD = struct.Struct("<8sIIdQI")


def read_rt_log(path: str | Path) -> dict[str, Any]:
    """Read an ``avis-rt --log`` file into numpy arrays.

    The file, little-endian: magic ``b"AVISRTLG"``, uint32 version (1), uint32 column count C,
    float64 rate [Hz], uint64 row count N, uint32 length L of the column names, L bytes of names
    (ASCII, comma separated, a vector channel as ``name.i``), then N rows of C float64.

    Parameters
    ----------
    path : str or Path
        The file.

    Returns
    -------
    dict
        ``fs_hz`` (the loop's rate [Hz]), ``n_samples`` (int), ``columns`` (the names) and one
        array per channel: ``t`` [s], ``a_f_meas`` and ``a_i_meas`` (N, 6) [m/s^2, rad/s^2],
        ``x_m_meas`` [m], ``u_base`` (N, 6) [V], ``u_stage`` [A], ``bad_sample`` (0/1),
        ``start_late`` (start minus due time [s]) and ``round_trip`` (command sent to measurement
        received [s], NaN for sample 0).

    Raises
    ------
    ConfigError
        A file that cannot be read, is not such a log (magic), has another version, or whose size
        does not match its header.
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read the avis-rt log ({exc.strerror})") from None
    if len(data) < _RT_HEAD.size or data[:8] != RT_LOG_MAGIC:
        raise ConfigError(f"{path}: not an avis-rt log (no {RT_LOG_MAGIC!r} at the start)")
    _magic, version, ncols, rate, nrows, nlen = _RT_HEAD.unpack_from(data)
    if version != RT_LOG_VERSION:
        raise ConfigError(f"{path}: avis-rt log version {version}; this avis reads version {RT_LOG_VERSION}")
    body = _RT_HEAD.size + nlen
    if len(data) != body + 8 * ncols * nrows:
        raise ConfigError(f"{path}: {len(data)} bytes, the header says {body + 8 * ncols * nrows} "
                          f"({nrows} rows of {ncols} columns): truncated or not an avis-rt log")
    names = data[_RT_HEAD.size:body].decode("ascii").split(",")
    if len(names) != ncols:
        raise ConfigError(f"{path}: {len(names)} column names for {ncols} columns")
    rows = np.frombuffer(data, dtype="<f8", count=ncols * nrows, offset=body).reshape(nrows, ncols).astype(float)
    out: dict[str, Any] = {"fs_hz": float(rate), "n_samples": int(nrows), "columns": names}
    groups: dict[str, list[int]] = {}
    for i, name in enumerate(names):
        groups.setdefault(name.split(".")[0], []).append(i)
    for name, cols in groups.items():
        out[name] = rows[:, cols] if "." in names[cols[0]] else rows[:, cols[0]]
    return out


def rt_log_to_runlog(path: str | Path, out: str | Path, metadata: dict[str, Any] | None = None) -> Path:
    """Convert an ``avis-rt --log`` file into the run-log format (:class:`avis_mb.io.runlog.RunLog`).

    Written: ``t``, ``a_i_meas``, ``a_f_meas``, ``x_m_meas``, ``u_base``, ``u_stage`` and
    ``bad_sample``; the channels avis-rt does not know (true signals, reference, theta) are NaN.
    The file's attributes: ``fs_hz`` (the avis-rt rate), ``source = "avis-rt"``, ``avis_rt_log``
    (the path) and ``metadata``.

    Parameters
    ----------
    path : str or Path
        The avis-rt log.
    out : str or Path
        The HDF5 run log to write (overwritten).
    metadata : dict, optional
        More file attributes (e.g. ``scenario``, ``seed``).

    Returns
    -------
    Path
        ``out``.

    Raises
    ------
    ConfigError
        An unreadable avis-rt log (see :func:`read_rt_log`).
    """
    from avis_mb.io.runlog import COLUMNS, RunLog

    log = read_rt_log(path)
    attrs = {"fs_hz": log["fs_hz"], "source": "avis-rt", "avis_rt_log": str(path), **(metadata or {})}
    channels = ("t", "a_i_meas", "a_f_meas", "x_m_meas", "u_base", "u_stage", "bad_sample")
    run = RunLog(Path(out), attrs)
    try:
        for k in range(log["n_samples"]):
            row = run.row()
            for name in channels:
                row[COLUMNS[name]] = log[name][k]
            run.commit()
    except BaseException:
        run.close(complete=False)
        raise
    run.close(complete=True, samples_run=log["n_samples"])
    return Path(out)


class _Measurement(ctypes.Structure):
    _fields_ = [("floor_acc", ctypes.c_double * 6), ("base_acc", ctypes.c_double * 6),
                ("stage_position", ctypes.c_double), ("time", ctypes.c_double), ("sample", ctypes.c_long)]


class _Command(ctypes.Structure):
    _fields_ = [("base_voltage", ctypes.c_double * 6), ("stage_current", ctypes.c_double)]


class _Event(ctypes.Structure):
    _fields_ = [("sample", ctypes.c_long), ("update", ctypes.c_long), ("cause", ctypes.c_int),
                ("count", ctypes.c_int), ("action", ctypes.c_int), ("checkpoint", ctypes.c_long)]


class _Status(ctypes.Structure):
    _fields_ = [("updates", ctypes.c_long), ("skipped", ctypes.c_long), ("recoveries", ctypes.c_long),
                ("events", ctypes.c_long), ("frozen", ctypes.c_int), ("cause", ctypes.c_int)]


CAUSES = {1: "divergence", 2: "bounds", 3: "non-finite", 4: "voltage"}
"""The guard's causes (``AVIS_CAUSE_*`` of the header)."""
ACTIONS = {1: "recovered", 2: "held at the checkpoint", 3: "held before the alarm"}
"""What the guard did (``AVIS_ACTION_*``)."""
_WHICH = {"stage": 0, "base": 1}


class CController:
    """A compiled controller library (:func:`build_library`) through :mod:`ctypes`.

    Parameters
    ----------
    library : str or Path
        The shared object.

    Attributes
    ----------
    scenario, digest : str
        What the library says it holds (``avis_scenario()``, ``avis_digest()``).
    """

    def __init__(self, library: str | Path) -> None:
        lib = ctypes.CDLL(str(library))
        lib.avis_state_size.restype = ctypes.c_ulong
        lib.avis_step.restype = ctypes.c_int
        lib.avis_bad_samples.restype = ctypes.c_long
        lib.avis_scenario.restype = ctypes.c_char_p
        lib.avis_digest.restype = ctypes.c_char_p
        lib.avis_guard_event.argtypes = (ctypes.c_void_p, ctypes.c_int, ctypes.c_long, ctypes.c_void_p)
        lib.avis_adaptation.argtypes = (ctypes.c_void_p, ctypes.c_int, ctypes.c_void_p)
        self._lib = lib
        self._state = ctypes.create_string_buffer(int(lib.avis_state_size()))
        self._m, self._c = _Measurement(), _Command()
        self._m_ref, self._c_ref = ctypes.byref(self._m), ctypes.byref(self._c)
        self.scenario = lib.avis_scenario().decode()
        self.digest = lib.avis_digest().decode()
        lib.avis_init(self._state)

    def reset(self) -> None:
        """Back to the state before the first sample (``avis_reset``)."""
        self._lib.avis_reset(self._state)

    def step(self, floor_acc, base_acc, stage_position: float, time: float, sample: int = 0) -> tuple[np.ndarray, float, bool]:
        """One sample (``avis_step``).

        Parameters
        ----------
        floor_acc, base_acc : array_like, shape (6,)
            Floor and base accelerometers [m/s^2, rad/s^2].
        stage_position : float
            Stage encoder [m].
        time : float
            The sample's time [s].
        sample : int
            Sample counter.

        Returns
        -------
        (ndarray, float, bool)
            Base voltages [V] (6, a new array), stage current [A], and whether the sample was good.
        """
        m = self._m
        m.floor_acc[:] = [float(v) for v in floor_acc]
        m.base_acc[:] = [float(v) for v in base_acc]
        m.stage_position, m.time, m.sample = float(stage_position), float(time), int(sample)
        ok = self._lib.avis_step(self._state, self._m_ref, self._c_ref)
        return np.array(self._c.base_voltage[:]), float(self._c.stage_current), bool(ok)

    def step_many(self, floor_acc: np.ndarray, base_acc: np.ndarray, stage_position: np.ndarray,
                  time: np.ndarray) -> np.ndarray:
        """Samples one after the other; the commands (N, 7): base voltages [V] and stage current [A].

        Parameters
        ----------
        floor_acc, base_acc : ndarray, shape (N, 6)
            Floor and base accelerometers [m/s^2, rad/s^2].
        stage_position, time : ndarray, shape (N,)
            Stage encoder [m] and the samples' times [s].

        Returns
        -------
        ndarray, shape (N, 7)
        """
        out = np.empty((len(time), 7))
        for k in range(len(time)):
            v, i, _ok = self.step(floor_acc[k], base_acc[k], stage_position[k], time[k], k)
            out[k, :6], out[k, 6] = v, i
        return out

    def parameters(self) -> tuple[np.ndarray, np.ndarray]:
        """The parameters in use (``avis_parameters``).

        Returns
        -------
        (ndarray, ndarray)
            Stage feedforward theta (3,) and the base gains on psi W (6, 22).
        """
        theta, W = (ctypes.c_double * 3)(), (ctypes.c_double * 132)()
        self._lib.avis_parameters(self._state, theta, W)
        return np.array(theta[:]), np.array(W[:]).reshape(6, 22)

    def set_parameters(self, theta: np.ndarray | None = None, W: np.ndarray | None = None) -> None:
        """Replace the parameters in use (``avis_set_parameters``; an adaptation goes on from them).

        Parameters
        ----------
        theta : ndarray, shape (3,), optional
            Stage feedforward [A s^2/m, A s/m, A/m].
        W : ndarray, shape (6, 22), optional
            Base gains on psi [V per unit].
        """
        t = None if theta is None else (ctypes.c_double * 3)(*np.asarray(theta, dtype=float).ravel())
        w = None if W is None else (ctypes.c_double * 132)(*np.asarray(W, dtype=float).ravel())
        self._lib.avis_set_parameters(self._state, t, w)

    def adaptation(self, which: str) -> dict[str, Any] | None:
        """An adaptation's counters (``avis_adaptation``), or None if the library has none.

        Parameters
        ----------
        which : str
            "stage" or "base".

        Returns
        -------
        dict or None
            ``updates``, ``skipped``, ``recoveries``, ``events`` (count), ``frozen`` and the ``cause``
            of a freeze (:data:`CAUSES`, "" while adapting).
        """
        st = _Status()
        if not self._lib.avis_adaptation(self._state, _WHICH[which], ctypes.byref(st)):
            return None
        return {"updates": st.updates, "skipped": st.skipped, "recoveries": st.recoveries, "events": st.events,
                "frozen": bool(st.frozen), "cause": CAUSES.get(st.cause, "")}

    def guard_events(self, which: str, fs_hz: float) -> list[dict[str, Any]]:
        """The guard events the library keeps (the last ``AVIS_N_EVENTS``), oldest first.

        Parameters
        ----------
        which : str
            "stage" or "base".
        fs_hz : float
            The sample rate, for the events' times.

        Returns
        -------
        list of dict
            ``t_s`` (the adaptation's samples / fs [s]), ``update``, ``cause``, ``count``, ``action``
            and the restored ``checkpoint``'s update (-1: none).
        """
        status = self.adaptation(which)
        out, ev = [], _Event()
        for i in range(status["events"] if status else 0):
            if self._lib.avis_guard_event(self._state, _WHICH[which], i, ctypes.byref(ev)):
                out.append({"t_s": ev.sample / fs_hz, "update": ev.update, "cause": CAUSES.get(ev.cause, "?"),
                            "count": ev.count, "action": ACTIONS.get(ev.action, "?"), "checkpoint": ev.checkpoint})
        return out

    @property
    def bad_samples(self) -> int:
        """Bad samples so far (``avis_bad_samples``)."""
        return int(self._lib.avis_bad_samples(self._state))


def _cmd_export_controller(args: argparse.Namespace) -> int:
    written = export_controller(args.config, args.out)
    for path in written:
        print(path)
    if args.build:
        print(build_library(args.out))
        print(build_rt(args.out))
    return 0


def _cmd_rt_log(args: argparse.Namespace) -> int:
    print(rt_log_to_runlog(args.file, args.out))
    return 0


def add_commands(sub: Any) -> None:
    """Register ``avis export-controller --config FILE --out DIR [--build]`` and ``avis rt-log convert FILE --out RUN.h5``.

    Parameters
    ----------
    sub : argparse._SubParsersAction
        The subparsers of the ``avis`` parser; the command's handler is set as ``func``.
    """
    p = sub.add_parser("export-controller", help="write the configured controller as a C99 library (DIR: .c, .h, "
                                                 "Makefile, README.txt)",
                       description="Write the controller of a run configuration (scenario, tunings, parameters) as "
                                   "a self-contained C99 library that computes the Python controller's commands "
                                   f"sample for sample. Scenarios: {', '.join(EXPORTED_SCENARIOS)} (ideal plant).")
    p.add_argument("--config", type=Path, required=True, metavar="FILE", help="the run configuration (TOML)")
    p.add_argument("--out", type=Path, required=True, metavar="DIR", help="a new or empty folder")
    p.add_argument("--build", action="store_true", help=f"also compile {LIBRARY} and {RT_PROGRAM} (the paced UDP "
                                                          f"loop) with the system C compiler")
    p.set_defaults(func=_cmd_export_controller)
    q = sub.add_parser("rt-log", help="convert an avis-rt log (binary) into a run log (HDF5)",
                       description="avis-rt (written by export-controller) logs its run as a binary file; "
                                   "`avis rt-log convert FILE --out run.h5` writes it in the run-log format.")
    qsub = q.add_subparsers(dest="rt_log_command", required=True, metavar="convert")
    c = qsub.add_parser("convert", help="write the log as a run log (HDF5)")
    c.add_argument("file", type=Path, metavar="FILE", help="the avis-rt --log file")
    c.add_argument("--out", type=Path, required=True, metavar="RUN.h5", help="the run log to write (overwritten)")
    c.set_defaults(func=_cmd_rt_log)
