"""Exact-delay evaluation speed, each beside a named peer measured in the same run.

1. Continuous loop: one exact-delay evaluation (closed form with its error estimate,
   :func:`flexrail.runtime.plant.exact.exact_rms`) of a 32-state controller (the shipped LQG
   reduced by balanced truncation) beside the Lyapunov evaluation of the same loop on the
   Padé-12 complete system (:func:`flexrail.runtime.report.comparison.pade_loop_rms`, the peer),
   and the quadrature route of the same exact figure.
2. Sampled-data loop: the shipped 52-state 1 ms discrete LQG, period-averaged exact-delay
   RMS (:func:`flexrail.runtime.plant.sampled.sampled_exact_rms`) beside
   ``SampledDataLoop.stationary_rms`` on its Padé-12 design model (one discrete Lyapunov
   equation at the sample instants; not exact in the delays).
3. ``flexrail tune`` end to end on the exact plant (grid + Nelder-Mead), wall time.

    python benchmarks/exact.py
    OPENBLAS_NUM_THREADS=1 python benchmarks/exact.py   # on a busy machine: small matrices
                                                        # suffer from BLAS threads
"""

from __future__ import annotations

import os as _os
import sys as _sys

_sys.path.insert(0, _os.path.dirname(_os.path.abspath(__file__)))
from timing import best_of  # noqa: E402

import os
import subprocess
import sys
import time

from threadpoolctl import threadpool_limits

from flexrail.params import default_parameters
from flexrail.runtime.report.comparison import pade_loop_rms
from flexrail.runtime.control.discrete import DiscreteLQG, sampled_data_loop
from flexrail.runtime.control.design import (balanced_truncation, continuous_controller,
                                             design_default, design_plant)
from flexrail.runtime.plant.exact import exact_rms
from flexrail.runtime.model import load_model, systems
from flexrail.runtime.plant.sampled import sampled_exact_rms




def main() -> None:
    params = default_parameters()
    sys_ = systems(load_model(), params)
    design = design_default(params, sys_)
    veh, trk, V = sys_.exact_vehicle(), sys_.track, design.sensor_noise
    plant12 = design_plant(sys_, 12)
    print(f"load average {os.getloadavg()[0]:.1f}; one BLAS thread for the timed calls")
    with threadpool_limits(limits=1):
        c32, _ = balanced_truncation(continuous_controller(design.lqg), 32)
        t_ex, ex = best_of(lambda: exact_rms(veh, trk, c32, V))
        t_pd, pd = best_of(lambda: pade_loop_rms(plant12, c32, V))
        t_q, q = best_of(lambda: exact_rms(veh, trk, c32, V, method="quadrature"), 2)
        print("== continuous loop, 32-state controller (aim: exact <= 50 ms)")
        print(f"  exact delays, closed form   {t_ex * 1e3:8.1f} ms  (error estimate "
              f"{ex.max_error:.1e})")
        print(f"  Padé-12 Lyapunov (peer)     {t_pd * 1e3:8.1f} ms  ratio exact/peer "
              f"{t_ex / t_pd:.2f}x")
        print(f"  exact delays, quadrature    {t_q * 1e3:8.1f} ms  (agrees to "
              f"{max(abs(ex[k] / q[k] - 1) for k in ex.rms if q[k] > 0):.1e})")
        print(f"  az_center RMS: exact {ex['az_center']:.6g}, Padé-12 {pd['az_center']:.6g}")

        c = design.discrete
        dl = DiscreteLQG(c.A, c.B, c.C, c.D, c.dt, c.sensors, c.actuators, c.states, "",
                         design.weights)
        loop = sampled_data_loop(design.plant, dl)
        t_s, s = best_of(lambda: sampled_exact_rms(veh, trk, c, V), 3)
        t_l, lyap = best_of(loop.stationary_rms, 5)
        print(f"== sampled-data loop, shipped {c.n_states}-state discrete LQG at "
              f"{c.dt * 1e3:g} ms")
        print(f"  exact delays, period-averaged {t_s * 1e3:8.1f} ms  (error {s.max_error:.1e})")
        print(f"  Padé-12 dlyap at the samples  {t_l * 1e3:8.1f} ms  ratio exact/peer "
              f"{t_s / t_l:.1f}x")
        print(f"  az_center RMS: exact {s['az_center']:.6g}, Padé-12 instants "
              f"{lyap['az_center']:.6g}")

    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "flexrail", "tune"], capture_output=True,
                          text=True)
    t_tune = time.perf_counter() - t0
    worst = [ln for ln in proc.stdout.splitlines() if "reduction" in ln][:2]
    print(f"== flexrail tune on the exact plant, end to end: {t_tune:.1f} s (aim <= 120 s), "
          f"exit {proc.returncode}")
    for ln in worst:
        print("  " + ln.strip())


if __name__ == "__main__":
    main()
