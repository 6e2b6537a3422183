"""Exact-delay evaluation speed, each beside a named peer in the same run.

Sampled-data loop: one exact-delay evaluation (period-averaged RMS and its error
estimate, :func:`flexrail.runtime.sampled.sampled_exact_rms`) of a 52-state discrete LQG
(designed on the Padé-12 complete system, exact ZOH) beside
``SampledDataLoop.stationary_rms`` of the same controller on that Padé-12 design model
(one discrete Lyapunov equation at the sample instants; not exact in the delays), and the
RMS both give.

    python benchmarks/exact.py
    OPENBLAS_NUM_THREADS=1 python benchmarks/exact.py   # on a busy machine: small matrices
                                                        # suffer from BLAS threads
"""

from __future__ import annotations

import os
import time

import numpy as np

from flexrail.errors import DesignError
from flexrail.params import default_parameters
from flexrail.runtime.comparison import lqg_weights
from flexrail.runtime.controller import discretise_controller, sampled_data_loop
from flexrail.runtime.exact import LinearController
from flexrail.runtime.lqg import design_lqg
from flexrail.runtime.model import load_model, systems
from flexrail.runtime.robustness import truth_plant
from flexrail.runtime.sampled import sampled_exact_rms

PADE_ORDER = 12          # 14 vehicle + 2 filter + 3 x 12 delay states = 52


def best_of(fn, repeat=5):
    times, out = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return min(times), out


def sampled_section() -> None:
    params = default_parameters()
    sys = systems(load_model(), params)
    plant = truth_plant(sys, PADE_ORDER)
    lqg = design_lqg(plant, *lqg_weights(params, plant))
    vehicle = sys.exact_vehicle()
    V = np.array([params.lqg.sensor_noise[s] for s in vehicle.sensors])
    print(f"== sampled-data loop: {len(plant.states)}-state discrete LQG (Padé-{PADE_ORDER} "
          f"design model, exact ZOH), {params.speed_kmh:g} km/h, BLAS threads "
          f"{os.environ.get('OPENBLAS_NUM_THREADS', 'default')}")
    for dt in (1e-3, 5e-4):
        dlqg = discretise_controller(lqg, dt, performance=plant.performance)
        ctl = LinearController(dlqg.Ad, dlqg.Bd, dlqg.Cd, dlqg.Dd, vehicle.sensors,
                               vehicle.actuators, dt=dt, name=f"lqg{dlqg.n_states}")
        try:
            sampled_exact_rms(vehicle, sys.track, ctl, V)
        except DesignError as exc:
            print(f"dt = {dt * 1e3:g} ms: {exc}")
            continue
        peer = sampled_data_loop(plant, dlqg)
        t_exact, exact = best_of(lambda c=ctl: sampled_exact_rms(vehicle, sys.track, c, V))
        t_inst, inst = best_of(lambda c=ctl: sampled_exact_rms(vehicle, sys.track, c, V,
                                                               phase=0.0))
        t_peer, pade = best_of(peer.stationary_rms)
        print(f"dt = {dt * 1e3:g} ms, spectral radius {exact.details['spectral_radius']:.6f},"
              f" estimated relative error {exact.max_error:.1e}")
        print(f"  exact delays, period-averaged     {t_exact * 1e3:8.1f} ms")
        print(f"  exact delays, at the samples      {t_inst * 1e3:8.1f} ms")
        print(f"  Padé-{PADE_ORDER} dlyap at the samples      {t_peer * 1e3:8.1f} ms   "
              f"(SampledDataLoop.stationary_rms, the peer)")
        print(f"  ratio exact / peer                {t_exact / t_peer:8.1f} x")
        print(f"  {'output':<14}{'exact avg':>12}{'exact inst':>12}{f'Padé-{PADE_ORDER}':>12}")
        for name in vehicle.performance + vehicle.actuators:
            print(f"  {name:<14}{exact[name]:>12.5g}{inst[name]:>12.5g}{pade[name]:>12.5g}")


def main() -> None:
    sampled_section()


if __name__ == "__main__":
    main()
