"""Speed of the FMUs under FMPy against the native C example and the runtime, in one run.

100 s at 1 ms of the default vehicle on the FRA 6 track at 300 km/h:

* FMPy, Co-Simulation, ``simulate_fmu`` of ``flexrail_complete.fmu`` (passive; the white
  noise γ as an input table of 1e5 rows; RK4 in 10 sub-steps of 0.1 ms per step);
* FMPy, the closed loop ``flexrail_complete.fmu`` + ``flexrail_lqg.fmu`` through FMPy's
  API (a master loop in Python, 1e5 steps, 6 FMI calls per step);
* the native C example (``generated/c/example_main.c``, gcc -O2: RK4 with one 1 ms step,
  passive and controlled, 2 x 100 s per run; its time is halved for one 100 s case);
* the runtime: ``flexrail.runtime.plant.simulate.simulate`` of the continuous-design closed loop
  (exact zero-order hold, 1e5 steps in numpy).

Each is the best of a few runs; the ratios are printed.

    python benchmarks/fmu.py [--cc gcc]
"""

from __future__ import annotations

import os as _os
import sys as _sys

_sys.path.insert(0, _os.path.dirname(_os.path.abspath(__file__)))
from timing import best_of  # noqa: E402

import argparse
import math
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

# The FMU's own cost without FMPy: the same FMI calls as FMPy's CS loop, from C.
DRIVER = r"""
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "fmi2Functions.h"
#include "fmu_model.h"

static void logger(fmi2ComponentEnvironment e, fmi2String n, fmi2Status s, fmi2String c,
                   fmi2String m, ...) { (void)e; (void)n; (void)s; (void)c; (void)m; }

int main(int argc, char **argv)
{
    long k, steps = atol(argv[1]);
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    fmi2Component c = fmi2Instantiate("b", fmi2CoSimulation, FMU_GUID, "", &cb, 0, 0);
    fmi2ValueReference g = 0, z = FMU_OUTPUT_VR;
    double v, acc = 0.0;
    struct timespec t0, t1;
    (void)argc;
    fmi2SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0);
    fmi2EnterInitializationMode(c);
    fmi2ExitInitializationMode(c);
    srand(1);
    clock_gettime(CLOCK_MONOTONIC, &t0);
    for (k = 0; k < steps; ++k) {
        v = (double)rand() / RAND_MAX - 0.5;
        fmi2SetReal(c, &g, 1, &v);
        fmi2DoStep(c, 1e-3 * (double)k, 1e-3, fmi2True);
        fmi2GetReal(c, &z, 1, &v);
        acc += v * v;
    }
    clock_gettime(CLOCK_MONOTONIC, &t1);
    printf("%.9f %g\n", (t1.tv_sec - t0.tv_sec) + 1e-9 * (t1.tv_nsec - t0.tv_nsec), acc);
    fmi2FreeInstance(c);
    return 0;
}
"""




