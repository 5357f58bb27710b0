"""Per-sample cost of the base feedforward forms from Python, next to the 111 us budget of 9 kHz.

For each form: the voltage (the per-sample output) and the voltage plus its
regressor (what an adaptation law needs every sample), median over many
samples at a tilted, moving base state.  The extended and nonlinear forms run
compiled (closed-form subtree dynamics with complex-step derivatives) and, side
by side, on Pinocchio (RNEA and its analytic derivatives, the reference).  The
extended form re-linearises every 90 samples; its per-sample figure includes
that, amortised, and one re-linearisation is printed separately (the regressor
also needs the G_j of the stage's inertial parameters: 11 Pinocchio calls).

    python scripts/bench_feedforward.py [--calls 5000]
"""

from __future__ import annotations

import argparse

import numpy as np

from avis_mb import AvisModel, nominal_parameters
from avis_mb.app.timing import mean_us, median_us
from controllers.feedforward import ExtendedFeedforward, LinearFeedforward, NonlinearFeedforward, disturbance

BUDGET_US = 1e6 / nominal_parameters().io.fs_hz  # one sample


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--calls", type=int, default=5000,
                        help="timed samples per form; the median is reported (default 5000)")
    args = parser.parse_args()
    model = AvisModel.default()
    rng = np.random.default_rng(0)
    d, dd = disturbance(rng.normal(size=6) * 1e-6, rng.normal(size=6) * 1e-4, rng.normal(size=6) * 1e-2,
                        np.array([1e-3, 0.02, 1.5, 47.0]))
    q_b, v_b, a_b = rng.normal(size=6) * 1e-4, rng.normal(size=6) * 1e-3, rng.normal(size=6) * 1e-2
    lin = LinearFeedforward(model.params)
    n = args.calls

    def lin_both():
        lin.voltage(d, dd)
        return lin.last_psi

    rows = [("linear (thesis, W psi)", median_us(lambda: lin.voltage(d, dd), n), median_us(lin_both, n), 10.0)]
    relin = {}
    for backend in ("compiled", "pinocchio"):
        ext, nl = ExtendedFeedforward(model, backend=backend), NonlinearFeedforward(model, backend=backend)

        def ext_both():
            ext.voltage(d, dd, q_b, v_b)
            return ext.regressor(d, dd)

        def nl_both():
            nl.voltage(d, dd, q_b, v_b, a_b)
            return nl.regressor(d, q_b, v_b)

        rows += [
            (f"extended, {backend} (every 90 samples)", mean_us(lambda: ext.voltage(d, dd, q_b, v_b), n),
             mean_us(ext_both, n), 50.0),
            (f"nonlinear, {backend}", median_us(lambda: nl.voltage(d, dd, q_b, v_b, a_b), n), median_us(nl_both, n),
             50.0),
        ]
        relin[backend] = median_us(lambda: ext.linearize(q_b, v_b), max(200, n // 20))
    print(f"Per-sample cost from Python [us] ({n} samples); 9 kHz budget {BUDGET_US:.0f} us\n")
    print("| form | voltage | voltage + regressor | target | share of budget |")
    print("| --- | --- | --- | --- | --- |")
    for name, t_v, t_vr, target in rows:
        print(f"| {name} | {t_v:.1f} | {t_vr:.1f} | < {target:.0f} | {t_vr / BUDGET_US:.0%} |")
    ratio_nl = rows[4][1] / rows[2][1]
    print(f"\nnonlinear voltage, Pinocchio / compiled: {ratio_nl:.1f}x")
    print(f"extended: one re-linearisation {relin['compiled']:.1f} us compiled, {relin['pinocchio']:.1f} us on "
          "Pinocchio (the G_j for the regressor: 11 RNEA-derivative calls, done when the regressor is asked for)")


if __name__ == "__main__":
    main()
