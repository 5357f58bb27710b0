"""Filtered-error parameter adaptation: Kalman (FeKF), RLS (FeRLS) and normalised LMS (FeLMS).

Thesis 3.5, (3.40)-(3.53).  The feedforward output is linear in its parameters,
``u = Psi w`` (3.40); with the filtered regressor ``Phi = N Psi_hat`` and the
filtered error ``e_f = N P2_hat^-1 e`` (3.46) the measurement model is
``e_f = Phi (w - w_hat) + noise``, and the Kalman recursion is

    S = Phi P Phi^T + R                      (3.47)
    K = P Phi^T S^-1                         (3.48)
    w_hat <- w_hat + K e_f                   (3.49)
    P <- P - K Phi P                         (3.50)
    P <- P + Q                               (3.51)-(3.52)

:class:`FeKF` is that general form (any Phi, full covariance).
:class:`FeKFBlock` is the efficient form (3.53) for the base's block-diagonal
Phi = kron(I_m, phi^T): one shared regressor phi, m covariances, scalar
innovations, no matrix inversion.  :class:`FeRLS` is recursive least squares
with a forgetting factor (the Kalman form with Q = 0 and a forgetting factor)
and :class:`FeLMS` the normalised LMS, both in the block form.

Safeguards (all forms): a non-finite error or regressor sample is skipped and
counted; parameters are clipped to optional bounds; an optional Stenlund-
Gustafsson anti-windup (thesis ref. [14]) replaces Q so that the covariance
tends to a chosen ``P_d`` in excited directions and stays put in unexcited
ones (no windup when excitation is poor); a divergence guard freezes the
adaptation (and reports it in ``frozen``/``freeze_reason``) when the
normalised innovation stays implausibly large or the parameters leave their
bounds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from avis_mb.model.errors import ConfigError

from ._kernels import fekf_block_layout, fekf_block_run, fekf_block_update
from .tuning import GUARDS, LAW, GuardTuning

__all__ = ["Safeguards", "FeKF", "FeKFBlock", "FeRLS", "FeLMS", "LAWS", "block_law"]

Array = NDArray[np.float64]
_NO_PD = np.zeros((0, 0, 0))


@dataclass(frozen=True)
class Safeguards:
    """Options shared by the adaptation laws.

    Attributes
    ----------
    lower, upper : ndarray or None
        Parameter bounds (shape of w); None: unbounded.
    divergence_ratio : float
        The guard trips when e_f^2 / S exceeds this in most of the last
        ``divergence_samples`` samples (a running share above one half; a consistent
        filter gives e_f^2 / S ~ 1).  A share, not a run of samples in a row, so that an
        oscillating divergence, whose error crosses zero, trips it too.  On a trip the
        parameters go back to their value before the alarm began.
    divergence_samples : int
        The guard's memory [samples].
    freeze_outside_bounds : bool
        Trip the guard (instead of clipping silently) when updates leave the bounds in most of
        the last ``bound_updates`` updates (a running share above ``GUARDS.trip_share``).
    bound_updates : int
        The memory of that share [updates] (1: trip at the first update that leaves the bounds).
    checkpoint_updates : int, optional
        Take a checkpoint of the parameters (and covariance) every this many updates while the
        guard is quiet; None: no checkpoints (a trip then reverts to the parameters before the
        alarm began and holds them).
    recover : bool
        With checkpoints: a trip restores the older of the last two checkpoints, multiplies its
        covariance by ``GUARDS.recover_p_shrink`` and resumes (at most ``GUARDS.max_recoveries``
        times); False: it restores and holds.
    tuning : GuardTuning
        The shares, recoveries and checkpoint interval above (default :data:`controllers.tuning.GUARDS`).
    """

    lower: Array | None = None
    upper: Array | None = None
    divergence_ratio: float = GUARDS.divergence_ratio
    divergence_samples: int = GUARDS.divergence_samples
    freeze_outside_bounds: bool = False
    bound_updates: int = 1
    checkpoint_updates: int | None = None
    recover: bool = True
    tuning: GuardTuning = GUARDS


class _Law:
    """Bookkeeping shared by the laws: skipped samples, freezing, bounds."""

    def __init__(self, w0: Array, guards: Safeguards | None) -> None:
        self.w = np.array(w0, dtype=float)
        self.guards = guards or Safeguards()
        self.skipped = 0
        self.updates = 0
        self.frozen = False
        self.freeze_reason = ""
        self._alarm = 0.0  # running share of recent samples with an implausible innovation
        self._strikes = 0  # 1 while an alarm episode lasts (the parameters before it are kept)
        self._at_bound = 0.0  # running share of recent updates that left the bounds
        self._w_good = self.w.copy()
        self._w_before = self.w.copy()
        self.events: list[tuple[int, str, str]] = []
        """What the guard did: (updates so far, cause, action), in order."""
        self.recoveries = 0
        self._checkpoints: list[tuple[int, Array, Array | None]] = []  # (updates, w, P): older first
        self._every = self.guards.checkpoint_updates or 0

    def _covariance(self) -> Array | None:
        """The law's covariance array (updated in place by the law), or None (a law without one)."""
        return getattr(self, "P", None)

    def checkpoint(self) -> None:
        """Take a checkpoint of the parameters and covariance now, as the only one (e.g. at switch-on)."""
        P = self._covariance()
        self._checkpoints = [(self.updates, self.w.copy(), None if P is None else P.copy())]

    def _maybe_checkpoint(self) -> None:
        """Every ``checkpoint_updates`` updates while the guard is quiet: keep (w, P) as the newest checkpoint."""
        every = self.guards.checkpoint_updates
        if every and self.updates % every == 0 and not self._strikes and self._alarm < self.guards.tuning.reset_share:
            P = self._covariance()
            self._checkpoints = self._checkpoints[-1:] + [(self.updates, self.w.copy(),
                                                           None if P is None else P.copy())]

    def trip(self, cause: str) -> None:
        """The guard trips: recover from the older checkpoint and resume, or (without one, or once
        ``GUARDS.max_recoveries`` are used, or with ``recover`` off) hold.

        Parameters
        ----------
        cause : str
            Why (recorded in :attr:`events` and, on a hold, in ``freeze_reason``).
        """
        if self.frozen:
            return
        g = self.guards
        if g.checkpoint_updates and self._checkpoints and g.recover and self.recoveries < g.tuning.max_recoveries:
            at, w, P = self._checkpoints[0]
            self.w[...] = w
            cov = self._covariance()
            if P is not None and cov is not None:
                cov[...] = P * g.tuning.recover_p_shrink
            self._checkpoints = [(at, self.w.copy(), None if cov is None else cov.copy())]
            self._alarm, self._strikes = 0.0, 0
            self.recoveries += 1
            self.events.append((self.updates, cause, f"recovered: the checkpoint of update {at} restored, "
                                                     f"covariance x{g.tuning.recover_p_shrink:g}, adapting on"))
            return
        if g.checkpoint_updates and self._checkpoints:
            at, w, _ = self._checkpoints[0]
            self.w[...] = w
            self.frozen, self.freeze_reason = True, cause
            self.events.append((self.updates, cause, f"held: the checkpoint of update {at} restored and kept"))
            return
        self.freeze(cause, revert=True)
        self.events.append((self.updates, cause, "held: parameters before the alarm restored and kept"))

    def _usable(self, phi: Array, e: Array) -> bool:
        if self.frozen:
            return False
        if not math.isfinite(phi.sum() + e.sum()):
            self.skipped += 1
            return False
        return True

    def _guard(self, ratio: float, clipped: int | None) -> None:
        """The divergence guard on the normalised innovation; ``clipped`` parameters were put back in
        their bounds (-1: the parameters became non-finite; None: the caller checks the bounds)."""
        g = self.guards
        above = ratio > g.divergence_ratio
        self._alarm += ((1.0 if above else 0.0) - self._alarm) / g.divergence_samples
        if above and not self._strikes:
            self._w_good[...] = self._w_before
            self._strikes = 1
        if self._alarm > self.guards.tuning.trip_share:
            self.trip(f"normalised innovation e^2/S > {g.divergence_ratio:g} in most of the last "
                      f"{g.divergence_samples} samples")
        elif self._alarm < self.guards.tuning.reset_share and not above:
            self._alarm, self._strikes = 0.0, 0
        if clipped is None:  # the caller checks the bounds (_check)
            return
        if self._bound_alarm(clipped > 0):
            self.trip(f"{clipped} parameter(s) left their bounds, in most of the last {g.bound_updates} update(s)")
        elif clipped < 0:
            self.trip("non-finite parameters")

    def _bound_alarm(self, outside: bool) -> bool:
        """Update the running share of updates that left the bounds; True when the guard should trip."""
        g = self.guards
        self._at_bound += ((1.0 if outside else 0.0) - self._at_bound) / max(g.bound_updates, 1)
        if self._at_bound < 1e-3:
            self._at_bound = 0.0
        if outside and g.freeze_outside_bounds and (g.bound_updates <= 1 or self._at_bound > g.tuning.trip_share):
            self._at_bound = 0.0
            return True
        return False

    def _check(self, ratio: float) -> None:
        g = self.guards
        self._guard(ratio, None)
        if g.lower is not None or g.upper is not None:
            lo = -np.inf if g.lower is None else g.lower
            hi = np.inf if g.upper is None else g.upper
            outside = (self.w < lo) | (self.w > hi)
            n_out = int(outside.sum())
            if self._bound_alarm(n_out > 0):
                self.trip(f"{n_out} parameter(s) left their bounds, in most of the last {g.bound_updates} update(s)")
            if n_out:
                np.clip(self.w, lo, hi, out=self.w)
        if not math.isfinite(self.w.sum()):
            self.trip("non-finite parameters")

    def freeze(self, reason: str, revert: bool = False) -> None:
        """Stop adapting; the parameters keep their last value, or with ``revert`` the last plausible one."""
        if not self.frozen:
            self.frozen, self.freeze_reason = True, reason
            if revert:
                good = self._w_good if self._strikes else self._w_before
                self.w[...] = good


