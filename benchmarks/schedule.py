"""The controller family scheduled on speed and payload (control/schedule.py, issue 18
parts 1-2), on the exact-delay plant with the 20 Hz actuators.

* the time to design the family (local LQG/LTR designs on the grid, each node's weights
  tuned on the exact plant), the node designs run by the sweep's process pool;
* each node's own figures (reductions, travel, bogie ends, forces, disk margins);
* the acceptance grid: the scheduled controller frozen at every point of speed (step
  ``--step`` km/h) × payload {0, 0.25, 0.5, 0.75, 1}, on the exact plant at that point:
  stability, the must (>= 50 / 40 %, every limit, margins >= 1.0 / 0.8) and the aim
  (>= 60 / 50 %), the worst shortfall per speed and where;
* the fixed 300 km/h design (ltr_20hz) on the same grid, for comparison.

Measured on the shared 2-core machine (load 4-6 from other jobs), default grid 200, 240,
280, 300, 320, 340, 360 km/h x payload 0, 0.5, 1, four knobs, 80 designs per node: family
563 s with 2 workers; acceptance grid (165 points with margins) 49 s; 165/165 stable,
165/165 meet the must, 81/165 the aim (worst 335 km/h, half load: -50.6 / -41.7 %).

    python benchmarks/schedule.py                 # the default grid, 80 designs/node
    python benchmarks/schedule.py --speeds 200,220,...  --evaluations 0 --jobs 1
"""

from __future__ import annotations

import os as _os
import sys as _sys

_sys.path.insert(0, _os.path.dirname(_os.path.abspath(__file__)))

import argparse
import math
import pickle
import time

import numpy as np
from threadpoolctl import threadpool_limits

from flexrail.params import load_parameters, preset_path
from flexrail.runtime.control.robust import design_robust, weights_of
from flexrail.runtime.control.envelope import AIM, MUST, judge_point, operating_point
from flexrail.runtime.control.schedule import (DEFAULT_PAYLOADS, DEFAULT_SPEEDS_KMH,
                                               design_family)
from flexrail.runtime.model import load_model, systems
from flexrail.runtime.sweep.engines import pool_engine

ACCEPT_PAYLOADS = (0.0, 0.25, 0.5, 0.75, 1.0)


def engine_map(jobs: int):
    """``map`` over the sweep's process pool (results in order), or the builtin map."""
    if jobs <= 1:
        return map

    def mapper(fn, items):
        engine = pool_engine(jobs)
        try:
            futures = [engine.submit(fn, (item,)) for item in items]
            out = [engine.result(f) for f in futures]
        except BaseException:
            engine.close(True)
            raise
        engine.close(False)
        return out
    return mapper


def row(r) -> str:
    if not r.stable:
        return f"UNSTABLE (spectral abscissa {r.spectral_abscissa:+.3g})"
    i, dm = r.improvement, r.margins
    txt = (f"az {i['az_center']:5.1f}  pitch {i['pitch_acc']:5.1f}  travel "
           f"{-i['travel_front']:+5.1f}/{-i['travel_rear']:+5.1f}  ends "
           f"{i['az_front']:5.1f}/{i['az_rear']:5.1f}  u {r.forces['u1']:5.0f}/"
           f"{r.forces['u2']:5.0f} N")
    if dm is not None:
        txt += (f"  disk {dm.loop_at_a_time[0]:.2f}/{dm.loop_at_a_time[1]:.2f}, "
                f"both {dm.simultaneous:.2f}")
    return txt + f"  aim {'met' if r.meets(AIM) else f'short {r.shortfall(AIM):.1f}'}"


def grid(ctrl_at, base, model, speeds, payloads, margins=True):
    with threadpool_limits(limits=1):
        return {(s, p): judge_point(ctrl_at(s, p), base, model, s, p, margins)
                for s in speeds for p in payloads}


def summary(name: str, res: dict) -> None:
    pts = list(res.values())
    stable = sum(r.stable for r in pts)
    must = sum(r.meets(MUST) for r in pts)
    aim = sum(r.meets(AIM) for r in pts)
    print(f"{name}: {len(pts)} points, {stable} stable, {must} meet the must, {aim} the aim")
    for s in sorted({k[0] for k in res}):
        rs = [r for (sp, _), r in res.items() if sp == s]
        worst = max(rs, key=lambda r: r.shortfall(AIM))
        st = [r for r in rs if r.stable]
        az = min((r.improvement["az_center"] for r in st), default=math.nan)
        pi = min((r.improvement["pitch_acc"] for r in st), default=math.nan)
        tr = max((max(-r.improvement["travel_front"], -r.improvement["travel_rear"])
                  for r in st), default=math.nan)
        dm = min((r.margins.smallest_loop_at_a_time for r in st if r.margins),
                 default=math.nan)
        db = min((r.margins.simultaneous for r in st if r.margins), default=math.nan)
        print(f"  {s:5.0f} km/h: stable {len(st)}/{len(rs)}, min az {az:5.1f}  min pitch "
              f"{pi:5.1f}  max travel {tr:+5.1f}  min disk {dm:.2f} / both {db:.2f}  "
              f"must {'ok' if all(r.meets(MUST) for r in rs) else 'FAIL'}  worst aim "
              f"shortfall {worst.shortfall(AIM):+5.1f} at payload {worst.payload:g}")


