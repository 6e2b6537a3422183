"""The controller family scheduled on speed and payload (control/schedule.py, issue 18
parts 1-2), on the exact-delay plant with the 20 Hz actuators.

* the time to design the family (local LQG/LTR designs on the grid, each node's weights
  tuned on the exact plant), the node designs run by the sweep's process pool;
* each node's own figures (reductions, travel, bogie ends, forces, disk margins);
* the acceptance grid: the scheduled controller frozen at every point of speed (step
  ``--step`` km/h) × payload {0, 0.25, 0.5, 0.75, 1}, on the exact plant at that point:
  stability, the must (>= 50 / 40 %, every limit, margins >= 1.0 / 0.8) and the aim
  (>= 60 / 50 %), the worst shortfall per speed and where;
* the fixed 300 km/h design (ltr_20hz) on the same grid, for comparison;
* the C family (``flexrail_lqg_schedule.{h,c}``, the family's 1 ms nodes): the bytes of
  its constant tables (the header's figure, and the symbols' sizes in the compiled object
  by ``nm``) and of its state, against the shipped fixed controller's
  (``generated/c/flexrail_lqg.c``); the time of one C step, fixed
  (``flexrail_lqg_step``) against scheduled (``flexrail_lqg_schedule`` at a new point and
  ``flexrail_lqg_schedule_step`` every sample, and the step alone), measured in one C
  driver in the same run (gcc -O2, best of 7 repeats of 20000 samples).

Measured on the shared 2-core machine (load 4-6 from other jobs), default grid 200, 240,
280, 300, 320, 340, 360 km/h x payload 0, 0.5, 1, four knobs, 80 designs per node: family
563 s with 2 workers; acceptance grid (165 points with margins) 49 s; 165/165 stable,
165/165 meet the must, 81/165 the aim (worst 335 km/h, half load: -50.6 / -41.7 %).
Again with the 1 ms nodes, before the 80 Hz command roll-off (load 8 from other jobs:
family 893 s): the same figures; the 1 ms family's frozen sampled-data loops stable at
165/165. With the roll-off (``--evaluations 0 --c-only``, the same dimensions): C tables
598 832 bytes (21.5 x the fixed controller's 27 840), state 28 984 bytes; one C step
2.44 us scheduled vs 2.42 us fixed (1.01 x), 11.9 us (4.9 x) rescheduled every sample.

    python benchmarks/schedule.py                 # the default grid, 80 designs/node
    python benchmarks/schedule.py --speeds 200,220,...  --evaluations 0 --jobs 1
    python benchmarks/schedule.py --evaluations 0 --c-only   # the C cost alone, 7 x 3 nodes
"""

from __future__ import annotations

import os as _os
import sys as _sys

_sys.path.insert(0, _os.path.dirname(_os.path.abspath(__file__)))

import argparse
import math
import pickle
import re
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

from flexrail.params import load_parameters, preset_path
from flexrail.runtime.control.robust import design_robust, weights_of
from flexrail.runtime.control.envelope import AIM, MUST, judge_point, operating_point
from flexrail.runtime.control.schedule import (DEFAULT_PAYLOADS, DEFAULT_SPEEDS_KMH,
                                               design_family)
from flexrail.runtime.model import load_model, systems
from flexrail.schedule_export import pool_map

ACCEPT_PAYLOADS = (0.0, 0.25, 0.5, 0.75, 1.0)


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


DRIVER = r"""
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "flexrail_lqg.h"
#include "flexrail_lqg_schedule.h"

static double now(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

static unsigned long seed = 12345UL;
static double noise(void)              /* a small pseudo-random measurement */
{
    seed = seed * 1103515245UL + 12345UL;
    return 1e-3 * ((double)((seed >> 16) & 0x7fff) / 16384.0 - 1.0);
}

int main(int argc, char **argv)
{
    long n = argc > 1 ? atol(argv[1]) : 20000, k;
    int r, i;
    double y[4], u[2], sink = 0.0, best[3] = {1e9, 1e9, 1e9};
    flexrail_lqg_state f;
    flexrail_lqg_schedule_state s;
    for (r = 0; r < 7; ++r) {
        double t0;
        flexrail_lqg_init(&f);
        t0 = now();
        for (k = 0; k < n; ++k) {
            for (i = 0; i < 4; ++i) y[i] = noise();
            flexrail_lqg_step(&f, y, u);
            sink += u[0];
        }
        t0 = (now() - t0) / (double)n;
        if (t0 < best[0]) best[0] = t0;

        flexrail_lqg_schedule_init(&s);
        t0 = now();
        for (k = 0; k < n; ++k) {
            double v = (200.0 + 160.0 * (double)k / (double)n) / 3.6;
            for (i = 0; i < 4; ++i) y[i] = noise();
            flexrail_lqg_schedule(&s, v, 0.37);
            flexrail_lqg_schedule_step(&s, y, u);
            sink += u[0];
        }
        t0 = (now() - t0) / (double)n;
        if (t0 < best[1]) best[1] = t0;

        flexrail_lqg_schedule_init(&s);
        flexrail_lqg_schedule(&s, 290.0 / 3.6, 0.37);
        t0 = now();
        for (k = 0; k < n; ++k) {
            for (i = 0; i < 4; ++i) y[i] = noise();
            flexrail_lqg_schedule_step(&s, y, u);
            sink += u[0];
        }
        t0 = (now() - t0) / (double)n;
        if (t0 < best[2]) best[2] = t0;
    }
    printf("%.6e %.6e %.6e %lu %lu %g\n", best[0], best[1], best[2],
           (unsigned long)sizeof(flexrail_lqg_state),
           (unsigned long)sizeof(flexrail_lqg_schedule_state), sink);
    return 0;
}
"""


