"""Issue 18, point 3: the 1 ms scheduled family while the schedule moves, on the
varying-speed simulation with exactly shifted wheels (runtime/plant/varying.py,
runtime/control/schedule_check.py).  Prints:

* the constant-speed agreement of the simulator with the exact stationary RMS (sampled-data
  evaluator at the sample instants), as ratio of mean squares ± standard error (batch means);
* the envelope factors (window ``--window`` s) from the batch statistics of that run;
* the scenario: 10 s at 200 km/h empty, 200 -> 360 km/h in 60 s, the car filled at 45 s,
  10 s at 360 km/h: each output's worst running RMS over its bound (<= 1: within);
* the frozen loops' worst spectral radius along the path (every 5 km/h, empty and full);
* the rate bound: the same record with the ramp over 60, 20, 6, 2, 0.5 s and a step.

No family file is read: the family is designed here on ``--speeds`` x ``--payloads`` with
``--evaluations`` tuned designs per node (default 0, the rule's weights untuned: the
shipped family's 80 take 10-15 min), at 1 ms.

    python benchmarks/schedule_moving.py                       # default grid, untuned
    python benchmarks/schedule_moving.py --speeds 280,320 --payloads 0,1   # the tests' family
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from flexrail.params import load_parameters, preset_path
from flexrail.runtime.control.schedule import (DEFAULT_PAYLOADS, DEFAULT_SPEEDS_KMH,
                                               design_family)
from flexrail.runtime.control.schedule_check import (MovingCheck, SwitchedStepper,
                                                     check_envelope, envelope_factor,
                                                     ramp_path)
from flexrail.runtime.model import load_model


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--speeds", default=",".join(f"{s:g}" for s in DEFAULT_SPEEDS_KMH))
    ap.add_argument("--payloads", default=",".join(f"{p:g}" for p in DEFAULT_PAYLOADS))
    ap.add_argument("--evaluations", type=int, default=0)
    ap.add_argument("--window", type=float, default=4.0)
    ap.add_argument("--stationary", type=float, default=200.0, help="s of stationary record")
    ap.add_argument("--seeds", default="3,4,5")
    a = ap.parse_args()
    speeds = tuple(float(s) for s in a.speeds.split(","))
    payloads = tuple(float(p) for p in a.payloads.split(","))
    base, model = load_parameters(preset_path("ltr_20hz")), load_model()
    t0 = time.perf_counter()
    fam = design_family(base, None, speeds, payloads, evaluations=a.evaluations, dt=1e-3)
    print(f"family {len(speeds)} x {len(payloads)} nodes, {a.evaluations} evaluations/node: "
          f"{time.perf_counter() - t0:.1f} s")
    chk = MovingCheck(base, model, fam)
    grid = tuple(np.arange(200.0, 360.1, 20.0))
    W = a.window
    # stationary agreement and the factors
    stats = {}
    for pt in ((300.0, 0.5), (360.0, 1.0), (200.0, 0.0)):
        path = ramp_path(1e-3, (pt[0], pt[0]), 0.0, 10.0, a.stationary, (pt[1], pt[1]))
        t0 = time.perf_counter()
        res = chk.simulate(path, 21)
        st = envelope_factor(res, chk.frozen(*pt)[0], W, 70.0 / W, skip_s=10.0)
        stats[pt] = st
        dev = max(abs(s["ratio"] - 1.0) / s["stderr"] for s in st.values())
        print(f"\nconstant {pt[0]:g} km/h, payload {pt[1]:g}, {a.stationary:g} s "
              f"({time.perf_counter() - t0:.1f} s): mean square / exact, ± std error; "
              f"worst |dev| = {dev:.2f} std errors")
        for k, s in st.items():
            print(f"  {k:13s} {s['ratio']:.4f} ± {s['stderr']:.4f}   factor {s['factor']:.3f}"
                  f" (cv {s['cv']:.3f}, {s['batches']} windows)")
    factors = {k: max(stats[pt][k]["factor"] for pt in stats) for k in stats[(300.0, 0.5)]}
    print("\nenvelope factors (largest of the three stationary runs):",
          {k: round(v, 3) for k, v in factors.items()})
    t0 = time.perf_counter()
    rho = max((chk.radius(s, p), s, p) for s in np.arange(200.0, 360.1, 5.0)
              for p in (0.0, 1.0))
    print(f"frozen loops along the path (5 km/h x empty, full): worst spectral radius "
          f"{rho[0]:.6f} at {rho[1]:g} km/h, payload {rho[2]:g} "
          f"(time constant {-1e-3 / np.log(rho[0]):.2f} s) [{time.perf_counter() - t0:.1f} s]")
    for seed in (int(s) for s in a.seeds.split(",")):
        print(f"\nrecord seed {seed}: worst running RMS / bound (window {W:g} s)")
        for ramp in (60.0, 20.0, 6.0, 2.0, 0.5, 0.0):
            path = ramp_path(1e-3, (200.0, 360.0), ramp, 10.0, 70.0 - ramp, (0.0, 1.0),
                             step_at_s=45.0)
            env = check_envelope(chk, chk.simulate(path, seed), grid, W, factors, skip_s=10.0)
            k = max(env.worst, key=env.worst.get)
            rate = "step" if ramp == 0 else f"{160.0 / ramp:6.1f} km/h/s"
            print(f"  ramp {ramp:4g} s ({rate}): worst {env.worst[k]:.3f} ({k} at "
                  f"{env.at_s[k]:.1f} s) {'within' if env.within else 'OUTSIDE'}")
        path = ramp_path(1e-3, (200.0, 360.0), 60.0, 10.0, 10.0, (0.0, 1.0), step_at_s=45.0)
        env = check_envelope(chk, chk.simulate(path, seed, SwitchedStepper(fam)), grid, W,
                             factors, skip_s=10.0)
        k = max(env.worst, key=env.worst.get)
        print(f"  switched from rest, no bumpless transfer (60 s ramp): worst "
              f"{env.worst[k]:.3f} ({k} at {env.at_s[k]:.1f} s)")


if __name__ == "__main__":
    main()