def raw_family(fam):
    """The same nodes in the design model's own coordinates (Padé states not divided by
    sqrt(tau)): a blend whose delay states change meaning with the speed."""
    from dataclasses import replace
    nodes = []
    for n in fam.nodes:
        T = n.scale
        nodes.append(replace(n, A=n.A * T[:, None] / T[None, :], Bu=n.Bu * T[:, None],
                             C1=n.C1 / T[None, :], K=n.K / T[None, :], L=n.L * T[:, None]))
    return replace(fam, nodes=tuple(nodes), coordinates="the design model's own")


def coordinates_check(fam, base, model) -> None:
    """Both blends at the midpoints between speed nodes: reductions and travel."""
    raw = raw_family(fam)
    sp = fam.speeds_kmh
    mids = [(a + b) / 2 for a, b in zip(sp, sp[1:])]
    print("blend at the speed midpoints, speed-invariant coordinates vs the design "
          "model's own (no margins):")
    for s in mids:
        for p in (0.0, 0.5, 1.0):
            r = [judge_point(f.controller(s, p), base, model, s, p, margins=False)
                 for f in (fam, raw)]
            print(f"  {s:5.0f} {p:4.2f}  invariant: {row(r[0])}\n"
                  f"              own:       {row(r[1])}")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--speeds", default=",".join(f"{s:g}" for s in DEFAULT_SPEEDS_KMH))
    ap.add_argument("--payloads", default=",".join(f"{p:g}" for p in DEFAULT_PAYLOADS))
    ap.add_argument("--evaluations", type=int, default=80)
    ap.add_argument("--travel-limit", type=float, default=9.5)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--step", type=float, default=5.0, help="acceptance grid, km/h")
    ap.add_argument("--knobs", default="az_center;pitch_acc;travel_front,travel_rear;R",
                    help="groups (;) of knobs (,) a node's tune moves, of "
                         "control.schedule.ADJUSTED")
    ap.add_argument("--save", help="pickle the family here")
    ap.add_argument("--load", help="a family pickled by --save (no design)")
    ap.add_argument("--no-fixed", action="store_true")
    ap.add_argument("--coordinates", action="store_true",
                    help="also blend in the design model's own coordinates, at midpoints")
    a = ap.parse_args()
    base = load_parameters(preset_path("ltr_20hz"))
    model = load_model()
    speeds = tuple(float(x) for x in a.speeds.split(","))
    payloads = tuple(float(x) for x in a.payloads.split(","))
    if a.load:
        with open(a.load, "rb") as f:
            fam = pickle.load(f)
        print(f"family loaded from {a.load}")
    else:
        t0 = time.perf_counter()
        knobs = tuple(tuple(g.split(",")) for g in a.knobs.split(";") if g)
        fam = design_family(base, None, speeds, payloads, a.evaluations, a.travel_limit,
                            knobs=knobs, mapper=engine_map(a.jobs))
        t_design = time.perf_counter() - t0
        print(f"family design: {len(fam.nodes)} nodes ({len(fam.speeds_kmh)} speeds x "
              f"{len(fam.payloads)} payloads), {a.evaluations} designs tuned per node, "
              f"{a.jobs} worker(s): {t_design:.1f} s")
        if a.save:
            with open(a.save, "wb") as f:
                pickle.dump(fam, f)
    print(f"rule {fam.rule}; weights {fam.weight_rule}; {len(fam.states)} states")
    print("nodes (the local design at its own node):")
    t0 = time.perf_counter()
    nodes = grid(fam.controller, base, model, fam.speeds_kmh, fam.payloads)
    for (s, p), r in nodes.items():
        adj = fam.node(fam.speeds_kmh.index(s), fam.payloads.index(p)).adjust
        print(f"  {s:5.0f} {p:4.2f}  {row(r)}  adjust {np.round(adj, 2).tolist()}")
    print(f"  ({time.perf_counter() - t0:.1f} s)")
    lo, hi = fam.speeds_kmh[0], fam.speeds_kmh[-1]
    accept = tuple(np.round(np.arange(lo, hi + 1e-9, a.step), 6))
    t0 = time.perf_counter()
    res = grid(fam.controller, base, model, accept, ACCEPT_PAYLOADS)
    t_acc = time.perf_counter() - t0
    summary(f"scheduled, acceptance grid every {a.step:g} km/h x {ACCEPT_PAYLOADS}", res)
    print(f"acceptance grid evaluation: {t_acc:.1f} s ({len(res)} points, margins included)")
    worst = max(res.values(), key=lambda r: r.shortfall(AIM))
    print(f"worst point for the aim: {worst.speed_kmh:g} km/h, payload {worst.payload:g}: "
          f"{row(worst)}")
    if a.coordinates:
        with threadpool_limits(limits=1):
            coordinates_check(fam, base, model)
    if not a.no_fixed:
        fixed = design_robust(base, systems(model, operating_point(base, 300.0, 0.0)),
                              weights_of(base), dt=None).continuous
        summary("fixed ltr_20hz (300 km/h, empty) on the same grid, no margins",
                grid(lambda s, p: fixed, base, model, accept, ACCEPT_PAYLOADS, False))
    print("C step time, fixed and scheduled: not measured (the C schedule is issue 18 "
          "part 4, not built yet)")


if __name__ == "__main__":
    main()