def _nm_bytes(obj: Path, pattern: str) -> int:
    """Sum of the sizes of the data symbols matching ``pattern`` in ``obj`` (nm -S)."""
    out = subprocess.run(["nm", "-S", str(obj)], capture_output=True, text=True,
                         check=True).stdout
    total = 0
    for line in out.splitlines():
        parts = line.split()
        if len(parts) == 4 and parts[2] in "rRdD" and re.fullmatch(pattern, parts[3]):
            total += int(parts[1], 16)
    return total


def c_cost(fam, model) -> None:
    """The C family's tables (bytes) and the time of one step, fixed vs scheduled."""
    from flexrail import __version__
    from flexrail.emit import c_schedule, write
    from flexrail.runtime.control.export import schedule_context
    from flexrail.runtime.control.schedule_file import family_document
    gcc = shutil.which("gcc")
    if fam.dt is None:
        print("C cost: the family has no 1 ms nodes (designed with dt None): not measured")
        return
    if gcc is None:
        print("C cost: no gcc: not measured")
        return
    root = Path(__file__).resolve().parents[1]
    dh = family_document(fam, {})["design"]["design_hash"]
    files = c_schedule.render(schedule_context(fam, model.content_hash, "bench", dh))
    files = {rel.split("/", 1)[1]: text for rel, text in files.items()}
    for name in ("flexrail_lqg.h", "flexrail_lqg.c"):
        files[name] = (root / "generated" / "c" / name).read_text()
    files["driver.c"] = DRIVER
    with tempfile.TemporaryDirectory() as tmp:
        write(files, tmp)
        t = Path(tmp)
        flags = ["-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-pedantic"]
        for src in ("flexrail_lqg_schedule", "flexrail_lqg"):
            subprocess.run([gcc, *flags, "-c", f"{src}.c", "-o", f"{src}.o"], cwd=t,
                           check=True)
        subprocess.run([gcc, "-std=c99", "-O2", "driver.c", "flexrail_lqg_schedule.o",
                        "flexrail_lqg.o", "-o", "driver"], cwd=t, check=True)
        sched_bytes = _nm_bytes(t / "flexrail_lqg_schedule.o",
                                r"flexrail_lqg_schedule_(Phi|Gu|C1|K|M|speed_kmh|payload)")
        fixed_bytes = _nm_bytes(t / "flexrail_lqg.o", r"flexrail_lqg_(Ad|Bd|Cd|Dd)")
        header = re.search(r"_TABLE_BYTES (\d+)",
                           files["flexrail_lqg_schedule.h"]).group(1)
        out = subprocess.run([str(t / "driver"), "20000"], capture_output=True, text=True,
                             check=True).stdout.split()
    fixed, moving, still = (float(x) for x in out[:3])
    fsize, ssize = int(out[3]), int(out[4])
    print(f"C family: {len(fam.nodes)} nodes x {len(fam.states)} states at {fam.dt:g} s")
    print(f"  constant tables: {sched_bytes} bytes ({sched_bytes / 1024:.1f} KiB; header "
          f"says {header}), against the fixed controller's {fixed_bytes} bytes "
          f"({sched_bytes / fixed_bytes:.1f}x)")
    print(f"  state: {ssize} bytes (it holds the blended matrices), fixed {fsize} bytes")
    print(f"  one step, best of 7 x 20000: fixed flexrail_lqg_step {fixed * 1e6:.2f} us; "
          f"scheduled, rescheduled every sample {moving * 1e6:.2f} us "
          f"({moving / fixed:.2f}x); scheduled step alone {still * 1e6:.2f} us "
          f"({still / fixed:.2f}x)")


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
    ap.add_argument("--c-only", action="store_true",
                    help="only the C family's cost (no judging on the exact plant)")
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
                            knobs=knobs, mapper=pool_map(a.jobs))
        t_design = time.perf_counter() - t0
        print(f"family design: {len(fam.nodes)} nodes ({len(fam.speeds_kmh)} speeds x "
              f"{len(fam.payloads)} payloads), {a.evaluations} designs tuned per node, "
              f"{a.jobs} worker(s): {t_design:.1f} s")
        if a.save:
            with open(a.save, "wb") as f:
                pickle.dump(fam, f)
    print(f"rule {fam.rule}; weights {fam.weight_rule}; {len(fam.states)} states")
    if a.c_only:
        c_cost(fam, model)
        return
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
    if fam.dt is not None:
        from flexrail.runtime.control.margins import input_loop
        t0 = time.perf_counter()
        with threadpool_limits(limits=1):
            ok = [input_loop(systems(model, operating_point(base, s, p)).exact_vehicle(),
                             fam.discrete_controller(s, p), fam.actuator_bandwidth_hz
                             ).is_stable() for s in accept for p in ACCEPT_PAYLOADS]
        print(f"1 ms family (current estimator of the blend): frozen sampled-data loops "
              f"stable at {sum(ok)}/{len(ok)} acceptance points "
              f"({time.perf_counter() - t0:.1f} s)")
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
    c_cost(fam, model)


if __name__ == "__main__":
    main()
