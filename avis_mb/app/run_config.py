"""A run from one file: the TOML run configuration of ``avis simulate --config`` and ``avis config show``.

One file holds everything a run needs, in sections::

    [run]          scenario, plant ("ideal" | "experiment"), duration [s], seed, settle [s], substeps
    [floor]        level ("VC-A".."VC-E" | "none"), axes
    [reference]    stroke [m, peak to peak], frequency_hz [Hz]
    [plant]        params (a parameter file, "nominal", "experiment" or "auto": by [run] plant),
                   set = {"key" = value} changes, noise, base_force_rms [N, N m], resistance_drift [1/min]
    [controller]   params (as [plant], or "plant": the plant's file), set = {...}, floor_prediction
    [adaptation]   fraction, start [s], r [A^2], base, base_r [V^2], q_resistance, band_hz [Hz], form,
                   law, rls_forgetting, lms_step, base_gains, p2_base
    [log]          every, channels, compression
    [tuning.BLOCK] every controller tuning (:class:`controllers.tuning.Tunings`), by name

Keys left out keep their defaults; :func:`show` writes every key with its default, and the
tunings with their unit and source.  Paths in the file are relative to the file.  A run's log
stores its configuration with the parameter values themselves (``[plant.values]``,
``[controller.values]``), so :func:`read_text` of that text reruns it bit for bit whatever the
parameter files hold by then.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

from avis_mb.model.errors import ConfigError
from avis_mb.model.parameters import AvisParameters, NOMINAL_PATH, load_parameters, parameters_from_tree
from controllers.tuning import Tunings, tuning_table

from .scenarios import EXPERIMENT_PATH, TUNING_OPTIONS, SimulationConfig

__all__ = ["RunSpec", "FIELDS", "read_run_config", "read_text", "show", "spec_from_log"]

FIELDS: dict[str, dict[str, str]] = {
    "run": {"scenario": "scenario", "plant": "plant", "duration": "duration", "seed": "seed", "settle": "settle_s",
            "substeps": "substeps"},
    "floor": {"level": "floor_level", "axes": "floor_axes"},
    "reference": {"stroke": "stroke", "frequency_hz": "frequency_hz"},
    "plant": {"noise": "noise", "base_force_rms": "base_force_rms", "resistance_drift": "resistance_drift"},
    "controller": {"floor_prediction": "floor_prediction"},
    "adaptation": {"fraction": "adapt_fraction", "start": "adapt_start_s", "r": "adapt_r", "base": "adapt_base",
                   "base_r": "base_adapt_r", "q_resistance": "base_q_resistance", "band_hz": "base_band_hz",
                   "form": "adapt_form", "law": "adapt_law", "rls_forgetting": "rls_forgetting",
                   "lms_step": "lms_step", "base_gains": "base_gains", "p2_base": "p2_base"},
    "log": {"every": "log_every", "channels": "log_channels", "compression": "log_compression"},
}
"""Section -> key of the file -> field of :class:`SimulationConfig`."""

UNITS = {"duration": "s", "settle": "s", "stroke": "m, peak to peak", "frequency_hz": "Hz", "base_force_rms": "N, N m",
         "resistance_drift": "relative change per minute", "start": "s", "r": "A^2", "base_r": "V^2",
         "band_hz": "Hz", "q_resistance": "1 per sample"}
"""Units of the keys, written as comments by :func:`show`."""

_TUPLES = {"floor_axes", "base_band_hz", "log_channels"}
_PARAM_KEYS = {"params", "set", "values"}


@dataclass(frozen=True)
class RunSpec:
    """A resolved run: its :class:`SimulationConfig` and where the plant's and controller's parameters come from.

    Attributes
    ----------
    config : SimulationConfig
        Scenario, run, floor, reference, adaptation, log and tunings.
    plant_params, controller_params : str
        A parameter file, "nominal", "experiment" or "auto" ([run] plant's set); the controller's
        also "plant" (the plant's file).
    plant_set, controller_set : dict
        Dotted-key changes on top (``{"stage.mass": 0.2}``).
    plant_values, controller_values : dict or None
        The parameter trees themselves (a stored run's), used instead of the files when given.
    """

    config: SimulationConfig = field(default_factory=SimulationConfig)
    plant_params: str = "auto"
    controller_params: str = "plant"
    plant_set: dict[str, Any] = field(default_factory=dict)
    controller_set: dict[str, Any] = field(default_factory=dict)
    plant_values: dict[str, Any] | None = None
    controller_values: dict[str, Any] | None = None

    def parameters(self) -> tuple[AvisParameters, AvisParameters]:
        """The plant's and the controller's parameter sets.

        Returns
        -------
        (AvisParameters, AvisParameters)
            The simulated plant's (the truth) and the controller's model.

        Raises
        ------
        avis_mb.model.parameters.ParameterError
            A file that cannot be read, an unknown key or a bad value (naming file and key).
        """
        def load(name: str, values: dict | None, changes: dict, what: str) -> AvisParameters:
            if values is not None:
                params = parameters_from_tree(values, f"{what} values of the run configuration")
            else:
                params = load_parameters(_parameter_path(name, self.config.plant))
            return params.with_values(changes) if changes else params

        plant = load(self.plant_params, self.plant_values, self.plant_set, "[plant]")
        ctrl_name = self.plant_params if self.controller_params == "plant" else self.controller_params
        ctrl_values = self.plant_values if self.controller_params == "plant" and self.controller_values is None \
            else self.controller_values
        controller = load(ctrl_name, ctrl_values, self.controller_set, "[controller]")
        return plant, controller

    def with_options(self, options: Mapping[str, Any]) -> "RunSpec":
        """A copy with command-line options over the file's values.

        Parameters
        ----------
        options : mapping
            :class:`SimulationConfig` fields, and ``plant_params``, ``controller_params``, ``plant_set``,
            ``controller_set`` (merged into the file's changes), ``tuning`` (merged).

        Returns
        -------
        RunSpec
        """
        options = dict(options)
        spec = dataclasses.replace(self, **{k: options.pop(k) for k in ("plant_params", "controller_params")
                                            if k in options})
        plant_set = {**spec.plant_set, **options.pop("plant_set", {})}
        controller_set = {**spec.controller_set, **options.pop("controller_set", {})}
        tuning = {**spec.config.tuning, **options.pop("tuning", {})}
        config = dataclasses.replace(spec.config, tuning=tuning, **options)
        values = {} if "plant_params" not in options else {"plant_values": None}
        return dataclasses.replace(spec, config=config, plant_set=plant_set, controller_set=controller_set, **values)


def _parameter_path(name: str, plant: str) -> Path:
    if name == "auto":
        return EXPERIMENT_PATH if plant == "experiment" else NOMINAL_PATH
    return {"nominal": NOMINAL_PATH, "experiment": EXPERIMENT_PATH}.get(name, Path(name))


def read_run_config(path: str | Path) -> RunSpec:
    """Read and check a run configuration file.

    Parameters
    ----------
    path : str or Path
        The TOML file; its relative paths (parameter files, ``p2_base``) are taken from its folder.

    Returns
    -------
    RunSpec

    Raises
    ------
    ConfigError
        The file cannot be read or is not TOML, or a section, key or value is unknown or of the wrong
        type; the message names the file and the key.
    """
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read the run configuration ({exc.strerror})") from None
    return read_text(text, str(path), path.parent)


def read_text(text: str, source: str = "<run configuration>", folder: Path | None = None) -> RunSpec:
    """A :class:`RunSpec` from the text of a run configuration (see :func:`read_run_config`).

    Parameters
    ----------
    text : str
        TOML.
    source : str
        Where it comes from, for the error messages.
    folder : Path, optional
        The folder relative paths are taken from (default: as given).

    Returns
    -------
    RunSpec

    Raises
    ------
    ConfigError
        As :func:`read_run_config`.
    """
    try:
        tree = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{source}: not valid TOML: {exc}") from None
    known = set(FIELDS) | {"tuning"}
    for section in tree:
        if section not in known:
            raise ConfigError(f"{source}: unknown section [{section}]; the sections are {', '.join(sorted(known))}")
    values: dict[str, Any] = {}
    for section, keys in FIELDS.items():
        table = tree.get(section, {})
        if not isinstance(table, dict):
            raise ConfigError(f"{source}: [{section}] must be a table")
        allowed = set(keys) | (_PARAM_KEYS if section in ("plant", "controller") else set())
        for key, value in table.items():
            if key not in allowed:
                raise ConfigError(f"{source}: unknown key '{key}' in [{section}]; it has {', '.join(sorted(allowed))}")
            if key in keys:
                name = keys[key]
                values[name] = tuple(value) if name in _TUPLES and isinstance(value, list) else value
    if "p2_base" in values and folder is not None and not Path(values["p2_base"]).is_absolute():
        values["p2_base"] = str(folder / values["p2_base"])
    tuning = {}
    for block, table in tree.get("tuning", {}).items():
        if not isinstance(table, dict):
            raise ConfigError(f"{source}: [tuning.{block}] must be a table of tunings")
        tuning.update({f"{block}.{k}": v for k, v in table.items()})
    Tunings().with_values(tuning, f"{source}: [tuning]")  # names the file: unknown block, field or value
    for key in tuning:
        if key in TUNING_OPTIONS:
            raise ConfigError(f"{source}: [tuning] {key} is the option {TUNING_OPTIONS[key]}; set it in [adaptation]")
    try:
        config = SimulationConfig(**values, tuning=tuning)
    except TypeError as exc:
        raise ConfigError(f"{source}: {exc}") from None
    parts: dict[str, Any] = {}
    for section in ("plant", "controller"):
        table = tree.get(section, {})
        name = table.get("params", "auto" if section == "plant" else "plant")
        if not isinstance(name, str):
            raise ConfigError(f"{source}: [{section}] params must be a file name or nominal/experiment/auto")
        if name not in ("auto", "plant", "nominal", "experiment") and folder is not None and not Path(name).is_absolute():
            name = str(folder / name)
        changes = table.get("set", {})
        if not isinstance(changes, dict):
            raise ConfigError(f"{source}: [{section}] set must be a table of parameter changes")
        parts[f"{section}_params"] = name
        parts[f"{section}_set"] = _flatten(changes)
        parts[f"{section}_values"] = table.get("values")
    return RunSpec(config=config, **parts)


def _flatten(tree: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """``{"stage": {"mass": 0.2}}`` and ``{"stage.mass": 0.2}`` both as ``{"stage.mass": 0.2}``."""
    out: dict[str, Any] = {}
    for key, value in tree.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(_flatten(value, name + "."))
        else:
            out[name] = value
    return out


def show(spec: RunSpec, parameters: tuple[AvisParameters, AvisParameters] | None = None) -> str:
    """The resolved run configuration as TOML: every key with its value, units and tunings' sources as comments.

    Parameters
    ----------
    spec : RunSpec
        The run.
    parameters : (AvisParameters, AvisParameters), optional
        The plant's and controller's parameter sets, written in as ``[plant.values]`` and
        ``[controller.values]`` (a run log's copy: it reruns whatever the files hold later).

    Returns
    -------
    str
        TOML that :func:`read_text` reads back to the same run.
    """
    config = spec.config
    lines = ["# avis run configuration (avis config show); units in the comments, tunings with their sources", ""]
    for section, keys in FIELDS.items():
        lines.append(f"[{section}]")
        if section in ("plant", "controller"):
            lines.append(f"params = {_value(spec.plant_params if section == 'plant' else spec.controller_params)}")
        for key, name in keys.items():
            value = getattr(config, name)
            if value is None:
                lines.append(f"# {key}: not set (default)")
                continue
            unit = f"  # {UNITS[key]}" if key in UNITS else ""
            lines.append(f"{key} = {_value(value)}{unit}")
        if section in ("plant", "controller"):
            changes = spec.plant_set if section == "plant" else spec.controller_set
            lines.append(f"[{section}.set]")
            lines += [f'"{k}" = {_value(v)}' for k, v in changes.items()]
            if parameters is not None:
                tree = (parameters[0] if section == "plant" else parameters[1]).to_dict()
                lines += _tables(f"{section}.values", tree)
        lines.append("")
    tunings = config.tunings()
    changed = Tunings().with_values(config.tuning).changes()
    block = None
    for name, _, unit, source in tuning_table():
        b, _, attr = name.partition(".")
        b = b.lower()
        if b != block:
            lines += ["", f"[tuning.{b}]"]
            block = b
        value = getattr(getattr(tunings, b), attr)
        key = f"{b}.{attr}"
        prefix = "# " if key in TUNING_OPTIONS else ""  # set in [adaptation]
        mark = "  (changed)" if key in changed else ""
        lines.append(f"{prefix}{attr} = {_value(value)}  # {unit}; {source}{mark}"
                     + ("; set as an option in [adaptation]" if prefix else ""))
    extra = {k: v for k, v in config.extra.items()}
    if extra:
        lines.append("# extra (not read back): " + ", ".join(f"{k}={v!r}" for k, v in extra.items()))
    return "\n".join(lines) + "\n"


def _tables(name: str, tree: Mapping[str, Any]) -> list[str]:
    """A nested dict as TOML tables ``[name]``, ``[name.sub]``."""
    plain = {k: v for k, v in tree.items() if not isinstance(v, dict)}
    out = [f"[{name}]"] + [f"{k} = {_value(v)}" for k, v in plain.items()]
    for k, v in tree.items():
        if isinstance(v, dict):
            out += _tables(f"{name}.{k}", v)
    return out


def _value(value: Any) -> str:
    """One TOML value: bool, int, float (exact: repr), string, array."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        return ("inf" if value > 0 else "-inf") if math.isinf(value) else repr(value)
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_value(v) for v in value) + "]"
    if hasattr(value, "item"):  # numpy scalar
        return _value(value.item())
    raise ConfigError(f"run configuration: cannot write {value!r} ({type(value).__name__}) as TOML")


def spec_from_log(log_attrs: Mapping[str, Any], source: str) -> RunSpec:
    """The run configuration a log stores (its ``run_config`` attribute).

    Parameters
    ----------
    log_attrs : mapping
        The log's attributes (:func:`avis_mb.io.runlog.read_log`'s ``"attrs"``).
    source : str
        The log's path, for the error message.

    Returns
    -------
    RunSpec

    Raises
    ------
    ConfigError
        A log without it (written before run configurations, or not by ``avis simulate``).
    """
    text = log_attrs.get("run_config")
    if not isinstance(text, str):
        raise ConfigError(f"{source}: the log holds no run configuration (written by avis simulate of a later version)")
    return read_text(text, f"{source} (run_config)")
