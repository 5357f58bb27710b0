"""avis_mb: the multibody core of avis, in layers that import only downward.

- :mod:`avis_mb.model`: parameters, URDF, the Pinocchio model, the compiled twin of its equations;
- :mod:`avis_mb.derivation`: the thesis's augmented form and the cross-checks (model only);
- :mod:`avis_mb.sim`: the simulated plant, its sensors and actuators, floor motion (model);
- :mod:`avis_mb.io`: the I/O interface, loop runner, run logs, network, replay, pacing (model, sim);
- :mod:`avis_mb.viewer`: the meshcat viewer (model, run logs);
- :mod:`avis_mb.app`: scenarios, CLI, summaries and figures, the one layer that wires
  ``controllers``, ``identification`` and a plant together.

The model's public API is re-exported here, with the error family (:class:`AvisError`, the base of
every error raised for bad input, and :class:`ConfigError`).
"""

from avis_mb.model import (
    DEFAULT_URDF,
    AvisError,
    AvisModel,
    AvisParameters,
    ConfigError,
    Linearization,
    ParameterError,
    Q_NAMES,
    UrdfError,
    load_parameters,
    nominal_parameters,
    urdf_from_parameters,
    validate_urdf,
)

__all__ = [
    "AvisError",
    "AvisModel",
    "AvisParameters",
    "ConfigError",
    "DEFAULT_URDF",
    "Linearization",
    "ParameterError",
    "Q_NAMES",
    "UrdfError",
    "load_parameters",
    "nominal_parameters",
    "urdf_from_parameters",
    "validate_urdf",
]
