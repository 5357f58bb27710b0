"""The ``avis`` command line.

``avis simulate``      run a closed-loop scenario at 9 kHz (or from a ``--config`` file), write its log and summary;
``avis control``       run a scenario's controller against a target over UDP (plant server or real-time target);
``avis config show``   print a run configuration: the resolved one, or the one a log stores;
``avis identify``      identify the secondary paths of the simulated plant (multisines, FRFs, fits);
``avis view``          replay a run log or run one live in a browser (meshcat);
``avis plant-server``  serve the simulated plant over the UDP protocol, a stand-in for the target;
``avis export``        write a run log as MATLAB .mat, CSV or Parquet;
``avis plot``          draw the chapter-4 figures of saved run logs;
``avis compare``       overlay runs and tabulate the harmonics with their reductions;
``avis export-lti``    write the plant, controllers and closed loops as state spaces to a MATLAB .mat file;
``avis export-controller``  write the configured controller as a C99 library, checked against Python sample for sample;
``avis study run``     run a study file's runs (scenarios x plants x seeds x drawn parameters) on Dask, resumably;
``avis study report``  report on a study: distributions, Spearman sensitivities, the worst runs and how to rerun them;
``avis check``         cross-check the equations of motion and print the derived (3.11);
``avis urdf``          write the URDF from a parameter set.

An error in what was given (a parameter, a file, an option: an avis_mb.AvisError) prints one
line, "avis: error: <message>", on standard error and exits with status 2 (1 for a log that
cannot be written: a full disk, a read-only folder); any other exception is a fault of the
program and keeps its traceback.  ``avis simulate`` stopped by SIGINT or SIGTERM keeps its rows
and summary and exits with 130 or 143.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

from avis_mb.model.coordinates import AXES
from avis_mb.model.errors import AvisError, ConfigError
from avis_mb.model.multibody import DEFAULT_URDF, AvisModel
from avis_mb.model.parameters import NOMINAL_PATH, ParameterError, load_parameters
from avis_mb.model.urdf import urdf_from_parameters
from controllers.tuning import LAW, NOISE_SHAPING, STAGE_ADAPTATION

__all__ = ["main"]


def _parse_value(text: str) -> object:
    import tomllib

    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def parse_changes(pairs: list[str], option: str = "--param") -> dict[str, object]:
    """Parameter changes from ``key=value`` command-line pairs.

    Parameters
    ----------
    pairs : list of str
        Each ``dotted.key=value``; the value is read as a TOML value (number, string, array).
    option : str, optional
        The command-line option they came from, for the error message.

    Returns
    -------
    dict
        Dotted key -> value, for :meth:`avis_mb.model.AvisParameters.with_values`.

    Raises
    ------
    ParameterError
        A pair without ``=``.
    """
    out: dict[str, object] = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep:
            raise ParameterError(f"{option} '{pair}': expected key=value, e.g. stage.mass=0.2")
        out[key.strip()] = _parse_value(value.strip())
    return out


def _model(args: argparse.Namespace) -> AvisModel:
    params = load_parameters(args.params, parse_changes(args.param))
    urdf = args.urdf
    if urdf is None and args.params == NOMINAL_PATH and not args.param:
        urdf = DEFAULT_URDF
    return AvisModel(params, urdf)


def _cmd_check(args: argparse.Namespace) -> int:
    from avis_mb.derivation.check import cross_check, feedforward_equations, format_table

    if args.n < 1:
        raise ConfigError(f"--n: the number of random states must be >= 1, got {args.n}")
    model = _model(args)
    limit = model.params.suspension.tilt_limit
    if not 0 <= args.tilt <= limit:
        raise ConfigError(f"--tilt {args.tilt:g} rad: must lie in [0, suspension.tilt_limit = {limit:g} rad] of "
                          f"{model.params.source} (the model is not checked beyond it)")
    print(f"avis model: URDF {model.urdf_source}, parameters {model.params.source}")
    freqs = model.natural_frequencies()
    print("Natural frequencies of the 8 dynamic coordinates at rest [Hz]: "
          + ", ".join(f"{f:.2f}" for f in freqs))
    print()
    rows = cross_check(model, n=args.n, seed=args.seed, tilt=args.tilt)
    print(format_table(rows, args.n, args.tilt))
    print()
    print(feedforward_equations(model.params))
    failed = [r for r in rows if not r.ok]
    print()
    print(f"{len(rows) - len(failed)} of {len(rows)} cross-checks within tolerance.")
    return 1 if failed else 0


def _cmd_simulate(args: argparse.Namespace) -> int:
    from avis_mb.app.scenarios import simulate

    spec = _spec(args)
    config = spec.config
    config.validate()
    plant_params, controller_params = spec.parameters()
    out = args.out if args.out is not None else _new_run_folder(config)
    with StopSignals() as stop:
        summary = simulate(config, out, plant_params, controller_params, progress=not args.quiet,
                           overwrite=args.overwrite, loop=args.loop, figures=not args.no_figures)
    return _report(summary, config, plant_params.io.fs_hz, out, stop, args.strict)


def _cmd_control(args: argparse.Namespace) -> int:
    from avis_mb.app.scenarios import EXPERIMENT_PATH, control

    host, _, port = args.target.rpartition(":")
    if not host or not port.isdigit() or not 0 <= int(port) <= 65535:
        raise ConfigError(f"--target must be HOST:PORT with a port in 0-65535, got {args.target!r}")
    spec = _spec(args)
    config = spec.config
    config.validate()
    _, controller_params = spec.parameters()
    out = args.out if args.out is not None else _new_run_folder(config, prefix="control")
    from avis_mb.io.net_io import FaultError, WatchdogTrip

    with StopSignals() as stop:
        try:
            summary = control(config, out, host, int(port), controller_params, progress=not args.quiet,
                              overwrite=args.overwrite, timeout_s=args.timeout, watchdog_s=args.watchdog,
                              start_timeout_s=args.start_timeout)
        except (WatchdogTrip, FaultError) as exc:  # the log and a failed summary hold the samples run
            print(f"avis: error: target {args.target}: {exc}; the log and summary.json in {out} hold the samples "
                  "run", file=sys.stderr)
            return 1
    return _report(summary, config, controller_params.io.fs_hz, out, stop, args.strict)


def _report(summary: dict, config, fs: float, out: Path, stop: "StopSignals", strict: bool) -> int:
    """Print a run's summary; its exit status (interrupted: 130/143, a guard acted with ``strict``: 3)."""
    from avis_mb.app.scenarios import WEAKLY_EXCITED

    where = f" against {summary['target']}" if "target" in summary else ""
    print(f"scenario {summary['scenario']}{where}: {summary['samples']} samples "
          f"({summary['duration_s']:g} s at {fs:g} Hz){' - INTERRUPTED' if summary['interrupted'] else ''}")
    print(f"real-time factor {summary['real_time_factor']:.2f} (simulated s per wall s); "
          f"bad sensor samples {summary['bad_samples']}; clipped command samples {summary['clipped_samples']}")
    if "io" in summary:
        io = summary["io"]
        print("  network: " + ", ".join(f"{k} {v}" for k, v in io.items() if not isinstance(v, (list, dict))))
    signals = "" if summary.get("signals", "true") == "true" else " (measured: a_i_meas, r - x_m_meas)"
    print(f"measured from t = {summary['settle_s']:g} s{signals}:")
    for key in ("settle_note", "psd_note", "stage_error_note"):
        if key in summary:
            print(f"  note: {summary[key]}")
    print("  RMS a_i [m/s^2, rad/s^2]: " + ", ".join(f"{k} {v:.3e}" for k, v in summary["rms_a_i"].items()))
    print(f"  stage error: max {summary['stage_error_max_m'] * 1e9:.1f} nm, RMS {summary['stage_error_rms_m'] * 1e9:.1f} nm")
    if "psd_a_i_x_harmonics" in summary:
        print("  PSD a_i,x at odd harmonics of 6.25 Hz [(m/s^2)^2/Hz]: "
              + ", ".join(f"{k}: {v:.3g}" for k, v in summary["psd_a_i_x_harmonics"].items()))
    if "skyhook_modes" in summary:
        print("  modes with ideal skyhook (linearised): " + ", ".join(f"{m['f_hz']:.1f} Hz (zeta {m['damping']:.2f})"
                                              for m in summary["skyhook_modes"]))
    against = "plant's true values" if "target" not in summary else "controller's nominal model"
    if "stage_theta_over_true" in summary:
        std = summary.get("stage_theta_std_over_true")
        weak = summary.get("stage_weakly_excited", [])
        print(f"  stage feedforward / {against} [m_eq, d, k]: "
              + ", ".join(f"{v:.4f}" + (f" +- {s:.2g}" if std else "") for v, s in
                          zip(summary["stage_theta_over_true"], std or [0.0] * 3))
              + (f" (adaptation frozen: {summary['adaptation_frozen']})" if summary["adaptation_frozen"] else "")
              + (f"; weakly excited (sigma still > {WEAKLY_EXCITED:.0%} of its prior): {', '.join(weak)}" if weak else ""))
    if "base_theta_over_true" in summary:
        std, ratio = summary.get("base_theta_std_over_true", {}), summary.get("base_sigma_ratio", {})
        print(f"  {summary.get('adapt_form', 'extended')} feedforward parameters / {against} (+- one sigma of the law; "
              f"* weakly excited: sigma still > {WEAKLY_EXCITED:.0%} of its prior, not identified by this excitation): "
              + ", ".join(f"{k} {v:.3f}" + (f" +- {std[k]:.2g}" if k in std else "")
                          + ("*" if ratio.get(k, 0.0) > WEAKLY_EXCITED else "")
                          for k, v in summary["base_theta_over_true"].items()))
    if "base_w_over_true" in summary:
        w = summary["base_w_over_true"]
        print(f"  base W / {against.replace('values', 'W')} (non-zero gains): min {w['min']:.3f}, median "
              f"{w['median']:.3f}, max {w['max']:.3f}" + (f" (frozen: {summary['base_adaptation_frozen']})"
                                                        if summary["base_adaptation_frozen"] else ""))
    if "base_weakly_excited_gains" in summary:
        weak, n = summary["base_weakly_excited_gains"], len(summary["base_gain_sigma_ratio"])
        print(f"  weakly excited base gains (sigma still > {WEAKLY_EXCITED:.0%} of its switch-on value): "
              f"{len(weak)} of {n}" + (": " + ", ".join(weak) if weak else ""))
    if "identifiability_figure" in summary:
        print(f"  identifiability per gain (sigma ratio and W / true): {summary['identifiability_figure']}")
    print(f"log {summary['log']} and {Path(out) / 'summary.json'}")
    n_events = summary.get("guard_events_count", 0)
    if n_events:
        for who, events in summary["guard_events"].items():
            for ev in events:
                print(f"  {who} adaptation guard at t = {ev['t_s']:.4f} s: {ev['cause']}; {ev['action']}")
    if summary["interrupted"]:
        name = stop.name or "SIGINT"
        print(f"INTERRUPTED by {name} after {summary['samples']} of {int(round(config.duration * fs))} samples; "
              f"the log and the summary hold them (exit status {stop.status})")
        return stop.status
    if n_events:
        print(f"adaptation guard acted {n_events} time(s)" + (" (--strict: exit status 3)" if strict else ""))
        return 3 if strict else 0
    return 0


