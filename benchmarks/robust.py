"""Robustness figures of the LQG/LTR design (control/robust.py) at 300 km/h, FRA 6, 20 Hz.

* one disk-margin evaluation (loop at a time, simultaneous μ and σ̄, 700 frequencies and
  a refinement per peak) against python-control's ``disk_margins`` on the same loop as
  the named peer: the two SISO loops at a time on the same grid (and its MIMO μ where
  slycot is installed), the ratio printed;
* one robustness report: the margins, the stable actuator-bandwidth range (grid and
  bisection) and the 96 corners payload {0, 0.5, 1} × {Ks, Cs, Kp, Cp, EI} × {0.8, 1.2}
  (closed-loop stability and every target on the exact plant, each corner's own passive);
* the end-to-end time of ``tune`` under the robust constraints (the LQG/LTR route: grid,
  then Nelder-Mead, every design scored on the exact plant behind the 20 Hz actuators with
  its disk margins as constraints), as ``flexrail tune`` runs it (issue 17 aims <= 5 min).

    python benchmarks/robust.py
"""

from __future__ import annotations

import os as _os
import sys as _sys

_sys.path.insert(0, _os.path.dirname(_os.path.abspath(__file__)))
from timing import best_of  # noqa: E402

import itertools
import math
import time

import numpy as np
from threadpoolctl import threadpool_limits

from flexrail.params import FULL_PAYLOAD_KG, load_parameters
from flexrail.runtime.control.margins import (CONTINUOUS_OMEGA, bandwidth_range,
                                              disk_margins, input_loop)
from flexrail.runtime.control.robust import design_robust
from flexrail.runtime.model import load_model, systems
from flexrail.runtime.plant.actuator import with_actuator_lag
from flexrail.runtime.plant.exact import exact_rms
from flexrail.runtime.sweep.point import target_margins

VARIED = ("Ks", "Cs", "Kp", "Cp", "EI")
BANDWIDTH_HZ = 20.0


def corner_parameters(base, payload: float, factors: dict[str, float]):
    """The base with the vehicle parameters scaled and the payload added as the sweep
    adds it (ΔM to Mb, ΔM L²/12 to Ib)."""
    v = base.vehicle
    over = [f"{k}={v[k] * f!r}" for k, f in factors.items()]
    if payload:
        dM = payload * FULL_PAYLOAD_KG
        over += [f"Mb={v['Mb'] + dM!r}", f"Ib={v['Ib'] + dM * v['L'] ** 2 / 12.0!r}"]
    return load_parameters(None, over)


def corner_points():
    """The 96 corners: payload {0, 0.5, 1} x each varied parameter x {0.8, 1.2}."""
    return [(payload, dict(zip(VARIED, f))) for payload in (0.0, 0.5, 1.0)
            for f in itertools.product((0.8, 1.2), repeat=len(VARIED))]


def lhs_points(n: int = 200, seed: int = 1):
    """``n`` Latin-hypercube draws inside the corners' box (payload 0-1, factors 0.8-1.2)."""
    from scipy.stats import qmc
    u = qmc.LatinHypercube(d=1 + len(VARIED), seed=seed).random(n)
    return [(float(r[0]), {k: 0.8 + 0.4 * float(x) for k, x in zip(VARIED, r[1:])})
            for r in u]


def count(model, base, ctrl, points) -> tuple[int, int, list]:
    """(stable, meeting every target, [(point, az_center reduction or None)]) over
    ``points``, behind the 20 Hz actuators, each point's own passive the reference."""
    stable = meets = 0
    seen = []
    lagged = with_actuator_lag(ctrl, BANDWIDTH_HZ)
    for payload, factors in points:
        p = corner_parameters(base, payload, factors)
        s = systems(model, p)
        v = s.exact_vehicle()
        if not input_loop(v, ctrl, BANDWIDTH_HZ).is_stable():
            seen.append(((payload, factors), None))
            continue
        stable += 1
        passive = exact_rms(v, s.track, estimate_error=False).rms
        active = exact_rms(v, s.track, lagged, p.lqg.sensor_noise, estimate_error=False).rms
        meets += all(x > 0 for x in target_margins(passive, active).values())
        seen.append(((payload, factors), 100 * (1 - active["az_center"] / passive["az_center"])))
    return stable, meets, seen


def corners(model, base, ctrl) -> tuple[int, int]:
    """(stable, meeting every target) over the 96 corners."""
    stable, meets, _ = count(model, base, ctrl, corner_points())
    return stable, meets