class FeKF(_Law):
    """Filtered-error Kalman update, general form with the full covariance (3.47)-(3.52).

    Parameters
    ----------
    w0 : ndarray, shape (p,)
        Initial parameters.
    P0 : ndarray, shape (p, p)
        Initial covariance (the parameter uncertainty squared).
    R : ndarray, shape (m, m)
        Measurement noise covariance of the filtered error.
    Q : ndarray, shape (p, p)
        Process noise covariance (parameter drift per sample).
    forgetting : float
        lambda in (0, 1]; P <- (P - K Phi P) / lambda (1: none).
    P_d : ndarray, shape (p, p), optional
        Stenlund-Gustafsson anti-windup target: if given, Q is not added and
        P <- P - P Phi^T S^-1 Phi P + P_d Phi^T (Phi P_d Phi^T + R)^-1 Phi P_d.
    guards : Safeguards, optional
        Bounds in the shape of w and the divergence guard's settings (default: unbounded).
    """

    def __init__(self, w0: Array, P0: Array, R: Array, Q: Array | None = None, forgetting: float = 1.0,
                 P_d: Array | None = None, guards: Safeguards | None = None) -> None:
        super().__init__(w0, guards)
        p = self.w.size
        self.P = np.array(P0, dtype=float)
        self.R = np.atleast_2d(np.array(R, dtype=float))
        self.Q = np.zeros((p, p)) if Q is None else np.array(Q, dtype=float)
        self.forgetting = forgetting
        self.P_d = None if P_d is None else np.array(P_d, dtype=float)
        if self._every:
            self.checkpoint()

    def update(self, phi: Array, e: Array) -> Array:
        """One sample: filtered regressor Phi (m x p) and filtered error e_f (m). Returns w.

        Implements (3.47)-(3.52): S = Phi P Phi^T + R, K = P Phi^T S^-1, w <- w + K e_f,
        P <- (P - K Phi P) / lambda + Q; with ``P_d`` the Stenlund-Gustafsson update replaces
        forgetting and Q.  A non-finite sample is skipped (counted in ``skipped``), a frozen law
        does nothing; afterwards the divergence guard sees e_f^T S^-1 e_f / m and the bounds are
        applied.

        Parameters
        ----------
        phi : ndarray, shape (m, p) or (p,)
            Filtered regressor Phi = N Psi_hat (3.47), in the units of the output per parameter
            unit (a 1-D phi is one row).
        e : ndarray, shape (m,) or float
            Filtered error e_f = N P2_hat^-1 e (3.46), in the units of the feedforward output
            (e.g. [V] for the base, [A] for the stage).

        Returns
        -------
        ndarray, shape (p,)
            The parameters w_hat(k|k) (the law's own array, updated in place).
        """
        phi = np.atleast_2d(np.asarray(phi, dtype=float))
        e = np.atleast_1d(np.asarray(e, dtype=float))
        if not self._usable(phi, e):
            return self.w
        self._w_before = self.w.copy()
        P = self.P
        pht = P @ phi.T
        S = phi @ pht + self.R
        K = np.linalg.solve(S.T, pht.T).T  # P Phi^T S^-1
        self.w += K @ e
        if self.P_d is None:
            P -= K @ pht.T
            if self.forgetting != 1.0:
                P /= self.forgetting
            P += self.Q
        else:
            pdt = self.P_d @ phi.T
            Sd = phi @ pdt + self.R
            P -= K @ pht.T
            P += pdt @ np.linalg.solve(Sd, pdt.T)
        self.updates += 1
        self._check(float(e @ np.linalg.solve(S, e)) / max(len(e), 1))
        self._maybe_checkpoint()
        return self.w


