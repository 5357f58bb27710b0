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

from avis_mb import model as _model
from avis_mb.model import *  # noqa: F401,F403 - the model's public API, listed once in avis_mb.model

__all__ = list(_model.__all__)
