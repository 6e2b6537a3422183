"""The modal skyhook baseline: evaluation and tuning time, and its exact-plant figures.

* one exact-plant evaluation of the 6-state skyhook loop by the closed form (Lyapunov,
  one loop copy per wheel) against the frequency-domain quadrature of the same loop
  (the named peer; both from flexrail.runtime.plant.exact), with their agreement;
* the end-to-end time of ``tune_skyhook`` on the exact plant;
* the shipped gains' figures, and the skyhook re-tuned at 200, 250, 300 and 360 km/h
  beside the shipped (300 km/h) gains at each speed.

    python benchmarks/skyhook.py
"""

from __future__ import annotations

import os as _os
import sys as _sys

_sys.path.insert(0, _os.path.dirname(_os.path.abspath(__file__)))
from timing import best_of  # noqa: E402

import time

from threadpoolctl import threadpool_limits

from flexrail.params import default_parameters, load_parameters
from flexrail.runtime.plant.exact import exact_rms
from flexrail.runtime.model import load_model, systems
from flexrail.runtime.control.skyhook import (evaluate_skyhook, format_result, skyhook_controller,
                                              skyhook_noise, skyhook_vehicle, tune_skyhook)




def main() -> None:
    params = default_parameters()
    model = load_model()
    sys = systems(model, params)
    veh, ctrl, noise = skyhook_vehicle(sys), skyhook_controller(sys), skyhook_noise(params)
    with threadpool_limits(limits=1):
        t_l, ly = best_of(lambda: exact_rms(veh, sys.track, ctrl, noise))
        t_q, qu = best_of(lambda: exact_rms(veh, sys.track, ctrl, noise, method="quadrature"),
                          repeat=2)
    dev = max(abs(ly[k] / qu[k] - 1) for k in ly.rms)
    print(f"one exact-plant evaluation of the skyhook loop ({ctrl.n_states}-state "
          f"controller, one BLAS thread): closed form {1e3 * t_l:.1f} ms, quadrature "
          f"{1e3 * t_q:.1f} ms (ratio {t_q / t_l:.1f}x); largest relative difference {dev:.1e}")
    t0 = time.perf_counter()
    tuned = tune_skyhook(params, model)
    print(f"tune_skyhook end to end: {time.perf_counter() - t0:.1f} s")
    print(format_result(evaluate_skyhook(params, model=model)))
    print("\nspeed       shipped gains (az_center, pitch_acc, held) | re-tuned at the speed")
    for v in (200, 250, 300, 360):
        p = load_parameters(overrides=[f"speed_kmh={v}"])
        fixed = evaluate_skyhook(p, model=model)
        re = tune_skyhook(p, model) if v != 300 else tuned
        fi, ri = fixed.improvement, re.improvement
        print(f"{v:4d} km/h   {fi['az_center']:+6.1f} % {fi['pitch_acc']:+6.1f} %"
              f" {fixed.held:+.3f}   |  {ri['az_center']:+6.1f} % "
              f"{ri['pitch_acc']:+6.1f} % {re.held:+.3f}")


if __name__ == "__main__":
    main()