class FeKFBlock(_Law):
    """Filtered-error Kalman, efficient form (3.53): m rows sharing one regressor phi.

    The parameters are W (m x p), row i driving output i, V = W phi; the
    covariance is block diagonal, one p x p block per row, the innovation of a
    row a scalar.  Equal to :class:`FeKF` with Phi = kron(I_m, phi^T) and a
    block-diagonal P0, Q and diagonal R.

    Parameters
    ----------
    W0 : ndarray, shape (m, p)
        Initial parameters, row i those of output i.
    P0 : ndarray, shape (m, p, p) or (p, p) (same for every row)
        Initial covariance per row (the parameter uncertainty squared).
    R : ndarray, shape (m,) or float
        Variance of each row's filtered error (its scalar measurement noise).
    Q : ndarray, shape (m, p, p) or (p, p), optional
        Process noise per sample; must be diagonal per row (the drift of each parameter).
    forgetting : float
        lambda in (0, 1] (1: none); ignored with ``P_d``.
    P_d : ndarray, shape (m, p, p) or (p, p), optional
        Stenlund-Gustafsson anti-windup target (replaces Q).
    guards : Safeguards, optional
        Bounds in the shape of W.
    step_max : float
        In (0, 1]: the largest share of its innovation one update may remove from a row's
        predicted error, phi^T P_i phi / s_i; a sample where the prior alone would exceed it gets
        its R raised to phi^T P_i phi (1 - step_max) / step_max (and its covariance update with
        it).  1 (default): the plain law.

    Raises
    ------
    ValueError
        For a Q that is not diagonal per row, or a step_max outside (0, 1].

    Notes
    -----
    ``P``, ``W`` and ``R`` are views into the law's state buffer and may be changed in place;
    Q, the forgetting factor, P_d and the guards are copied into it at construction (make a
    new law to change them).
    """

    def __init__(self, W0: Array, P0: Array, R: Array | float, Q: Array | None = None, forgetting: float = 1.0,
                 P_d: Array | None = None, guards: Safeguards | None = None, step_max: float = 1.0) -> None:
        if not 0.0 < step_max <= 1.0:
            raise ValueError(f"FeKFBlock: step_max must lie in (0, 1], got {step_max}")
        super().__init__(W0, guards)
        self.step_max = float(step_max)
        m, p = self.w.shape
        # the law's arrays are views into one buffer, handed to the compiled update as one argument
        layout = fekf_block_layout(m, p)
        self._S = np.zeros(layout["size"][0])
        for name, (offset, shape) in layout.items():
            if name != "size":
                setattr(self, "_" + name, self._S[offset:offset + int(np.prod(shape))].reshape(shape))
        self._W[...] = self.w
        self._W_before[...] = self.w
        self._W_prior[...] = self.w
        self._decay[...] = 1.0  # a random walk until set_drift_prior
        self.w = self._W  # the parameters live in the buffer from here on
        self.P = self._P
        self.P[...] = np.broadcast_to(np.asarray(P0, dtype=float), (m, p, p))
        self.R = self._R
        self.R[...] = np.broadcast_to(np.asarray(R, dtype=float), (m,))
        if Q is not None:
            q = np.array(np.broadcast_to(Q, (m, p, p)), dtype=float)
            self._Q[...] = np.diagonal(q, axis1=1, axis2=2)
            if not np.array_equal(q, np.stack([np.diag(d) for d in self._Q])):
                raise ValueError("FeKFBlock takes a diagonal Q per row (the drift of each parameter); "
                                 "use FeKF for a full one")
        self.forgetting = forgetting
        self.P_d = None if P_d is None else np.array(np.broadcast_to(P_d, (m, p, p)), dtype=float)
        g = self.guards
        self._lo[...] = np.broadcast_to(-np.inf if g.lower is None else g.lower, (m, p))
        self._hi[...] = np.broadcast_to(np.inf if g.upper is None else g.upper, (m, p))
        self._w_before = self._W_before
        self._ratio = g.divergence_ratio
        self._forget, self._pd = (forgetting, _NO_PD) if self.P_d is None else (1.0, self.P_d)
        if self._every:
            self.checkpoint()

    @property
    def W(self) -> Array:
        """The parameters, one row per output."""
        return self.w

    def block_view(self) -> tuple[Array, Array, Array, float, float, float, int]:
        """What a compiled loop needs to run this law's updates itself, as :meth:`update` does.

        It then owns :attr:`updates` and :attr:`skipped`, and hands the update back to :meth:`update`
        whenever the guard must judge one (see :attr:`guard_quiet`) or a checkpoint is due.

        Returns
        -------
        tuple
            (state buffer S, W (a view of S), P_d or an empty (0, 0, 0) array, forgetting factor, step
            cap, the guard's innovation ratio, checkpoint interval [updates], 0: none).
        """
        return self._S, self.w, self._pd, self._forget, self.step_max, self._ratio, self._every

    @property
    def guard_quiet(self) -> bool:
        """No alarm episode and no share of bound updates running: an update calls the guard only on a new alarm."""
        return not (self._strikes or self._at_bound)

    def kernel_args(self, phi: Array, e: Array) -> tuple:
        """The arguments of :func:`controllers._kernels.fekf_block_update` for this law (its state buffer).

        For callers that run the compiled update themselves (e.g. inside a compiled controller
        step); they then own the skip count and the divergence guard.

        Parameters
        ----------
        phi : ndarray, shape (p,)
            Shared filtered regressor (3.53).
        e : ndarray, shape (m,)
            Filtered errors e_f (3.46), one per row.

        Returns
        -------
        tuple
            (state buffer S, phi, e, forgetting factor, P_d or an empty (0, 0, 0) array, step cap).
        """
        return self._S, phi, e, self._forget, self._pd, self.step_max

    def limit_variance(self, var_max: Array) -> int:
        """Limit the variance of each parameter to ``var_max``, keeping the correlations: P_i <- D P_i D.

        D = diag(min(1, sqrt(var_max_ij / P_i,jj))) per row i, so P stays positive definite and a
        parameter already within its limit keeps its row and column.

        Parameters
        ----------
        var_max : ndarray, shape (m, p) or (p,)
            Largest variance of each parameter (in the law's units); inf: no limit.

        Returns
        -------
        int
            Number of parameters whose variance was reduced.
        """
        P = self.P
        diag = np.einsum("ijj->ij", P)
        lim = np.broadcast_to(np.asarray(var_max, dtype=float), diag.shape)
        d = np.where((diag > lim) & (diag > 0), np.sqrt(lim / np.where(diag > 0, diag, 1.0)), 1.0)
        P *= d[:, :, None]
        P *= d[:, None, :]
        return int(np.count_nonzero(d < 1.0))

    def set_drift_prior(self, var: Array, w: Array | None = None) -> int:
        """Make the drift a first-order Gauss-Markov process about ``w`` with stationary variance ``var``.

        The random walk of (3.52), w <- w + noise of variance Q per update, lets the variance of a
        parameter the regressor does not reach grow without bound, and its estimate wander with
        the correlated noise.  With this drift the time update is w <- w_p + a (w - w_p),
        P <- A P A + Q, A = diag(a), a = sqrt(1 - Q / var): its stationary variance is ``var``, so
        a parameter at ``var`` (nothing learnt) stays there and is drawn back to w_p, while one the
        data pin down (P << var) drifts as by the random walk (P_jj gains Q (1 - P_jj / var) per
        update) and is drawn back by a relative (1 - a) ~ Q / (2 var) per update only.

        Parameters
        ----------
        var : ndarray, shape (m, p) or (p,)
            Stationary variance of each parameter (in the law's units); inf, or 0 for a parameter
            without uncertainty: the random walk (a = 1).
        w : ndarray, shape (m, p), optional
            The drift's mean (default the current parameters).

        Returns
        -------
        int
            Number of parameters whose drift is no longer a random walk (a < 1).

        Raises
        ------
        ValueError
            For a law with the anti-windup target ``P_d``, which replaces Q.
        """
        if self.P_d is not None:
            raise ValueError("the Stenlund-Gustafsson anti-windup (P_d) replaces Q: no drift to set")
        var = np.broadcast_to(np.asarray(var, dtype=float), self._Q.shape)
        ok = np.isfinite(var) & (var > 0)
        with np.errstate(invalid="ignore", divide="ignore"):
            self._decay[...] = np.where(ok, np.sqrt(np.clip(1.0 - self._Q / np.where(ok, var, 1.0), 0.0, 1.0)), 1.0)
        self._W_prior[...] = self.w if w is None else np.broadcast_to(np.asarray(w, dtype=float), self._Q.shape)
        return int(np.count_nonzero(self._decay < 1.0))

    def repeat(self, phi: Array, e: Array, n: int) -> tuple[float, int]:
        """``n`` compiled updates with the same phi and e in one call (zero-excitation studies, benchmarks).

        Parameters
        ----------
        phi : ndarray, shape (p,)
            Filtered regressor.
        e : ndarray, shape (m,)
            Filtered errors.
        n : int
            Number of updates.

        Returns
        -------
        worst : float
            max_i e_i^2 / s_i of the last update.
        clipped : int
            Parameters clipped by the bounds in the last update (negative: see
            :func:`controllers._kernels.fekf_block_update`).

        Notes
        -----
        The divergence guard is not checked in between.
        """
        return fekf_block_run(n, self._S, phi, e, self._forget, self._pd, self.step_max)

    def update(self, phi: Array, e: Array) -> Array:
        """One sample: shared filtered regressor phi (p) and filtered errors e_f (m). Returns W.

        Runs the compiled kernel :func:`controllers._kernels.fekf_block_update`, which also
        checks the input and applies the bounds; the divergence guard is checked here.
        Implements (3.47)-(3.53) row by row with scalar innovations s_i = phi^T P_i phi + R_i.
        A non-finite sample is skipped (counted in ``skipped``); a frozen law does nothing.

        Parameters
        ----------
        phi : ndarray, shape (p,)
            Shared filtered regressor N psi_hat (3.53), in the units of the output per parameter unit.
        e : ndarray, shape (m,)
            Filtered errors e_f = N P2_hat^-1 e (3.46), one per row, in the units of the output
            (e.g. [V] for the base VCMs).

        Returns
        -------
        ndarray, shape (m, p)
            The parameters W (the law's own array, updated in place).

        Raises
        ------
        ValueError
            When the sizes of phi and e do not fit the law's m rows of p parameters.
        """
        if self.frozen:
            return self.w
        worst, clipped = fekf_block_update(self._S, phi, e, self._forget, self._pd, self.step_max)
        if clipped == -2:
            m, p = self.w.shape
            raise ValueError(f"FeKFBlock with {m} rows of {p} parameters got phi of {np.size(phi)} and "
                             f"e of {np.size(e)} entries")
        if worst != worst:  # NaN: a non-finite input, skipped
            self.skipped += 1
            return self.w
        self.updates += 1
        if worst > self._ratio or clipped or self._strikes or self._at_bound:  # work only after an alarm
            self._guard(worst, clipped)
        if self._every and self.updates % self._every == 0:
            self._maybe_checkpoint()
        return self.w


