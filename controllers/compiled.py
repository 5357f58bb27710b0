"""The controllers' compiled per-sample kernels, for a closed loop that runs blocks of samples in one call.

The kernels the controller blocks call every sample (:mod:`controllers._kernels`), by the names a
compiled loop of the application layer (:mod:`avis_mb.app.block_loop`) calls them with, on the
blocks' own state buffers.
"""

from ._kernels import (base_error_step, controller_core_nl_step, controller_core_step, fekf_block_update,
                       filter_bank_step, subtract_prediction)
from ._ff_kernel import stage_jacobian
from .feedforward import extended_gains_into
from .leg_frames import transform_into

__all__ = ["base_error_step", "controller_core_nl_step", "controller_core_step", "fekf_block_update",
           "filter_bank_step", "subtract_prediction", "transform_into", "stage_jacobian", "extended_gains_into"]
