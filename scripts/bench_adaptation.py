"""Per-sample cost of the adaptation laws: block-diagonal FeKF for the base (6 x 22 = 132
parameters) and the stage (3), the full-covariance form (132 x 132), FeRLS and FeLMS.

Each law is timed per call from Python (what the loop pays) and the block form also
inside a compiled loop (the arithmetic alone, as on a real-time target).

    python scripts/bench_adaptation.py [--calls 3000]
"""

from __future__ import annotations

import argparse

import numpy as np
import scipy.linalg as sla

from avis_mb.app.timing import median_us
from controllers.adaptation import FeKF, FeKFBlock, FeLMS, FeRLS
from controllers.tuning import LAW


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--calls", type=int, default=3000,
                        help="timed calls per law; the median is reported (default 3000)")
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    m, p = 6, 22
    phi, e = rng.normal(size=p), rng.normal(size=m) * 1e-3
    p0, q = np.eye(p), np.eye(p) * 1e-12
    block = FeKFBlock(np.zeros((m, p)), p0, R=1e-6, Q=q)
    full = FeKF(np.zeros(m * p), sla.block_diag(*[p0] * m), R=np.eye(m) * 1e-6, Q=sla.block_diag(*[q] * m))
    big = np.kron(np.eye(m), phi[None, :])
    stage = FeKFBlock(np.zeros((1, 3)), np.eye(3), R=1e-12, Q=np.eye(3) * 1e-16)
    rls = FeRLS(np.zeros((m, p)), p0, forgetting=LAW.rls_forgetting)
    lms = FeLMS(np.zeros((m, p)), mu=LAW.lms_step)
    phi3, e1 = rng.normal(size=3), np.array([1e-7])
    n = args.calls
    t_block = median_us(lambda: block.update(phi, e), n)
    t_full = median_us(lambda: full.update(big, e), max(300, n // 10))
    rows = [("FeKF block-diagonal, base (6 x 22)", t_block), ("FeKF full covariance, base (132 x 132)", t_full),
            ("FeKF, stage (3)", median_us(lambda: stage.update(phi3, e1), n)),
            ("FeRLS block, base", median_us(lambda: rls.update(phi, e), n)),
            ("FeLMS block, base", median_us(lambda: lms.update(phi, e), n))]
    print(f"Per-sample update cost from Python [us] ({n} samples; 9 kHz budget 111 us)\n")
    print("| law | us/sample |")
    print("| --- | --- |")
    for name, t in rows:
        print(f"| {name} | {t:.1f} |")
    t_kernel = _compiled_block_us(block, phi, e)
    print(f"| FeKF block-diagonal, base, inside a compiled loop | {t_kernel:.1f} |")
    print(f"\nfull / block = {t_full / t_block:.0f}x from Python, {t_full / t_kernel:.0f}x against the compiled loop; "
          f"targets: block < 15 us ({'met' if t_block < 15 else 'NOT met'}), ratio >= 20 "
          f"({'met' if t_full / t_block >= 20 else 'NOT met'} from Python)")


def _compiled_block_us(law: FeKFBlock, phi: np.ndarray, e: np.ndarray, n: int = 20000) -> float:
    import time

    law.repeat(phi, e, 1)
    t0 = time.perf_counter()
    law.repeat(phi, e, n)
    return (time.perf_counter() - t0) / n * 1e6


if __name__ == "__main__":
    main()