class FeRLS(FeKFBlock):
    """Filtered-error RLS with a forgetting factor, block form: the Kalman form with Q = 0.

    Classic recursion per row: k = P phi / (lambda + phi^T P phi),
    w <- w + k e, P <- (P - k phi^T P) / lambda (R = lambda, as in RLS).

    Parameters
    ----------
    W0 : ndarray, shape (m, p)
        Initial parameters, one row per output.
    P0 : ndarray, shape (p, p) or (m, p, p)
        Initial covariance per row.
    forgetting : float
        lambda in (0, 1] (default :data:`controllers.tuning.LAW`).
    guards : Safeguards, optional
        Bounds in the shape of W and the divergence guard's settings.
    R : ndarray, shape (m,) or float, optional
        The error variance the information is weighted by (default lambda, the textbook
        normalisation); with R the law is the Kalman form with Q = 0 and forgetting.

    Raises
    ------
    ConfigError
        A forgetting factor outside (0, 1].
    """

    def __init__(self, W0: Array, P0: Array, forgetting: float = LAW.rls_forgetting, guards: Safeguards | None = None,
                 R: Array | float | None = None) -> None:
        if not 0 < forgetting <= 1:
            raise ConfigError(f"FeRLS forgetting factor must be in (0, 1], got {forgetting}")
        super().__init__(W0, P0, R=forgetting if R is None else R, Q=None, forgetting=forgetting, guards=guards)