def limiting_parameter(seen) -> str:
    """Which varied quantity moves az_center most over the draws (correlation)."""
    rows = [(pt, az) for pt, az in seen if az is not None]
    az = np.array([a for _, a in rows])
    cols = {"payload": np.array([pt[0] for pt, _ in rows])}
    cols.update({k: np.array([pt[1][k] for pt, _ in rows]) for k in VARIED})
    corr = {k: float(np.corrcoef(x, az)[0, 1]) for k, x in cols.items()}
    return ", ".join(f"{k} {r:+.2f}" for k, r in sorted(corr.items(), key=lambda kv: -abs(kv[1])))


def python_control_margins(loop):
    """python-control's disk margins of the same loop on the same grid: each SISO loop
    with the other closed, and the MIMO μ if slycot is there."""
    import control
    c = loop.controller
    Ms = control.ss(control.series(control.ss(loop.A, loop.B, loop.C, loop.D),
                                   control.ss(c.A, c.B, c.C, c.D)))
    out = []
    for i in range(2):
        P = np.eye(2)
        P[i, i] = 0.0
        Li = control.ss(Ms.A + Ms.B @ P @ Ms.C, Ms.B[:, i:i + 1], -Ms.C[i:i + 1], 0.0)
        out.append(float(control.disk_margins(Li, CONTINUOUS_OMEGA)[0]))
    try:
        import slycot  # noqa: F401
    except ImportError:
        return out, None
    L = -control.ss(c.A, c.B, c.C, c.D) * control.ss(loop.A, loop.B, loop.C, loop.D)
    return out, float(np.min(control.disk_margins(L, CONTINUOUS_OMEGA)[0]))


def main() -> None:
    base = load_parameters()
    model = load_model()
    s = systems(model, base)
    v = s.exact_vehicle()
    with threadpool_limits(limits=1):
        t_design, design = best_of(lambda: design_robust(base, s))
        c = design.continuous
        loop = input_loop(v, c, BANDWIDTH_HZ)
        t_dm, dm = best_of(lambda: disk_margins(loop))
        t_pc, (pc, pc_mu) = best_of(lambda: python_control_margins(loop), repeat=1)
        t_bw, bw = best_of(lambda: bandwidth_range(v, c))
        t0 = time.perf_counter()
        stable, meets = corners(model, base, c)
        t_corners = time.perf_counter() - t0
        t0 = time.perf_counter()
        lhs_stable, lhs_meets, seen = count(model, base, c, lhs_points())
        t_lhs = time.perf_counter() - t0
    print(f"LQG/LTR design (continuous + 1 ms): {t_design:.3f} s, "
          f"{c.n_states} / {design.discrete.n_states} states")
    print(f"disk margins, one evaluation ({CONTINUOUS_OMEGA.size} frequencies + refinement, "
          f"{len(dm.inputs)} loops + mu + sigma-bar): {t_dm:.3f} s")
    print(f"  u1 {dm.loop_at_a_time[0]:.4f}  u2 {dm.loop_at_a_time[1]:.4f}  "
          f"simultaneous (mu) {dm.simultaneous:.4f}  sigma-bar {dm.unstructured:.4f}")
    print(f"python-control disk_margins, the two SISO loops on the same grid: {t_pc:.3f} s "
          f"(ratio python-control / flexrail {t_pc / t_dm:.1f}x)")
    print(f"  u1 {pc[0]:.4f}  u2 {pc[1]:.4f}  MIMO mu "
          f"{'n/a (needs slycot)' if pc_mu is None else f'{pc_mu:.4f}'}")
    hi = "ideal" if math.isinf(bw.max_hz) else f"{bw.max_hz:.3g} Hz"
    print(f"actuator-bandwidth range: {t_bw:.3f} s, stable {bw.min_hz:.3g} Hz (grid floor "
          f"{bw.floor_hz:g}) to {hi}")
    print(f"96 corners (stability + every target, exact plant): {t_corners:.2f} s, "
          f"{stable}/96 stable, {meets}/96 meet every target")
    print(f"robustness report (margins + bandwidth range + 96 corners): "
          f"{t_dm + t_bw + t_corners:.2f} s")
    print(f"200 Latin-hypercube draws in the same box (seed 1): {t_lhs:.2f} s, "
          f"{lhs_stable}/200 stable, {lhs_meets}/200 meet every target")
    print(f"  correlation of the az_center reduction with each quantity: "
          f"{limiting_parameter(seen)}")
    from flexrail.runtime.control.tune import tune
    scored = []
    t0 = time.perf_counter()
    ev = tune(base, model, progress=scored.append)
    t_tune = time.perf_counter() - t0
    print(f"tune under the robust constraints, end to end: {t_tune:.1f} s "
          f"({t_tune / 300:.2f} of the 5 min aim); smallest margin to the targets "
          f"{ev.worst:+.3f}; {len(scored)} progress lines")


if __name__ == "__main__":
    main()
