"""The error family of avis: every error the package raises for bad input derives from :class:`AvisError`.

Bad input is anything a user gives the package: a parameter file or value, a URDF, a scenario
or command-line option, a run log, a packet from the network, a reference or an identification
setting.  Each family keeps a second, built-in base (mostly :class:`ValueError`), so code that
catches the built-in type still catches it; ``except AvisError`` catches all of them and nothing
else.  A programming mistake inside the package (an array of the wrong shape passed between its
own functions, a broken invariant) is not an :class:`AvisError`: it keeps its built-in type and
its traceback.

The ``avis`` command prints an :class:`AvisError` as one line, ``avis: error: <message>``, and
exits with status 2; any other exception keeps its traceback.

This module sits in the bottom layer (:mod:`avis_mb.model`) and imports nothing, so every layer
and ``controllers`` and ``identification`` can derive their errors from it.
"""

from __future__ import annotations

__all__ = ["AvisError", "ConfigError"]


class AvisError(Exception):
    """Base of every error avis raises for bad input; the message names what is wrong.

    Subclasses: :class:`ConfigError`, :class:`avis_mb.model.parameters.ParameterError`,
    :class:`avis_mb.model.urdf.UrdfError`, :class:`avis_mb.app.scenarios.ScenarioError`,
    :class:`avis_mb.io.protocol.PacketError`, :class:`avis_mb.io.runlog.LogError`,
    :class:`avis_mb.viewer.view.ViewerError`, :class:`controllers.reference.ReferenceError`,
    :class:`identification.frf.IdentificationError`.
    """


class ConfigError(AvisError, ValueError):
    """An option or setting outside its allowed values (a name not among the choices, a band,
    a gain, a backend, an address that cannot be bound) where no more specific family fits."""
