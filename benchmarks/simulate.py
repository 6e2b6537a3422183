"""Closed-loop simulation speed and accuracy against python-control, in the same run.

100 s of the default LQG closed loop at 1 kHz (1e5 steps) under the same seeded white
noise: flexrail's exact-ZOH simulation against ``control.forced_response`` on
``control.c2d(sys, dt, 'zoh')``; the largest difference of the outputs; and the exact
Lyapunov RMS against the simulation-based RMS, with the time of each.

    python benchmarks/simulate.py
"""

from __future__ import annotations

import os as _os
import sys as _sys

_sys.path.insert(0, _os.path.dirname(_os.path.abspath(__file__)))
from timing import best_of  # noqa: E402


import control
import numpy as np

from flexrail.params import default_parameters
from flexrail.runtime.control.unreduced import design
from flexrail.runtime.control.lqg import closed_loop
from flexrail.runtime.model import load_model, systems
from flexrail.runtime.plant.simulate import (_white_noise, simulate, simulation_rms,
                                             stationary_rms, zoh_response)




def main() -> None:
    params = default_parameters()
    sys = systems(load_model(), params)
    plant, lqg = design(params, sys)
    loop = closed_loop(plant, lqg)
    W = lqg.noise_intensity
    dt, duration = 1e-3, 100.0
    n = int(round(duration / dt)) + 1
    U = _white_noise(W, n, dt, seed=1)
    A, B, C, D = (np.asarray(M, float) for M in (loop.A, loop.B, loop.C, loop.D))
    print(f"closed loop: {A.shape[0]} states, {B.shape[1]} noise inputs, {C.shape[0]} outputs,"
          f" {n - 1} steps of {dt * 1e3:g} ms")

    t_ours, Y = best_of(lambda: zoh_response((A, B, C, D), U, dt))
    dsys = control.c2d(loop, dt, "zoh")
    T = np.arange(n) * dt
    t_ctrl, resp = best_of(lambda: control.forced_response(dsys, T, U.T), repeat=1)
    Yc = np.asarray(resp.outputs).T
    scale = np.abs(Yc).max(axis=0)
    err = float((np.abs(Y - Yc).max(axis=0) / scale).max())
    print(f"flexrail zoh_response       {t_ours * 1e3:9.1f} ms")
    print(f"control.forced_response     {t_ctrl * 1e3:9.1f} ms   (c2d zoh, same input)")
    print(f"speed-up                    {t_ctrl / t_ours:9.1f} x   (aim >= 10 x)")
    print(f"largest output difference   {err:9.2e}   (relative to each output's peak)")

    t_lyap, exact = best_of(lambda: stationary_rms(loop, W))
    t_sim, res = best_of(lambda: simulate(loop, W, duration, dt, seed=1), repeat=1)
    sim = simulation_rms(res)
    print(f"\nexact Lyapunov RMS          {t_lyap * 1e3:9.1f} ms")
    print(f"simulation RMS (100 s)      {t_sim * 1e3:9.1f} ms   "
          f"(Lyapunov is {t_sim / t_lyap:.0f} x faster)")
    print(f"{'output':<14}{'Lyapunov':>12}{'simulated':>12}{'diff %':>8}")
    for name in ("az_center", "pitch_acc", "travel_front", "travel_rear", "u1", "u2"):
        print(f"{name:<14}{exact[name]:>12.5g}{sim[name]:>12.5g}"
              f"{100 * (sim[name] / exact[name] - 1):>8.2f}")


if __name__ == "__main__":
    main()