class FeLMS(_Law):
    """Filtered-error normalised LMS, block form: W_i <- W_i + mu e_i g_i / (eps + phi^T g_i), g_i = s_i^2 phi.

    With the per-parameter scales s (default 1) the step is taken in the coordinates W / s, in
    which the parameters are equally uncertain: plain NLMS on a regressor whose entries span
    orders of magnitude moves the well-excited parameters first and the others hardly at all.
    LMS has no innovation variance: with ``R`` the divergence guard tests e_i^2 / R_i (the
    error against the noise it should come down to) instead of e^2 / S; bounds and finiteness
    are checked.

    Parameters
    ----------
    W0 : ndarray, shape (m, p)
        Initial parameters, one row per output.
    mu : float
        Normalised step size in (0, 2) for stability (default :data:`controllers.tuning.LAW`).
    eps : float
        Regularisation of the normalisation [regressor units squared].
    guards : Safeguards, optional
        Bounds in the shape of W and the divergence guard's settings.
    scale : ndarray, shape (p,) or (m, p), optional
        Parameter scales s (e.g. their initial standard deviations).
    R : ndarray, shape (m,) or float, optional
        Error variance per row for the divergence guard; None: the guard only checks bounds.

    Raises
    ------
    ConfigError
        A step size outside (0, 2).
    """

    def __init__(self, W0: Array, mu: float = LAW.lms_step, eps: float = LAW.lms_eps, guards: Safeguards | None = None,
                 scale: Array | None = None, R: Array | float | None = None) -> None:
        if not 0 < mu < 2:
            raise ConfigError(f"FeLMS step size mu must be in (0, 2), got {mu}")
        super().__init__(W0, guards)
        self.mu, self.eps = mu, eps
        self._s2 = np.array(np.broadcast_to(1.0 if scale is None else np.asarray(scale, dtype=float) ** 2,
                                            self.w.shape), dtype=float)
        self._g = np.zeros_like(self.w)
        self._n = np.zeros(self.w.shape[0])
        self._inv_r = None if R is None else 1.0 / np.broadcast_to(np.asarray(R, dtype=float), self._n.shape)
        if self._every:
            self.checkpoint()

    @property
    def W(self) -> Array:
        """The parameters, one row per output."""
        return self.w

    def update(self, phi: Array, e: Array) -> Array:
        """One sample: shared filtered regressor phi (p) and filtered errors e_f (m). Returns W.

        W_i <- W_i + mu e_i g_i / (eps + phi^T g_i) with g_i = s_i^2 phi.  A non-finite sample
        is skipped (counted in ``skipped``), a frozen law does nothing; afterwards the divergence
        guard sees max_i e_i^2 / R_i (0 without ``R``) and the bounds are applied.

        Parameters
        ----------
        phi : ndarray, shape (p,)
            Shared filtered regressor, in the units of the output per parameter unit.
        e : ndarray, shape (m,)
            Filtered errors e_f = N P2_hat^-1 e (3.46), one per row, in the units of the output.

        Returns
        -------
        ndarray, shape (m, p)
            The parameters W (the law's own array, updated in place).
        """
        if not self._usable(phi, e):
            return self.w
        self._w_before[...] = self.w
        g, n = self._g, self._n
        np.multiply(self._s2, phi, out=g)
        np.dot(g, phi, out=n)
        n += self.eps
        np.divide(e, n, out=n)
        n *= self.mu
        g *= n[:, None]
        self.w += g
        self.updates += 1
        self._check(0.0 if self._inv_r is None else float(np.max(e * e * self._inv_r)))
        self._maybe_checkpoint()
        return self.w


