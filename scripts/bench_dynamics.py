"""Per-call cost of the dynamics from Python: Pinocchio model vs the augmented-form path.

Prints the median over many calls (after a warm-up) of mass_matrix,
forward_dynamics, inverse_dynamics and linearize of ``AvisModel``, next to the
same quantity computed by the augmented-form derivation (``avis_mb.derivation.augmented``)
and by Pinocchio's constraint solver on free bodies, and the ratio.  A 9 kHz
sample leaves 111 us.

    python scripts/bench_dynamics.py [--calls 3000]
"""

from __future__ import annotations

import argparse

import numpy as np

from avis_mb import AvisModel
from avis_mb.derivation import augmented as aug
from avis_mb.derivation.check import linearize_fd, random_state
from avis_mb.derivation.constrained import ConstrainedAvis
from avis_mb.model.coordinates import DYNAMIC
from avis_mb.app.timing import median_us


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--calls", type=int, default=3000,
                        help="timed calls per function; the median is reported (default 3000; the slow paths "
                             "use a twentieth, at least 50)")
    args = parser.parse_args()
    model = AvisModel.default()
    p = model.params
    rng = np.random.default_rng(0)
    q, v = random_state(model, rng)
    tau, a_f = rng.normal(size=8), rng.normal(size=6)
    a = np.zeros(14)
    a[DYNAMIC] = model.forward_dynamics(q, v, tau)
    constrained = ConstrainedAvis(p)
    n, n_slow = args.calls, max(50, args.calls // 20)
    rows = [
        ("mass_matrix", median_us(lambda: model.mass_matrix(q), n),
         "reduced_mass_matrix (3.10)", median_us(lambda: aug.reduced_mass_matrix(p, q), n_slow)),
        ("forward_dynamics", median_us(lambda: model.forward_dynamics(q, v, tau, a_f), n),
         "kkt_forward_dynamics (3.4)", median_us(lambda: aug.kkt_forward_dynamics(p, q, v, tau, a_f), n_slow)),
        ("forward_dynamics", median_us(lambda: model.forward_dynamics(q, v, tau, a_f), n),
         "reduced_forward_dynamics (3.9)", median_us(lambda: aug.reduced_forward_dynamics(p, q, v, tau, a_f), n_slow)),
        ("forward_dynamics", median_us(lambda: model.forward_dynamics(q, v, tau, a_f), n),
         "pin.constraintDynamics (free bodies)", median_us(lambda: constrained.forward_dynamics(q, v, tau), n_slow)),
        ("inverse_dynamics", median_us(lambda: model.inverse_dynamics(q, v, a), n),
         "reduced_inverse_dynamics (3.9)", median_us(lambda: aug.reduced_inverse_dynamics(p, q, v, a), n_slow)),
        ("linearize", median_us(lambda: model.linearize(q, v, tau), n),
         "central differences of forward_dynamics", median_us(lambda: linearize_fd(model, q, v, tau), 50)),
    ]
    print(f"Median per-call time from Python [us] ({n} calls; 9 kHz budget 111 us)\n")
    print(f"| {'AvisModel (Pinocchio)':<22} | {'us':>7} | {'independent path':<40} | {'us':>8} | {'ratio':>6} |")
    print(f"| {'-' * 22} | {'-' * 7} | {'-' * 40} | {'-' * 8} | {'-' * 6} |")
    for name, t, other, t_other in rows:
        print(f"| {name:<22} | {t:7.2f} | {other:<40} | {t_other:8.1f} | {t_other / t:6.1f} |")
    fd = rows[1][1]
    print(f"\nforward_dynamics: {fd:.2f} us per call (target < 20 us): {'met' if fd < 20 else 'NOT met'}")


if __name__ == "__main__":
    main()