def _new_run_folder(config, prefix: str = "run") -> Path:
    """``out/<prefix>-<UTC time>-<scenario>-seed<N>``, a new folder for a run given no ``--out`` (suffixed if taken)."""
    import time

    stem = f"{prefix}-{time.strftime('%Y%m%d-%H%M%S', time.gmtime())}-{config.scenario}-seed{config.seed}"
    path, k = Path("out") / stem, 1
    while path.exists():
        k += 1
        path = Path("out") / f"{stem}-{k}"
    return path


class StopSignals:
    """SIGTERM handled like Ctrl-C while a run lasts: the loop stops at the next sample, keeps its rows and
    its summary; :attr:`status` is then 128 + the signal's number (130 for SIGINT, 143 for SIGTERM)."""

    def __init__(self) -> None:
        self.signum: int | None = None

    def _on_signal(self, signum: int, frame: object) -> None:
        self.signum = signum
        raise KeyboardInterrupt

    def __enter__(self) -> "StopSignals":
        import signal

        self._old = {sig: signal.signal(sig, self._on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
        return self

    def __exit__(self, *exc: object) -> None:
        import signal

        for sig, handler in self._old.items():
            signal.signal(sig, handler)

    @property
    def name(self) -> str | None:
        """The signal's name, or None when none came."""
        import signal

        return None if self.signum is None else signal.Signals(self.signum).name

    @property
    def status(self) -> int:
        """The exit status a shell expects of a process stopped by that signal (130 by default)."""
        return 128 + (self.signum or 2)


def _band(text: str) -> tuple[float, float]:
    from avis_mb.app.scenarios import ScenarioError

    try:
        low, high = (float(v) for v in text.split(","))
    except ValueError:
        raise ScenarioError(f"--base-band must be LOW,HIGH in Hz, got '{text}'") from None
    if not 0 < low < high:
        raise ScenarioError(f"--base-band must satisfy 0 < LOW < HIGH, got '{text}'")
    return low, high


def _cmd_identify(args: argparse.Namespace) -> int:
    from avis_mb.app.scenarios import EXPERIMENT_PATH
    from identification.frf import IdentificationError

    out = Path(args.out)
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise IdentificationError(f"--out {out} is not an empty folder: a run never mixes earlier results; "
                                  "name a new or empty folder")
    experiment = args.plant == "experiment"
    path = EXPERIMENT_PATH if experiment and args.params == NOMINAL_PATH else args.params
    params = load_parameters(path, parse_changes(args.plant_param, "--plant-param"))
    fit_band = args.fit_band or ("5,300" if experiment else "5,500")
    try:
        band = tuple(float(v) for v in fit_band.split(","))
    except ValueError:
        band = ()
    if len(band) != 2 or not 0 < band[0] < band[1]:
        raise IdentificationError(f"--fit-band must be LOW,HIGH in Hz with 0 < LOW < HIGH, got '{args.fit_band}'")
    if not experiment and band != (5.0, 500.0):
        raise IdentificationError("--fit-band applies to --plant experiment (the ideal plant's base is fitted "
                                  "from 5 to 500 Hz)")
    for option, value in (("--period", args.period), ("--max-residual", args.max_residual)):
        if not (value > 0 and math.isfinite(value)):
            raise IdentificationError(f"{option} must be a finite number > 0, got {value}")
    if args.periods < 3:
        raise IdentificationError(f"--periods must be >= 3 (one transient, two to average), got {args.periods}")
    if args.jobs < 1:
        raise IdentificationError(f"--jobs must be >= 1, got {args.jobs}")
    if not 0 < args.f_max < params.io.fs_hz / 2:
        raise IdentificationError(f"--f-max must lie between 0 and the Nyquist frequency {params.io.fs_hz / 2:g} Hz, "
                                  f"got {args.f_max}")
    from avis_mb.app.scenarios import prepare_run_folder, write_json_atomic

    prepare_run_folder(out)  # empty by now: created, or a storage error naming it
    with StopSignals() as stop:
        try:
            return _identify(args, out, path, params, experiment, band)
        except KeyboardInterrupt:
            write_json_atomic(out / "identification.json", {"status": "interrupted", "signal": stop.name or "SIGINT",
                                                            "plant": args.plant})
            print(f"INTERRUPTED by {stop.name or 'SIGINT'}: no parameter file written; the logs so far are in {out} "
                  f"(exit status {stop.status})", file=sys.stderr)
            return stop.status


def _identify(args: argparse.Namespace, out: Path, path: Path, params, experiment: bool,
              band: tuple[float, float]) -> int:
    """The experiments, fits, figures and files of ``avis identify`` (options checked by the caller)."""
    import time
    import warnings

    import numpy as np

    from avis_mb.app.scenarios import write_json_atomic
    from avis_mb.model.coordinates import DYNAMIC, STAGE
    from identification.experiment import (Identified, identify_base, identify_stage, poor_fits, true_base_p2,
                                           write_identified)
    from identification.fit import fit_errors, fit_validity
    from identification.frf import IdentificationError
    from identification.plots import plot_base, plot_coherence, plot_stage

    fs = params.io.fs_hz
    report: dict = {"plant": args.plant, "plant_parameters": str(path), "plant_param": args.plant_param,
                    "max_residual": args.max_residual, "wall_time_s": {}}
    stage = base = None
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        if args.path in ("stage", "both"):
            t0 = time.perf_counter()
            stage, frf = identify_stage(params, out, amplitude=args.stage_amplitude, seed=args.seed,
                                        noise=not args.no_noise, plant=args.plant, period_s=args.period,
                                        periods=args.periods + 1)
            report["wall_time_s"]["stage"] = time.perf_counter() - t0
            plot_stage(frf, stage, fs, out / "fig5_4_stage_frf.png")
            kf = params.stage.force_constant
            m_m = params.stage.body.mass
            m_rest = params.base.mass + params.compliant.body.mass
            mass = AvisModel(params).mass_matrix(np.zeros(14))[np.ix_(DYNAMIC, DYNAMIC)]
            k = list(np.arange(14)[DYNAMIC]).index(STAGE)
            m_dyn = 1.0 / np.linalg.inv(mass)[k, k]
            true = {"m_eq": m_dyn / kf, "d_eq": params.stage.damping / kf, "k_eq": params.stage.stiffness / kf}
            report["stage"] = {
                "identified": "m_eq, d_eq, k_eq of the stage's motion relative to the base as the encoder sees it "
                              "(per unit force constant); m_eq is the mass of the relative motion, with the base "
                              "floating the reduced mass, not the stage body's mass",
                "m_eq": stage.m_eq, "d_eq": stage.d_eq, "k_eq": stage.k_eq,
                "std": stage.std.tolist(), "delay_samples": stage.delay_samples, "rel_residual": stage.rel_residual,
                "m_eq_kg": stage.m_eq * kf, "stage_body_mass_kg": m_m,
                "reduced_mass_kg": m_m * m_rest / (m_m + m_rest),
                "relative_motion_mass_kg": m_dyn,
                "over_plant": {k: getattr(stage, k) / v for k, v in true.items()}}
            st = report["stage"]
            print(f"stage: m_eq {stage.m_eq:.5g} A s^2/m "
                  f"(+-{stage.std[0]:.2g}), d_eq {stage.d_eq:.4g} A s/m (+-{stage.std[1]:.2g}), k_eq {stage.k_eq:.5g} "
                  f"A/m (+-{stage.std[2]:.2g}), delay {stage.delay_samples} samples, residual "
                  f"{stage.rel_residual:.3g} (the stage's motion relative to the base, as the encoder sees it)")
            print(f"  m_eq k_f,m = {st['m_eq_kg']:.5g} kg: the reduced mass of the relative motion (plant: "
                  f"m_m M / (m_m + M) = {st['reduced_mass_kg']:.5g} kg, from the mass matrix "
                  f"{m_dyn:.5g} kg), not the stage body's {m_m:.5g} kg; over the plant's values: "
                  + ", ".join(f"{k} {v:.4f}" for k, v in st["over_plant"].items()))
        if args.path in ("base", "both"):
            t0 = time.perf_counter()
            if experiment:
                from identification.legs import coupling, identify_legs, true_leg_p2
                from identification.plots import plot_local

                legs = identify_legs(params, out, amplitude=args.base_amplitude, period_s=args.period,
                                     periods=args.periods, f_max_hz=args.f_max, fit_band_hz=band, seed=args.seed,
                                     noise=not args.no_noise, jobs=args.jobs)
                base, bfrf, validity = legs.fit, legs.com, legs.validity
                report["wall_time_s"]["base"] = time.perf_counter() - t0
                true_local, true = true_leg_p2(params, bfrf.f_hz)
                plot_local(legs.local, out / "fig5_2_leg_frf.png", true_local)
                plot_coherence(legs.local, out / "coherence_legs.png", fit_band_hz=band,
                               title="Experiment plant: estimated coherence of the leg FRFs (columns: leg VCM "
                                     "excited, rows: base accelerometer along each leg); 1 - spread over periods / "
                                     "|mean|^2 at each multisine line; dashed 0.9: lines below it are not used to "
                                     "judge the fit; shaded: fitted band")
                at = int(np.argmin(np.abs(bfrf.f_hz - 100.0)))
                report["base"] = {"frame": "centre of mass (T_s^-1 P_legs T_a, nominal transforms)",
                                  "local_coupling_100hz": coupling(legs.local.H)[at].tolist(),
                                  "com_coupling_100hz": coupling(bfrf.H)[at].tolist()}
                truth = "linearised plant (finite differences of its equations, sensors, chain, delays)"
            else:
                base, bfrf = identify_base(params, out, amplitude=args.base_amplitude, seed=args.seed,
                                           noise=not args.no_noise)
                report["wall_time_s"]["base"] = time.perf_counter() - t0
                true = true_base_p2(params, bfrf.f_hz)
                model = base.model(bfrf.f_hz, fs)
                f_from = 1.2 * float(np.max(np.sqrt(np.abs(np.linalg.eigvals(np.linalg.solve(base.M, base.K)))))
                                     / (2 * np.pi))
                validity = [fit_validity(bfrf.f_hz, bfrf.H[:, i, i], model[:, i, i], bfrf.coherence[:, i, i], f_from)
                            for i in range(6)]
                plot_coherence(bfrf, out / "coherence_base.png", fit_band_hz=band,
                               title="Ideal plant: estimated coherence of the base FRF (columns: VCM axis excited, "
                                     "rows: base acceleration); 1 - spread over periods / |mean|^2 at each multisine "
                                     "line; dashed 0.9: lines below it are not used to judge the fit")
                report["base"] = {"frame": "base axes (the ideal plant's sensors and VCMs act in them)"}
                truth = "linearised model (AvisModel.linearize, delays)"
            holds = [v["holds_up_to_hz"] for v in validity]
            plot_base(bfrf, base, fs, out / "fig5_3_base_frf.png", true, holds_hz=holds, fit_band_hz=band)
            f = bfrf.f_hz
            fitted = base.model(f, fs)
            per_axis = {}
            for i, a in enumerate(AXES):
                sel = (f >= band[0]) & (f <= band[1])
                db_t, deg_t = fit_errors(true[sel, i, i], fitted[sel, i, i])
                db_m, deg_m = fit_errors(bfrf.H[sel, i, i], fitted[sel, i, i])
                per_axis[a] = {"fit_vs_truth_max_db": float(db_t.max()), "fit_vs_truth_max_deg": float(deg_t.max()),
                               "fit_vs_measured_max_db": float(db_m.max()), "fit_vs_measured_max_deg": float(deg_m.max()),
                               "rel_residual": float(base.rel_residual[i, i]), **{
                                   k: v for k, v in validity[i].items()}}
            lo, hi = band
            report["base"].update({"truth": truth, "delay_samples": base.delay_samples, "fit_band_hz": list(band),
                                   "axes": per_axis, "max_error_db_5_500": None,
                                   "local_modes": {str(j): {"mass": m, "damping": d, "stiffness": k}
                                                   for j, (m, d, k) in (base.resonators or {}).items()}})
            if band == (5.0, 500.0):  # the name earlier reports used
                report["base"]["max_error_db_5_500"] = [per_axis[a]["fit_vs_truth_max_db"] for a in AXES]
                report["base"]["max_error_deg_5_500"] = [per_axis[a]["fit_vs_truth_max_deg"] for a in AXES]
            print(f"base ({report['base']['frame']}): delay {base.delay_samples} samples; fit against the "
                  f"{truth.split(' (')[0]}, {lo:g}-{hi:g} Hz, diagonal: "
                  + ", ".join(f"{a} {per_axis[a]['fit_vs_truth_max_db']:.2f} dB/{per_axis[a]['fit_vs_truth_max_deg']:.1f} deg"
                              for a in AXES))
            print("  fit holds (within 3 dB / 30 deg of the measurement, coherence >= 0.9, from "
                  f"{validity[0]['checked_from_hz']:.0f} Hz) up to: "
                  + ", ".join(f"{a} {per_axis[a]['holds_up_to_hz']:.0f} Hz"
                              + (f" ({per_axis[a]['cause']})" if per_axis[a]["ends"] else " (end of coherent band)")
                              for a in AXES))
            print("  relative residual per axis: " + ", ".join(f"{a} {per_axis[a]['rel_residual']:.3g}" for a in AXES))
            for j, (m, d, k) in (base.resonators or {}).items():
                print(f"  local mode on axis {j}: mass {m:.4g} kg, damping {d:.4g} N s/m, stiffness {k:.4g} N/m "
                      f"({np.sqrt(k / m) / (2 * np.pi):.1f} Hz)")
    for w in caught:
        print(f"warning: {w.message}")
    report["wall_time_s"]["total"] = sum(report["wall_time_s"].values())
    print("wall time: " + ", ".join(f"{k} {v:.1f} s" for k, v in report["wall_time_s"].items()))
    poor = poor_fits(Identified(stage, base), args.max_residual)
    report["poor_fits"] = poor
    report["parameter_files_written"] = False
    report["status"] = "poor fit: parameter files not written" if poor and not args.force else "writing parameter files"
    write_json_atomic(out / "identification.json", report)
    if poor and not args.force:
        raise IdentificationError("poor fit, parameter files not written (" + "; ".join(poor)
                                  + f"); figures and identification.json are in {out}; --force writes them anyway, "
                                  "--max-residual changes the threshold")
    if poor:
        print("warning: writing the parameter files from a poor fit (--force): " + "; ".join(poor))
    par, p2 = write_identified(out, params, Identified(stage, base),
                               extends=str(Path(path).resolve()) if experiment else "nominal")
    report.update(parameter_files_written=True, status="complete")
    write_json_atomic(out / "identification.json", report)
    print(f"parameter file {par}" + (f", base P2 {p2}" if p2 else "") + f"; figures and logs in {out}")
    return 0


def _cmd_view(args: argparse.Namespace) -> int:
    import time

    from avis_mb.model.multibody import AvisModel
    from avis_mb.viewer.view import AvisViewer, LiveView, ViewerServer

    from avis_mb.app.scenarios import EXPERIMENT_PATH

    experiment = args.plant == "experiment"
    model = AvisModel(load_parameters(EXPERIMENT_PATH if experiment and args.params == NOMINAL_PATH else args.params))
    if args.magnification is not None and not (args.magnification > 0 and math.isfinite(args.magnification)):
        raise ConfigError(f"--magnification must be a finite number > 0, got {args.magnification}")
    if args.live is not None and args.log is not None:
        raise ConfigError("--log replays a recorded run and --live runs one; give one of them")
    if args.live is not None:  # checked before the server starts: a live run never replaces another
        from avis_mb.app.scenarios import SimulationConfig, prepare_run_folder

        SimulationConfig(scenario=args.live, duration=args.duration).validate()
        live_out = prepare_run_folder(args.out if args.out is not None else _new_run_folder(
            SimulationConfig(scenario=args.live), prefix="live"))
    elif args.log is None and args.out is not None:
        raise ConfigError("--out is the folder of a --live run's log; there is no --live run")
    if args.log is not None:  # read before the server starts: a bad log is one line, no URL
        from avis_mb.io.runlog import read_log

        read_log(args.log, channels=())
    stop = StopSignals()
    with stop, ViewerServer(host=args.host, port=args.port) as server:  # SIGTERM too ends the server child
        try:
            if args.host not in ("127.0.0.1", "localhost", "::1"):
                print(f"warning: the viewer is served on {args.host}: anyone who reaches this address can open it")
            print(f"open {server.web_url} in a browser (Ctrl-C stops the viewer)", flush=True)
            viewer = AvisViewer(model, server.zmq_url, magnification=args.magnification or 1.0)
            if args.log is not None:
                frames = viewer.replay(args.log, magnification=args.magnification)
                print(f"replaying {args.log}: {frames} frames, magnification {viewer.magnification:g}x; use the "
                      "Animations panel (Open Controls) to play, pause, change the speed and scrub the time", flush=True)
            elif args.live is not None:
                from avis_mb.io.loop import run_loop
                from avis_mb.io.runlog import RunLog
                from avis_mb.app.scenarios import SimulationConfig, run_controller
                from avis_mb.sim.plant import Plant
                from avis_mb.io.sim_io import SimulatedIO
                from avis_mb.sim.disturbances import FloorSpectrum, FloorStream

                params = model.params
                fs = params.io.fs_hz
                n = int(args.duration * fs)
                config = SimulationConfig(scenario=args.live, duration=args.duration,
                                          plant="experiment" if experiment else "ideal")
                config.validate()
                if experiment:  # the controller runs in the legs' frames on the file's nominal geometry
                    from avis_mb.sim.experiment import ExperimentPlant

                    plant = ExperimentPlant(params, fs)
                else:
                    plant = Plant(AvisModel(params), fs)
                plant.static_equilibrium()
                io = SimulatedIO(plant, FloorStream(FloorSpectrum(), fs, seed=0))
                controller = run_controller(config, params)
                viewer.magnification = args.magnification or 1e4
                viewer.set_label(f"live: {args.live}" + (" (experiment plant)" if experiment else ""))
                live = LiveView(viewer, io)
                out = live_out
                log = RunLog(out / "run.h5", {"scenario": args.live, "fs_hz": fs, "plant": args.plant,
                                              "parameters": params.to_dict()})
                with live:
                    if args.fast:
                        res = run_loop(io, controller, controller.reference, n, log, on_sample=live)
                    else:  # at the pace of real time, so what the browser shows moves at its true speed
                        from avis_mb.io.paced import run_paced

                        res = run_paced(io, controller, controller.reference, n, log, fs_hz=fs, on_sample=live).loop
                print(f"live run done: {res.samples} samples, real-time factor {res.real_time_factor:.2f}, "
                      f"{live.frames} frames published; log {out / 'run.h5'}", flush=True)
            if args.exit_after is not None:
                time.sleep(args.exit_after)
            else:
                while True:
                    time.sleep(3600)

        except KeyboardInterrupt:  # Ctrl-C, or SIGTERM through StopSignals, at any point
            pass
    print("viewer stopped" + (f" by {stop.name}" if stop.signum is not None and stop.name != "SIGINT" else ""))
    return stop.status if stop.name == "SIGTERM" else 0  # Ctrl-C is the viewer's way to stop


def _cmd_plant_server(args: argparse.Namespace) -> int:
    from avis_mb.io.plant_server import main as serve_main

    if args.host not in ("127.0.0.1", "localhost"):
        print(f"warning: the plant server listens on {args.host}")
    from avis_mb.app.scenarios import EXPERIMENT_PATH

    if not 0 <= args.port <= 65535:
        raise ConfigError(f"--port must lie in 0-65535, got {args.port}")
    if not 0 <= args.drop < 1:
        raise ConfigError(f"--drop is the fraction of packets lost each way, in [0, 1), got {args.drop}")
    if args.floor != "none":
        from avis_mb.sim.disturbances import FloorSpectrum

        FloorSpectrum(level=args.floor)  # raises on an unknown level, before any client is waiting
    path = EXPERIMENT_PATH if args.plant == "experiment" and args.params == NOMINAL_PATH else args.params
    return serve_main(load_parameters(path, parse_changes(args.plant_param, "--plant-param")), args.host, args.port, args.floor,
                      args.drop, args.spin, plant=args.plant)


def _cmd_urdf(args: argparse.Namespace) -> int:
    params = load_parameters(args.params, parse_changes(args.param))
    if "plate" in params.raw:  # an experiment plant's set: its bodies as the plant has them
        from avis_mb.model.experiment_urdf import experiment_urdf

        text = experiment_urdf(params)
    else:
        text = urdf_from_parameters(params)
    if args.out == "-":
        sys.stdout.write(text)
    else:
        try:
            Path(args.out).write_text(text)
        except OSError as exc:
            raise ConfigError(f"--out {args.out}: cannot write ({exc.strerror or exc})") from None
        print(f"wrote {args.out}")
    return 0


def _version() -> str:
    """The installed package's version (with the git revision where the source is a checkout)."""
    from importlib import metadata

    from avis_mb.io.runlog import git_revision

    try:
        version = metadata.version("avis")
    except metadata.PackageNotFoundError:
        version = "unknown"
    rev = git_revision()
    return version if rev.startswith("unknown") else f"{version} ({rev})"


def _scenario_arguments(p: argparse.ArgumentParser, prefix: str | None) -> None:
    """The options ``avis simulate``, ``avis control`` and ``avis config show`` share.

    The run's own options (scenario, run, controller, adaptation, log) are left out of the namespace
    unless given (their defaults are the run configuration's, :mod:`avis_mb.app.run_config`), so that a
    ``--config`` file's values stay where the command line says nothing.  ``prefix`` None: no options of
    a run's output (``--out``, ``--overwrite``, ``--strict``, ``--quiet``).
    """
    from avis_mb.app.scenarios import SCENARIOS

    S = argparse.SUPPRESS
    p.add_argument("--config", type=Path, default=S, metavar="FILE",
                   help="a run configuration (TOML, see avis config show); the options given here override it")
    p.add_argument("--scenario", default=S, help=f"one of {', '.join(SCENARIOS)} (default fb+ff-linear)")
    p.add_argument("--duration", type=float, default=S, help="simulated time [s] (default 10)")
    p.add_argument("--seed", type=int, default=S, help="seed of floor motion and sensor noise (default 0)")
    if prefix is not None:
        p.add_argument("--out", type=Path, default=None,
                       help=f"output folder, new or empty (default: a new out/{prefix}-<UTC time>-<scenario>-seed<N>)")
        p.add_argument("--overwrite", action="store_true",
                       help="replace an earlier run in --out (removes only its run.h5, summary.json, "
                            "identifiability.png)")
        p.add_argument("--strict", action="store_true",
                       help="exit with status 3 when an adaptation guard acted (recovered or held its parameters)")
        p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--params", type=Path, default=S,
                   help="parameter file of plant and controller (default nominal.toml; experiment.toml with "
                        "--plant experiment)")
    p.add_argument("--controller-params", type=Path, default=S, metavar="FILE",
                   help="parameter file of the controller's model alone, e.g. avis identify's identified.toml "
                        "(default: the plant's)")
    p.add_argument("--controller-param", "--param", dest="controller_param", action="append", default=S,
                   metavar="KEY=VALUE", help="change a parameter of the controller's model (repeatable)")
    p.add_argument("--tuning", action="append", default=S, metavar="BLOCK.FIELD=VALUE",
                   help="change a controller tuning, e.g. skyhook.zeta=0.5 (repeatable; avis config show lists "
                        "them all with unit and source)")
    p.add_argument("--stroke", type=float, default=S, help="stage reference stroke, peak to peak [m] (default 0.002)")
    p.add_argument("--adapt-r", type=float, default=S,
                   help=f"R of the stage adaptation [A^2] (default {STAGE_ADAPTATION.r_noise:g}; smaller adapts "
                        "faster; 1e-8 is unstable on this loop)")
    p.add_argument("--settle", type=float, default=S, metavar="S",
                   help="start-up transient left out of the printed figures and the summary [s] (default 1, or "
                        "none for a run of 1 s or less, which the summary then says)")
    p.add_argument("--adapt-fraction", type=float, default=S,
                   help="adaptive: feedforward parameters start at this fraction of nominal (default 0.1)")
    p.add_argument("--adapt-start", type=float, default=S, help="adaptive: adaptation on from this time [s] (default 1)")
    p.add_argument("--no-base-adapt", action="store_true", default=S, help="adaptive: adapt the stage feedforward only")
    p.add_argument("--no-floor-prediction", action="store_true", default=S,
                   help="base feedforward on the floor state as estimated (the thesis's psi), not predicted "
                        "over the I/O delay")
    band = f"{NOISE_SHAPING.f_low_hz:g},{NOISE_SHAPING.f_high_hz:g}"
    p.add_argument("--base-band", default=S, metavar="LOW,HIGH",
                   help=f"adaptive: pass band of the base's noise-shaping filter N [Hz] (default {band})")
    p.add_argument("--law", choices=("fekf", "ferls", "felms"), default=S,
                   help="adaptive: the law for the stage and the linear W: filtered-error Kalman (default), "
                        f"or the baselines RLS (forgetting {LAW.rls_forgetting:g}) and normalised LMS "
                        f"(step {LAW.lms_step:g})")
    p.add_argument("--adapt-form", choices=("linear", "extended", "nonlinear"), default=S,
                   help="adaptive: adapt the linear W (default), or the extended or nonlinear form's 22 physical "
                        "parameters")
    p.add_argument("--p2-base", type=Path, default=S,
                   help="adaptive: an identified base P2 (p2_base.toml of avis identify) for the filtered error")
    p.add_argument("--log-every", type=int, default=S, metavar="N",
                   help="keep every N-th sample in run.h5 (default 1; no anti-alias filter: spectra of the log "
                        "above fs/(2N) fold back)")
    p.add_argument("--log-channels", default=S, metavar="A,B,...",
                   help="the channels run.h5 keeps (t always; default all, see README 'Run logs')")
    p.add_argument("--log-compression", default=S, metavar="FILTER",
                   help="HDF5 filter of run.h5: none (default), gzip (= gzip-1, with shuffle) ... gzip-9; "
                        "gzip-1 stores 24 %% less and costs about 80 ms per simulated second")


def _plant_arguments(p: argparse.ArgumentParser) -> None:
    """The simulated plant's options (``avis simulate``, ``avis config show``), left out unless given."""
    S = argparse.SUPPRESS
    p.add_argument("--plant", choices=("ideal", "experiment"), default=S,
                   help="the simulated plant: the controller's own model (default ideal), or the experiment-like one "
                        "of thesis chapter 5 (six legs, local sensors, mounting errors; parameters "
                        "experiment.toml unless --params names another file)")
    p.add_argument("--plant-params", type=Path, default=S, metavar="FILE",
                   help="parameter file of the simulated plant alone (default: --params)")
    p.add_argument("--plant-param", action="append", default=S, metavar="KEY=VALUE",
                   help="change a parameter of the simulated plant only, for mismatch studies (repeatable)")
    p.add_argument("--floor", default=S, help="floor criterion VC-A..VC-E, or none (default VC-D)")
    p.add_argument("--floor-axes", default=S,
                   help="excited floor axes, comma separated (default all six; the experiment: z,theta_x,theta_y)")
    p.add_argument("--no-noise", action="store_true", default=S, help="switch sensor noise and quantisation off")
    p.add_argument("--base-force", type=float, default=S,
                   help="RMS of a direct disturbance force on the base, white up to 500 Hz [N, N m] (default 0)")
    p.add_argument("--resistance-drift", type=float, default=S,
                   help="plant's VCM resistance change per minute from --adapt-start, e.g. 0.2 (+20 %%/min; default 0)")


def _spec(args: argparse.Namespace):
    """The run of ``avis simulate`` / ``avis control`` / ``avis config show``: the --config file (or the
    defaults) with the options given on the command line over it."""
    from avis_mb.app.run_config import RunSpec, read_run_config

    spec = read_run_config(args.config) if "config" in args else RunSpec()
    o = vars(args)
    opts: dict = {}
    names = {"scenario": "scenario", "plant": "plant", "duration": "duration", "seed": "seed", "stroke": "stroke",
             "adapt_fraction": "adapt_fraction", "adapt_start": "adapt_start_s", "adapt_form": "adapt_form",
             "law": "adapt_law", "adapt_r": "adapt_r", "settle": "settle_s", "log_every": "log_every",
             "log_compression": "log_compression", "floor": "floor_level", "base_force": "base_force_rms",
             "resistance_drift": "resistance_drift"}
    opts.update({name: o[dest] for dest, name in names.items() if dest in o})
    for dest, name in (("no_base_adapt", "adapt_base"), ("no_floor_prediction", "floor_prediction"),
                       ("no_noise", "noise")):
        if dest in o:
            opts[name] = False
    if "p2_base" in o:
        opts["p2_base"] = str(o["p2_base"])
    if "base_band" in o:
        opts["base_band_hz"] = _band(o["base_band"])
    if "floor_axes" in o:
        opts["floor_axes"] = tuple(a.strip() for a in o["floor_axes"].split(","))
    if "log_channels" in o:
        opts["log_channels"] = tuple(c.strip() for c in o["log_channels"].split(",") if c.strip())
    if "params" in o:
        opts["plant_params"] = opts["controller_params"] = str(o["params"])
    if "plant_params" in o:
        opts["plant_params"] = str(o["plant_params"])
    if "controller_params" in o:
        opts["controller_params"] = str(o["controller_params"])
    if "plant_param" in o:
        opts["plant_set"] = parse_changes(o["plant_param"], "--plant-param")
    if "controller_param" in o:
        opts["controller_set"] = parse_changes(o["controller_param"], "--controller-param")
    if "tuning" in o:
        opts["tuning"] = parse_changes(o["tuning"], "--tuning")
    return spec.with_options(opts)


def _cmd_config(args: argparse.Namespace) -> int:
    from avis_mb.app.run_config import show

    if "log" in args:
        from avis_mb.io.runlog import read_log

        text = read_log(args.log, channels=()).get("attrs", {}).get("run_config")
        if not isinstance(text, str):
            raise ConfigError(f"{args.log}: the log holds no run configuration (written before they were stored)")
        print(text, end="")
        return 0
    spec = _spec(args)
    spec.config.validate()
    spec.parameters()  # the files and changes are checked too
    print(show(spec), end="")
    return 0


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``avis`` command.

    Parameters
    ----------
    argv : list of str, optional
        The arguments after the command name (default: ``sys.argv[1:]``).

    Returns
    -------
    int
        The exit status: 0 on success, 1 when ``avis check`` finds a cross-check out of
        tolerance, 2 for bad input (argparse's usage errors and every
        :class:`avis_mb.AvisError`, printed as one line ``avis: error: <message>``).  Any other
        exception propagates with its traceback.
    """
    parser = argparse.ArgumentParser(prog="avis", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--version", action="version", version=f"avis {_version()}")
    sub = parser.add_subparsers(dest="command", required=True)

    def common(p: argparse.ArgumentParser) -> None:
        p.add_argument("--params", type=Path, default=NOMINAL_PATH, help="parameter file (TOML)")
        p.add_argument("--param", action="append", default=[], metavar="KEY=VALUE",
                       help="change one parameter, e.g. stage.mass=0.2 (repeatable)")

    from avis_mb.app.scenarios import SCENARIOS

    p = sub.add_parser("simulate", help="run a closed-loop scenario, write run.h5 and summary.json")
    _scenario_arguments(p, "run")
    _plant_arguments(p)
    p.add_argument("--loop", choices=("auto", "block", "io"), default="auto",
                   help="auto (default): the compiled closed loop where it runs the configuration, else the "
                        "read/step/write loop through the I/O interface; block: the compiled loop or an error "
                        "saying why not; io: the interface loop (the same log, bit for bit, slower)")
    p.add_argument("--no-figures", action="store_true",
                   help="no identifiability.png of an adapted W (1-2 s to draw; for batches of runs); the summary "
                        "is the same")
    p.set_defaults(func=_cmd_simulate)

    p = sub.add_parser("control", help="run a scenario's controller against a target over UDP (avis plant-server "
                                       "or a real-time target), write run.h5 and summary.json")
    p.add_argument("--target", required=True, metavar="HOST:PORT", help="the target's UDP address")
    _scenario_arguments(p, "control")
    p.add_argument("--plant", choices=("ideal", "experiment"), default=argparse.SUPPRESS,
                   help="the target's kind: the controller as for the ideal plant (default), or in the legs' frames "
                        "for the experiment-like one (parameters experiment.toml unless --params names another file)")
    p.add_argument("--timeout", type=float, default=0.5, help="wait for a measurement before asking again [s] "
                                                              "(default 0.5)")
    p.add_argument("--watchdog", type=float, default=5.0,
                   help="no measurement for this long stops the run, outputs to zero [s] (default 5)")
    p.add_argument("--start-timeout", type=float, default=30.0,
                   help="wait this long for the target's first measurement after start [s] (default 30)")
    p.set_defaults(func=_cmd_control)

    p = sub.add_parser("config", help="print a run configuration: the resolved one (--config, options) or a log's")
    csub = p.add_subparsers(dest="config_command", required=True)
    p = csub.add_parser("show", help="print the run configuration (TOML): every key with its default, unit and, "
                                     "for the tunings, their source; --log prints the one a run log stores")
    p.add_argument("--log", type=Path, default=argparse.SUPPRESS, help="a run log: print the configuration it "
                                                                        "stores (rerun it with avis simulate --config)")
    _scenario_arguments(p, None)
    _plant_arguments(p)
    p.set_defaults(func=_cmd_config)

    p = sub.add_parser("identify", help="identify the secondary paths of the simulated plant (multisines, FRF, fits)")
    p.add_argument("--plant", choices=("ideal", "experiment"), default="ideal",
                   help="the simulated plant: the controller's own model (default), or the experiment-like one "
                        "(each leg's VCM excited in turn, P2 per leg and in the centre-of-mass frame; parameters "
                        "experiment.toml unless --params names another file)")
    p.add_argument("--path", choices=("stage", "base", "both"), default="both", help="which path (default both)")
    p.add_argument("--out", type=Path, default=Path("out/identify"),
                   help="output folder, new or empty (default out/identify)")
    p.add_argument("--params", type=Path, default=NOMINAL_PATH, help="parameter file of the simulated plant")
    p.add_argument("--plant-param", action="append", default=[], metavar="KEY=VALUE",
                   help="change a parameter of the simulated plant (repeatable)")
    p.add_argument("--stage-amplitude", type=float, default=0.05,
                   help="peak stage current [A] (default 0.05; refused above stage.current_limit)")
    p.add_argument("--base-amplitude", type=float, default=1.0,
                   help="peak VCM voltage [V] (default 1; refused above vcm.voltage_limit)")
    p.add_argument("--period", type=float, default=1.0,
                   help="experiment plant and stage: multisine period [s], line spacing 1/period (default 1)")
    p.add_argument("--periods", type=int, default=4,
                   help="experiment plant: periods per leg, the first left out (default 4; the stage plays one "
                        "more; the ideal plant's base keeps 4)")
    p.add_argument("--f-max", type=float, default=4000.0,
                   help="experiment plant: highest excited line [Hz] (default 4000)")
    p.add_argument("--fit-band", default=None, metavar="LOW,HIGH",
                   help="experiment plant: band of the base fit [Hz] (default 5,300: below the stage guide's "
                        "mode near 400 Hz, where the coils' modes near 940 Hz add under 10 %% to the mass line)")
    p.add_argument("--max-residual", type=float, default=0.1,
                   help="a fit whose relative residual (stage, or a diagonal entry of the base) exceeds this is "
                        "poor: no parameter files without --force (default 0.1)")
    p.add_argument("--force", action="store_true", help="write the parameter files from a poor fit too")
    p.add_argument("--jobs", type=int, default=1, help="experiment plant: processes for the six leg experiments")
    p.add_argument("--seed", type=int, default=0, help="seed of the excitation's noise and the sensor noise (default 0)")
    p.add_argument("--no-noise", action="store_true", help="switch sensor noise off")
    p.set_defaults(func=_cmd_identify)

    p = sub.add_parser("check", help="cross-check the equations of motion, print the derived (3.11)")
    common(p)
    p.add_argument("--urdf", type=Path, default=None, help="URDF file (default: the shipped one for the "
                   "nominal parameters, else written from the parameters)")
    p.add_argument("--n", type=int, default=25, help="number of random states (default 25)")
    p.add_argument("--seed", type=int, default=0, help="seed of the random states (default 0)")
    p.add_argument("--tilt", type=float, default=0.5, help="largest random rotation [rad] (default 0.5)")
    p.set_defaults(func=_cmd_check)

    p = sub.add_parser("view", help="show the model, a run log or a live simulation in a browser (meshcat)")
    p.add_argument("--log", type=Path, default=None, help="run log to replay (run.h5)")
    p.add_argument("--live", default=None, metavar="SCENARIO", help="run this scenario and show it live")
    p.add_argument("--duration", type=float, default=10.0, help="--live: simulated time [s] (default 10)")
    p.add_argument("--fast", action="store_true", help="--live: run as fast as possible, not at real time")
    p.add_argument("--out", type=Path, default=None,
                   help="--live: folder of the run's log, new or empty (default: a new out/live-<UTC time>-<scenario>-seed0)")
    p.add_argument("--params", type=Path, default=NOMINAL_PATH, help="parameter file of the model")
    p.add_argument("--plant", choices=("ideal", "experiment"), default="ideal",
                   help="--live: the simulated plant, the controller's own model (default) or the experiment-like "
                        "one (controller in the legs' frames; parameters experiment.toml unless --params names "
                        "another file)")
    p.add_argument("--host", default="127.0.0.1",
                   help="address to serve on (default 127.0.0.1; another address exposes the viewer)")
    p.add_argument("--port", type=int, default=7000, help="HTTP/websocket port (default 7000)")
    p.add_argument("--magnification", type=float, default=None,
                   help="displacement magnification (default: chosen from the log's motion; 1e4 live)")
    p.add_argument("--exit-after", type=float, default=None, help="stop after this many seconds (default: Ctrl-C)")
    p.set_defaults(func=_cmd_view)

    p = sub.add_parser("plant-server", help="serve the simulated plant over the UDP protocol (a stand-in target)")
    p.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=7300, help="UDP port (default 7300)")
    p.add_argument("--params", type=Path, default=NOMINAL_PATH, help="parameter file of the simulated plant")
    p.add_argument("--plant", choices=("ideal", "experiment"), default="ideal",
                   help="the simulated plant: the controller's own model (default), or the experiment-like one "
                        "(six legs, local sensors; the client wraps its controller in controllers.leg_frames."
                        "LegFrames; parameters experiment.toml unless --params names another file)")
    p.add_argument("--plant-param", action="append", default=[], metavar="KEY=VALUE",
                   help="change a parameter of the served plant (repeatable)")
    p.add_argument("--floor", default="VC-D", help="floor criterion VC-A..VC-E, or none (default VC-D)")
    p.add_argument("--drop", type=float, default=0.0, help="lose this fraction of packets each way (tests)")
    p.add_argument("--spin", action="store_true", help="busy-poll the socket (lower latency, one busy core)")
    p.set_defaults(func=_cmd_plant_server)

    p = sub.add_parser("urdf", help="write the URDF from a parameter set",
                       description="Write the URDF of a parameter set (default: the nominal one) to --out. "
                                   "The nominal URDF is kept in two identical copies: the repository's "
                                   "urdf/avis.urdf and the package data avis_mb/model/data/avis.urdf that "
                                   "AvisModel.default() loads (tests/test_urdf.py fails while they differ). "
                                   "This command writes only the one file named by --out: after changing "
                                   "nominal.toml, run it in the checkout for both, "
                                   "`avis urdf --out urdf/avis.urdf` and "
                                   "`avis urdf --out avis_mb/model/data/avis.urdf`.")
    common(p)
    p.add_argument("--out", default="-", help="output file (default: standard output); see above for the "
                                              "two copies of the shipped URDF")
    p.set_defaults(func=_cmd_urdf)

    from avis_mb.app import export, export_c, loops, plot_cli, study

    export.add_commands(sub)
    plot_cli.add_commands(sub)
    loops.add_commands(sub)
    study.add_commands(sub)
    export_c.add_commands(sub)

    args = parser.parse_args(argv)
    np.set_printoptions(precision=4, linewidth=120)
    try:
        return int(args.func(args))
    except BrokenPipeError:  # `avis check | head`: the reader left; stop quietly as a shell tool does
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # no second error at exit's flush
        return 141
    except AvisError as exc:  # bad input: one line; anything else is a bug and keeps its traceback
        from avis_mb.io.runlog import StorageError

        message = "; ".join(line.strip() for line in str(exc).splitlines() if line.strip())
        print(f"avis: error: {message or type(exc).__name__}", file=sys.stderr)
        return 1 if isinstance(exc, StorageError) else 2


if __name__ == "__main__":
    sys.exit(main())