def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--cc", default="gcc")
    args = ap.parse_args()
    import fmpy
    from fmpy.fmi2 import FMU2Slave

    from flexrail.emit import fmu as fmu_emit
    from flexrail.fmu_export import build_binary, fmu_trees
    from flexrail.params import default_parameters
    from flexrail.runtime.control.unreduced import design
    from flexrail.runtime.control.lqg import closed_loop
    from flexrail.runtime.model import load_model, systems
    from flexrail.runtime.plant.simulate import simulate

    params = default_parameters()
    dt, duration = 1e-3, 100.0
    steps = int(round(duration / dt))
    tmp = Path(tempfile.mkdtemp(prefix="flexrail-bench-fmu-"))
    trees = fmu_trees(params, ("complete", "controller"), "cs", dt)
    paths = {}
    for ident, files in trees.items():
        so = build_binary(ident, files, compiler=args.cc)
        paths[ident] = tmp / f"{ident}.fmu"
        paths[ident].write_bytes(fmu_emit.archive({**files,
                                                   f"binaries/linux64/{ident}.so": so}))

    sysm = systems(load_model(), params)
    plant, lqg = design(params, sysm)
    W = float(plant.W[0, 0])
    rng = np.random.default_rng(1)
    gamma = rng.standard_normal(steps + 1) * math.sqrt(W / dt)
    table = np.zeros(steps + 1, dtype=[("time", float), ("gamma", float)])
    table["time"] = np.arange(steps + 1) * dt
    table["gamma"] = gamma

    complete = str(paths["flexrail_complete"])
    t_cs, res = best_of(lambda: fmpy.simulate_fmu(
        complete, fmi_type="CoSimulation", stop_time=duration, input=table,
        output_interval=dt, output=["az_center"]), repeat=2)

    # the closed loop of two FMUs through FMPy's API
    def closed_loop_fmus():
        units = []
        for ident in ("flexrail_complete", "flexrail_lqg"):
            md = fmpy.read_model_description(str(paths[ident]))
            s = FMU2Slave(guid=md.guid, unzipDirectory=fmpy.extract(str(paths[ident])),
                          modelIdentifier=ident, instanceName=ident)
            s.instantiate()
            s.setupExperiment(startTime=0.0)
            s.enterInitializationMode()
            s.exitInitializationMode()
            units.append((s, {v.name: v.valueReference for v in md.modelVariables}))
        (p, pv), (c, cv) = units
        sensors = list(plant.measurements)
        y_p, y_c = [pv[s] for s in sensors], [cv[s] for s in sensors]
        u_p, u_c = [pv["u1"], pv["u2"]], [cv["u1"], cv["u2"]]
        g = [pv["gamma"]]
        for k in range(steps):
            # behind the plant's actuators the sensors read no command: y[k] first, then
            # u[k] = C xc[k] + D y[k] (the 1 ms LQG/LTR's feed-through) to the plant
            c.setReal(y_c, p.getReal(y_p))
            p.setReal(u_p, c.getReal(u_c))
            p.setReal(g, [gamma[k]])
            p.doStep(k * dt, dt)
            c.doStep(k * dt, dt)
        for s, _ in units:
            s.terminate()
            s.freeInstance()

    t_loop, _ = best_of(closed_loop_fmus, repeat=2)

    # the native C example, passive and controlled, 100 s each
    cdir = tmp / "c"
    cdir.mkdir()
    csrc = ROOT / "generated" / "c"
    exe = cdir / "example"
    subprocess.run([args.cc, "-std=c99", "-O2", "-I", str(csrc),
                    *(str(csrc / f) for f in ("flexrail_model.c", "flexrail_lqg.c",
                                              "example_main.c")), "-o", str(exe), "-lm"],
                   check=True)
    t_c2, _ = best_of(lambda: subprocess.run([str(exe), str(duration)], check=True,
                                             capture_output=True))
    t_c = t_c2 / 2

    # the complete FMU's C alone: a driver making FMPy's CS calls, gcc -O2
    from flexrail.fmu_export import fmi_headers
    ddir = tmp / "driver"
    ddir.mkdir()
    for rel, text in trees["flexrail_complete"].items():
        if rel.startswith("sources/"):
            (ddir / rel.split("/", 1)[1]).write_text(text)
    (ddir / "bench.c").write_text(DRIVER)
    drv = ddir / "bench"
    subprocess.run([args.cc, "-std=c99", "-O2", f"-I{fmi_headers()}", f"-I{ddir}",
                    *sorted(str(f) for f in ddir.glob("*.c")), "-o", str(drv), "-lm"],
                   check=True)
    t_drv = min(float(subprocess.run([str(drv), str(steps)], check=True, capture_output=True,
                                     text=True).stdout.split()[0]) for _ in range(3))

    loop = closed_loop(plant, lqg)
    t_rt, _ = best_of(lambda: simulate(loop, lqg.noise_intensity, duration, dt, seed=1))

    print(f"100 s at {dt * 1e3:g} ms ({steps} steps), complete system "
          f"{len(plant.states)} states, controller {len(plant.states)} states")
    rows = [("FMPy simulate_fmu, CS, passive (RK4 10 x 0.1 ms)", t_cs),
            ("FMPy API master loop, plant + controller FMUs", t_loop),
            ("the FMU's C alone, CS calls from a C driver", t_drv),
            ("native C example, one 100 s case (RK4 1 x 1 ms)", t_c),
            ("runtime simulate (exact ZOH, numpy), closed loop", t_rt)]
    for name, t in rows:
        print(f"  {name:<52}{t * 1e3:10.1f} ms")
    print(f"FMPy CS passive / native C example        {t_cs / t_c:8.1f} x")
    print(f"FMPy closed loop / native C example       {t_loop / t_c:8.1f} x")
    print(f"FMU C alone / native C example            {t_drv / t_c:8.1f} x   "
          f"(10 RK4 sub-steps per step against 1)")
    print(f"FMPy CS passive / runtime simulate        {t_cs / t_rt:8.1f} x")
    print(f"FMPy closed loop / runtime simulate       {t_loop / t_rt:8.1f} x")
    print(f"(az_center RMS of the FMPy passive run: {np.sqrt(np.mean(res['az_center']**2)):.4g}"
          f" m/s^2)")


if __name__ == "__main__":
    sys.exit(main())
