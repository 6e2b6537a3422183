"""Time of the shipped controller design, well conditioned, against the same equations
posed in physical units and solved once by scipy (the design before it was scaled).

The peer is the 1 ms discrete LQG of the default weights on the same Padé-12 design
model: Van Loan's integrals of the cost and the noise, then scipy's two discrete Riccati
solvers, in the units of the model (metres, newtons). flexrail's route scales every
signal by a power of two and refines each Riccati solution by Newton steps. Both run
with one BLAS thread. Beside the times, the tables' spread under a 1e-15 perturbation of
the model (the accuracy each route can claim).

    python benchmarks/design.py [--repeat 5]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np  # noqa: E402
import scipy.linalg  # noqa: E402
from threadpoolctl import threadpool_limits  # noqa: E402
from timing import best_of  # noqa: E402

from flexrail.params import load_parameters  # noqa: E402
from flexrail.runtime.control import design as D  # noqa: E402
from flexrail.runtime.model import load_model, systems  # noqa: E402


def unscaled_discrete(plant, Q, R, V, dt):
    """The 1 ms LQG in physical units, scipy's solvers once (no scaling, no refinement)."""
    n = plant.A.shape[0]
    CD = np.hstack([plant.C2, plant.D])
    M = CD.T @ Q @ CD
    M[n:, n:] += R
    Md, Psi = D._van_loan_cost(plant.A, plant.Bu, M, dt)
    Phi, Gu = Psi[:n, :n], Psi[:n, n:]
    Wd = D._van_loan_noise(plant.A, plant.Bw @ plant.W @ plant.Bw.T, dt)
    Vd = np.diag(V) / dt
    X = scipy.linalg.solve_discrete_are(Phi, Gu, Md[:n, :n], Md[n:, n:], s=Md[:n, n:])
    S = scipy.linalg.solve_discrete_are(Phi.T, plant.C1.T, Wd, Vd)
    K = np.linalg.solve(Md[n:, n:] + Gu.T @ X @ Gu, Gu.T @ X @ Phi + Md[:n, n:].T)
    L = Phi @ S @ plant.C1.T @ np.linalg.inv(plant.C1 @ S @ plant.C1.T + Vd)
    return Phi - Gu @ K - L @ (plant.C1 - plant.D1 @ K), L, -K


def spread(tables_a, tables_b) -> float:
    return max(float(np.max(np.abs(a - b)) / np.max(np.abs(a)))
               for a, b in zip(tables_a, tables_b))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    params = load_parameters()
    sys_ = systems(load_model(), params)
    plant = D.design_plant(sys_, params.lqg.design_pade_order)
    Q, R, V = D.lqg_weights(params, plant)
    moved = D._perturbed(plant, 1e-15, 0)
    with threadpool_limits(limits=1):
        t_ours, ours = best_of(lambda: D.discrete_lqg(plant, Q, R, V, 1e-3), args.repeat)
        t_peer, peer = best_of(lambda: unscaled_discrete(plant, Q, R, V, 1e-3), args.repeat)
        t_full, _ = best_of(lambda: D.design_controller(params, sys_), args.repeat)
        ours2 = D.discrete_lqg(moved, Q, R, V, 1e-3)
        peer2 = unscaled_discrete(moved, Q, R, V, 1e-3)
    acc_ours = spread((ours.A, ours.B, ours.C), (ours2.A, ours2.B, ours2.C))
    acc_peer = spread(peer, peer2)
    print("1 ms discrete LQG, 52 states (best of %d, one BLAS thread)" % args.repeat)
    print(f"  flexrail (scaled, Newton-refined)   {t_ours * 1e3:7.1f} ms   spread under 1e-15: "
          f"{acc_ours:.1e}")
    print(f"  peer (physical units, scipy once)   {t_peer * 1e3:7.1f} ms   spread under 1e-15: "
          f"{acc_peer:.1e}")
    print(f"  ratio {t_ours / t_peer:.2f}x the peer's time, a {acc_peer / acc_ours:.0e}x smaller "
          f"spread")
    print(f"the whole shipped design (continuous + reduction + 1 ms): {t_full * 1e3:.1f} ms")


if __name__ == "__main__":
    main()
