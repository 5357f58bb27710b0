"""Cross-checks of the equations of motion, and the derived feedforward (3.11).

:func:`cross_check` holds the Pinocchio model against the independent
augmented-form derivation, Pinocchio's constraint solver and finite
differences at random configurations; :func:`feedforward_equations` prints
(3.11) as the code derives it, next to the thesis's signs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from avis_mb.derivation import augmented as aug
from avis_mb.derivation.constrained import ConstrainedAvis
from avis_mb.model.coordinates import AXES, BASE, DYNAMIC, FLOOR
from avis_mb.model.integrators import rk4_step
from avis_mb.model.multibody import AvisModel
from avis_mb.model.parameters import AvisParameters

__all__ = ["CheckRow", "cross_check", "format_table", "random_state", "rel_err", "feedforward_equations",
           "free_vibration_energy", "linearize_fd"]

Array = NDArray[np.float64]


def rel_err(a: Array, b: Array) -> float:
    """max |a - b| / max |b| over all entries.

    Parameters
    ----------
    a : array_like
        Value under test (any shape, any unit).
    b : array_like
        Reference value, same shape and unit as ``a``.

    Returns
    -------
    float
        Relative error [-]; the denominator is floored at the smallest positive float.
    """
    a, b = np.asarray(a), np.asarray(b)
    return float(np.max(np.abs(a - b)) / max(np.max(np.abs(b)), np.finfo(float).tiny))


def random_state(model: AvisModel, rng: np.random.Generator, tilt: float = 0.5) -> tuple[Array, Array]:
    """A random configuration and velocity.

    Rotations uniform in +-``tilt`` rad, translations and stage/compliant
    offsets uniform within their joint limits; velocities of 0.1 m/s and
    1 rad/s scale.

    Parameters
    ----------
    model : AvisModel
        Model whose joint limits ``lower`` and ``upper`` [m, rad] bound the draw.
    rng : numpy.random.Generator
        Random number generator.
    tilt : float, optional
        Bound of the uniformly drawn floor and base angles [rad].

    Returns
    -------
    q : ndarray, shape (14,)
        Independent coordinates (3.5) [m, rad].
    v : ndarray, shape (14,)
        Velocities, normal with standard deviation 0.1 m/s and 1 rad/s [m/s, rad/s].
    """
    q = rng.uniform(model.lower, model.upper)
    rot = np.r_[3:6, 9:12]
    q[rot] = rng.uniform(-tilt, tilt, 6)
    v = rng.normal(size=14) * 0.1
    v[rot] *= 10.0
    return q, v


@dataclass(frozen=True)
class CheckRow:
    """One line of the cross-check table.

    Attributes
    ----------
    quantity : str
        What is checked (e.g. "mass matrix M (14x14)").
    reference : str
        What it is held against, with the thesis equation (e.g. "augmented (3.10)").
    error : float
        Worst relative error over the states, max|a - b| / max|b| [-].
    tolerance : float
        Largest accepted error [-].
    """

    quantity: str
    reference: str
    error: float
    tolerance: float

    @property
    def ok(self) -> bool:
        """Whether ``error`` is within ``tolerance``."""
        return self.error <= self.tolerance


def linearize_fd(model: AvisModel, q: Array, v: Array, tau: Array, rel_step: float = 1e-6) -> tuple[Array, Array, Array]:
    """A, B, E of :meth:`AvisModel.linearize` by central finite differences of forward_dynamics.

    The state is x = [q_d, v_d] of the 8 dynamic coordinates, the floor input
    w = [q_f, v_f], and the model is xd = [v_d, forward_dynamics(q, v, tau)].

    Parameters
    ----------
    model : AvisModel
        Model to linearise.
    q : ndarray, shape (14,)
        Independent coordinates at the linearisation point [m, rad].
    v : ndarray, shape (14,)
        Velocities at the linearisation point [m/s, rad/s].
    tau : ndarray, shape (8,)
        Generalised forces on the dynamic coordinates at that point [N, N m].
    rel_step : float, optional
        Difference step relative to max(1, max|z|) of the differentiated vector [-].

    Returns
    -------
    A : ndarray, shape (16, 16)
        d xd / d x [1/s, 1/s^2].
    B : ndarray, shape (16, 8)
        d xd / d tau [1/kg, 1/(kg m^2)].
    E : ndarray, shape (16, 12)
        d xd / d w [1/s, 1/s^2].
    """
    d = DYNAMIC
    x = np.concatenate([q[d], v[d]])
    w = np.concatenate([q[FLOOR], v[FLOOR]])

    def f(x: Array, u: Array, w: Array) -> Array:
        qq, vv = q.copy(), v.copy()
        qq[d], vv[d] = x[:8], x[8:]
        qq[FLOOR], vv[FLOOR] = w[:6], w[6:]
        return np.concatenate([vv[d], model.forward_dynamics(qq, vv, u)])

    def jac(fun, z: Array) -> Array:
        h = rel_step * max(1.0, float(np.max(np.abs(z))))
        cols = []
        for k in range(len(z)):
            dz = np.zeros_like(z)
            dz[k] = h
            cols.append((fun(z + dz) - fun(z - dz)) / (2 * h))
        return np.column_stack(cols)

    return (jac(lambda z: f(z, tau, w), x), jac(lambda z: f(x, z, w), tau), jac(lambda z: f(x, tau, z), w))


def free_vibration_energy(model: AvisModel, q0: Array, v0: Array, duration: float, dt: float) -> tuple[Array, Array]:
    """Total energy along an undamped, unforced free vibration with the floor fixed at zero.

    Integrates the 8 dynamic coordinates with :func:`rk4_step` at step ``dt``.
    Damping is removed from a copy of the parameters; ``q0``'s floor block is
    ignored (floor at rest at zero).

    Parameters
    ----------
    model : AvisModel
        Model whose parameters (damping removed) are integrated.
    q0 : ndarray, shape (14,)
        Initial coordinates [m, rad]; only the 8 dynamic ones are used.
    v0 : ndarray, shape (14,)
        Initial velocities [m/s, rad/s]; only the 8 dynamic ones are used.
    duration : float
        Length of the simulation [s].
    dt : float
        Integration step [s].

    Returns
    -------
    t : ndarray
        Times [s] (every 100th step).
    energy : ndarray
        Kinetic + gravity + spring energy at those times [J], gravity
        referenced to the rest configuration q = 0 (so the fixed floor's
        constant potential does not dilute the relative error).
    """
    p = model.params.with_values({
        "suspension.damping": [0.0] * 6, "stage.damping": 0.0, "compliant.damping": 0.0,
    })
    m = AvisModel(p)
    d = DYNAMIC
    q, v = np.zeros(14), np.zeros(14)
    tau = np.zeros(8)

    def f(_t: float, x: Array) -> Array:
        q[d], v[d] = x[:8], x[8:]
        return np.concatenate([x[8:], m.forward_dynamics(q, v, tau)])

    e_rest = m.potential_energy(np.zeros(14))

    def energy(x: Array) -> float:
        qq, vv = np.zeros(14), np.zeros(14)
        qq[d], vv[d] = x[:8], x[8:]
        return m.kinetic_energy(qq, vv) + m.potential_energy(qq) - e_rest

    x = np.concatenate([q0[d], v0[d]])
    n = int(round(duration / dt))
    ts, es = [0.0], [energy(x)]
    for k in range(n):
        x = rk4_step(f, k * dt, x, dt)
        if (k + 1) % 100 == 0:
            ts.append((k + 1) * dt)
            es.append(energy(x))
    return np.array(ts), np.array(es)


def cross_check(model: AvisModel, n: int = 25, seed: int = 0, tilt: float = 0.5) -> list[CheckRow]:
    """Pinocchio against the independent derivations at ``n`` random states.

    Rows: mass matrix and forces against the augmented-form reduction (3.10),
    forward dynamics against the augmented KKT solve (3.4), the reduced form
    (3.9) and Pinocchio's rigid-constraint solver on free bodies, the
    linearisation against central finite differences, and the derived (3.11)
    against Pinocchio inverse dynamics with the base at zero.  Each error is
    the worst over the states of max|a - b| / max|b|.

    Parameters
    ----------
    model : AvisModel
        Pinocchio model under test; its parameters feed the independent derivations.
    n : int, optional
        Number of random states (the linearisation is checked at the first five).
    seed : int, optional
        Seed of the random number generator.
    tilt : float, optional
        Bound of the random floor and base angles [rad], see :func:`random_state`.

    Returns
    -------
    list of CheckRow
        Twelve rows, one per quantity, with error and tolerance.
    """
    p = model.params
    rng = np.random.default_rng(seed)
    constrained = ConstrainedAvis(p)
    err: dict[str, float] = {}

    def worst(key: str, e: float) -> None:
        err[key] = max(err.get(key, 0.0), e)

    d = DYNAMIC
    n_lin = min(n, 5)
    for k in range(n):
        q, v = random_state(model, rng, tilt)
        tau = rng.normal(size=8) * 10.0
        a_f = rng.normal(size=6)
        m_pin, m_aug = model.mass_matrix(q), aug.reduced_mass_matrix(p, q)
        worst("M", rel_err(m_pin, m_aug))
        worst("M_dd", rel_err(m_pin[np.ix_(d, d)], m_aug[np.ix_(d, d)]))
        h_pin, h_aug = model.bias_forces(q, v), -aug.reduced_forces(p, q, v)
        worst("h", rel_err(h_pin, h_aug))
        worst("h_d", rel_err(h_pin[d], h_aug[d]))
        hv_pin = h_pin - model.bias_forces(q, np.zeros(14))
        hv_aug = h_aug + aug.reduced_forces(p, q, np.zeros(14))
        worst("h_v", rel_err(hv_pin, hv_aug))
        k_hat, d_hat = aug.reduced_stiffness_damping(p)
        worst("KD", rel_err(model.spring_damper_forces(q, v), k_hat @ q + d_hat @ v))
        a_pin = model.forward_dynamics(q, v, tau, a_f)
        worst("fd_kkt", rel_err(a_pin, aug.kkt_forward_dynamics(p, q, v, tau, a_f)))
        worst("fd_red", rel_err(a_pin, aug.reduced_forward_dynamics(p, q, v, tau, a_f)))
        worst("fd_con", rel_err(a_pin, constrained.forward_dynamics(q, v, tau)))
        a = np.zeros(14)
        a[FLOOR] = a_f
        a[d] = a_pin
        worst("id", rel_err(model.inverse_dynamics(q, v, a)[d], np.r_[tau]))
        if k < n_lin:
            lin = model.linearize(q, v, tau)
            fd_a, fd_b, fd_e = linearize_fd(model, q, v, tau)
            worst("lin", max(rel_err(lin.A, fd_a), rel_err(lin.B, fd_b), rel_err(lin.E, fd_e)))
        # (3.11): base held at zero, floor and stage moving
        q0, v0, a0 = np.zeros(14), np.zeros(14), np.zeros(14)
        q0[FLOOR], v0[FLOOR], a0[FLOOR] = q[FLOOR], v[FLOOR], a_f
        q0[12], v0[12], a0[12] = q[12], v[12], rng.normal()
        f_pin = model.inverse_dynamics(q0, v0, a0)[BASE]
        f_aug = aug.feedforward_forces(p, q[FLOOR], v[FLOOR], a_f, (q[12], v[12], a0[12]))
        worst("ff", rel_err(f_aug, f_pin))
    rows = [
        CheckRow("mass matrix M (14x14)", "augmented (3.10)", err["M"], 1e-9),
        CheckRow("mass matrix, dynamic 8x8 block", "augmented (3.10)", err["M_dd"], 1e-9),
        CheckRow("bias forces h = C qd + g (14)", "augmented -Q_hat (3.10)", err["h"], 1e-9),
        CheckRow("bias forces, dynamic rows", "augmented -Q_hat (3.10)", err["h_d"], 1e-9),
        CheckRow("velocity terms C(q, qd) qd", "augmented (3.10)", err["h_v"], 1e-9),
        CheckRow("spring/damper K q + D qd", "K_hat, D_hat (3.10)", err["KD"], 1e-12),
        CheckRow("forward dynamics (tree, ABA)", "augmented KKT (3.4)", err["fd_kkt"], 1e-9),
        CheckRow("forward dynamics (tree, ABA)", "reduced form (3.9)", err["fd_red"], 1e-9),
        CheckRow("forward dynamics (tree, ABA)", "pin.constraintDynamics, free bodies", err["fd_con"], 1e-9),
        CheckRow("inverse dynamics (RNEA)", "forward dynamics round trip", err["id"], 1e-9),
        CheckRow("linearize A, B, E (analytic)", "central finite differences", err["lin"], 1e-6),
        CheckRow("feedforward (3.11) derived", "Pinocchio RNEA, base at zero", err["ff"], 1e-9),
    ]
    return rows


def format_table(rows: list[CheckRow], n: int, tilt: float) -> str:
    """Markdown table of :func:`cross_check` rows.

    Parameters
    ----------
    rows : list of CheckRow
        Rows returned by :func:`cross_check`.
    n : int
        Number of random states they were computed at (for the caption).
    tilt : float
        Bound of the random angles [rad] (for the caption).

    Returns
    -------
    str
        Caption and table, one row per check, marked "ok" or "FAIL".
    """
    out = [f"Cross-checks at {n} random states (rotations up to {tilt} rad, offsets up to the joint limits);",
           "error = worst max|a - b| / max|b|.", "",
           "| quantity | held against | error | tolerance | |", "| --- | --- | --- | --- | --- |"]
    for r in rows:
        out.append(f"| {r.quantity} | {r.reference} | {r.error:.2e} | {r.tolerance:.0e} | {'ok' if r.ok else 'FAIL'} |")
    return "\n".join(out)


_THESIS_SIGNS = {  # sign of each term in the thesis's (3.11), base rows x y z Tx Ty Tz
    (0, "dx_m''"): +1, (4, "dx_m"): +1, (4, "dx_m''"): -1, (2, "dz_c''"): +1,
    **{(ax, f"{n}"): -1 for ax, n in enumerate(("x_f", "y_f", "z_f", "theta_fx", "theta_fy", "theta_fz"))},
    **{(ax, f"{n}'"): -1 for ax, n in enumerate(("x_f", "y_f", "z_f", "theta_fx", "theta_fy", "theta_fz"))},
}


def _symbols(p: AvisParameters) -> list[tuple[str, float]]:
    axes = AXES
    hm = p.stage.body.height - p.base.height
    hc = p.compliant.body.height - p.base.height
    mm, mc, g = p.stage.body.mass, p.compliant.body.mass, p.gravity
    syms = [(f"k_f,{a}", k) for a, k in zip(axes, p.suspension.stiffness)]
    syms += [(f"d_f,{a}", c) for a, c in zip(axes, p.suspension.damping)]
    syms += [("m_m", mm), ("m_c", mc), ("m_m g", mm * g), ("m_c g", mc * g), ("m_m (h_m - h_i)", mm * hm),
             ("m_c (h_c - h_i)", mc * hc), ("(m_i + m_m + m_c) g", (p.base.mass + mm + mc) * g)]
    return syms


def _name(value: float, syms: list[tuple[str, float]]) -> tuple[str, int] | None:
    for label, s in syms:
        if s != 0.0 and abs(abs(value) - abs(s)) <= 1e-9 * abs(s):
            return label, int(np.sign(value))
    return None


def feedforward_equations(p: AvisParameters) -> str:
    """(3.11) as derived by the code, one line per base axis, with the thesis's signs compared.

    The coefficients come from :func:`avis_mb.derivation.augmented.feedforward_linear_map`
    (numbers); each is named by the parameter expression it equals to 1e-9.

    Parameters
    ----------
    p : AvisParameters
        System parameters the coefficients are derived from.

    Returns
    -------
    str
        Text, two lines per base axis: the named terms (signs the thesis prints
        differently marked "[thesis: sign flipped]") and the numeric coefficients [N, N m per signal unit].
    """
    a, f0 = aug.feedforward_linear_map(p)
    syms = _symbols(p)
    lhs = ("F_i,x", "F_i,y", "F_i,z", "T_i,x", "T_i,y", "T_i,z")
    lines = ["Feedforward forces (3.11) derived from the augmented form, base state at zero",
             "(' = d/dt; signs as derived, '[thesis: sign flipped]' marks where the printed (3.11) differs):", ""]
    for ax in range(6):
        terms: list[str] = []
        numbers: list[str] = []
        for col, sig in enumerate(aug.FEEDFORWARD_SIGNALS):
            c = a[ax, col]
            if abs(c) < 1e-12 * max(1.0, float(np.max(np.abs(a[ax])))):
                continue
            named = _name(c, syms)
            label = named[0] if named else f"{abs(c):.6g}"
            sign = "-" if c < 0 else "+"
            thesis = _THESIS_SIGNS.get((ax, sig))
            flag = " [thesis: sign flipped]" if thesis is not None and thesis != np.sign(c) else ""
            terms.append(f"{sign} {label} {sig}{flag}")
            numbers.append(f"{c:+.6g} {sig}")
        if abs(f0[ax]) > 1e-12:
            named = _name(f0[ax], syms)
            terms.append(f"{'-' if f0[ax] < 0 else '+'} {named[0] if named else f'{abs(f0[ax]):.6g}'}")
            numbers.append(f"{f0[ax]:+.6g}")
        body = " ".join(terms).lstrip("+ ") if terms else "0"
        lines.append(f"  {lhs[ax]} = {body}")
        lines.append(f"  {'':5}   = {' '.join(numbers)}")
    return "\n".join(lines)