LAWS = ("fekf", "ferls", "felms")
"""The block laws the adaptations can run: filtered-error Kalman, RLS and normalised LMS."""


def block_law(kind: str, W0: Array, P0: Array, R: Array | float, Q: Array | None = None,
              guards: Safeguards | None = None, forgetting: float = LAW.rls_forgetting,
              mu: float = LAW.lms_step, step_max: float = 1.0, eps: float = LAW.lms_eps) -> _Law:
    """A block law of the given ``kind`` (one of :data:`LAWS`) with the Kalman form's tuning.

    "fekf": :class:`FeKFBlock` (W0, P0, R, Q).  "ferls": :class:`FeRLS`, the Kalman form with
    Q = 0 and the forgetting factor, on the same P0 and R.  "felms": :class:`FeLMS` with the
    normalised step ``mu``, scaled by the standard deviations of P0, its guard on e^2 / R.

    Parameters
    ----------
    kind : str
        "fekf", "ferls" or "felms".
    W0 : ndarray, shape (m, p)
        Initial parameters, one row per output.
    P0 : ndarray, shape (m, p, p) or (p, p)
        Initial covariance (parameter uncertainty squared, in parameter units squared).
    R : ndarray, shape (m,) or float
        Variance of the filtered error per row (output units squared).
    Q : ndarray, shape (m, p, p) or (p, p), optional
        Diagonal process noise per sample (used by "fekf" only).
    guards : Safeguards, optional
        Bounds in the shape of W0 and the divergence guard's settings.
    forgetting : float
        RLS forgetting factor lambda in (0, 1] (used by "ferls" only).
    mu : float
        Normalised LMS step in (0, 2) (used by "felms" only).
    step_max : float
        The Kalman form's step cap (:class:`FeKFBlock`; used by "fekf" only, the baselines run as
        published).
    eps : float
        The normalised LMS step's guard against division by zero (used by "felms" only).

    Returns
    -------
    FeKFBlock, FeRLS or FeLMS
        The law, with ``update(phi, e)`` and ``W``.

    Raises
    ------
    ConfigError
        For an unknown ``kind``, a forgetting factor outside (0, 1] or a step outside (0, 2).
    ValueError
        For a Q that is not diagonal per row ("fekf").
    """
    if kind == "fekf":
        return FeKFBlock(W0, P0, R=R, Q=Q, guards=guards, step_max=step_max)
    if kind == "ferls":
        return FeRLS(W0, P0, forgetting=forgetting, guards=guards, R=R)
    if kind == "felms":  # the step in the coordinates the Kalman form's P0 makes equally uncertain
        m, p = np.shape(W0)
        P = np.broadcast_to(np.asarray(P0, dtype=float), (m, p, p))
        return FeLMS(W0, mu=mu, eps=eps, guards=guards, scale=np.sqrt(np.stack([np.diag(P[i]) for i in range(m)])), R=R)
    raise ConfigError(f"unknown adaptation law '{kind}'; choose one of {', '.join(LAWS)}")
