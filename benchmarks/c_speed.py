"""Speed of the generated C against the generated Python and plain numpy, in one run.

Nanoseconds per call of ``flexrail_derivatives``, ``flexrail_complete_derivatives``,
``flexrail_state_space`` and ``flexrail_complete_state_space``, called in a C loop (a small
timing driver compiled ``-O2`` beside the generated C, in a temporary folder), against
the generated Python ``state_space(params)`` / ``complete_system(params)`` and a plain
numpy derivative ``A@x + B1@zw_dot + B2@zw + B3@u`` with precomputed matrices; printed as
ratios.  Floating-point operations per call come from the emitted code (``+ - * /``
counted by :func:`flexrail.emit.c.operation_count`; the ``exp/sin/cos`` calls of the mode
shapes are listed apart); GFLOP/s achieved is compared with a dense C mat-vec compiled
the same way (its best GFLOP/s over a few sizes, one row at a time or four, is taken as the
practical limit of scalar C at these flags).

The LQG controller (``flexrail_lqg.h``): nanoseconds per ``flexrail_lqg_step`` against
``DiscreteLQG.step`` (Python) and the same two mat-vecs in plain numpy; and closed-loop
steps per second, one step being what the example does every 1 ms -- the sensors
``y = C1 x + D1 u`` (dense, precomputed), one controller step and one RK4 step of the
complete system (4 derivative evaluations) or one explicit Euler step (1 evaluation) --
in C, against the same loop in numpy (dense A) and against the whole sampled-data loop as
one precomputed 2n x 2n mat-vec in numpy.

    python benchmarks/c_speed.py [--modes 1] [--cc gcc]
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
import timeit
import types
from pathlib import Path

import numpy as np

DRIVER = r"""
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <time.h>

#include "flexrail_model.h"
#include "flexrail_lqg.h"

void dense_matvec(int n, const double *A, const double *x, double *y);
void dense_matvec4(int n, const double *A, const double *x, double *y);

/* One closed-loop step as in example_main.c: sensors, controller, then RK4 or Euler. */
static void loop_step(const flexrail_params *p, const double *C1, const double *D1,
                      flexrail_lqg_state *s, double *x, double gamma_noise, double *u,
                      int rk4)
{
    double y[FLEXRAIL_NY], k1[FLEXRAIL_NXC], k2[FLEXRAIL_NXC], k3[FLEXRAIL_NXC],
        k4[FLEXRAIL_NXC], xt[FLEXRAIL_NXC];
    const double dt = FLEXRAIL_LQG_DT;
    int i, j;
    flexrail_lqg_output(s, u);
    for (i = 0; i < FLEXRAIL_NY; ++i) {
        double acc = 0.0;
        for (j = 0; j < FLEXRAIL_NXC; ++j) acc += C1[i * FLEXRAIL_NXC + j] * x[j];
        for (j = 0; j < FLEXRAIL_NU; ++j) acc += D1[i * FLEXRAIL_NU + j] * u[j];
        y[i] = acc;
    }
    flexrail_lqg_step(s, y, u);
    flexrail_complete_derivatives(p, x, gamma_noise, u, k1);
    if (!rk4) {
        for (i = 0; i < FLEXRAIL_NXC; ++i) x[i] += dt * k1[i];
        return;
    }
    for (i = 0; i < FLEXRAIL_NXC; ++i) xt[i] = x[i] + 0.5 * dt * k1[i];
    flexrail_complete_derivatives(p, xt, gamma_noise, u, k2);
    for (i = 0; i < FLEXRAIL_NXC; ++i) xt[i] = x[i] + 0.5 * dt * k2[i];
    flexrail_complete_derivatives(p, xt, gamma_noise, u, k3);
    for (i = 0; i < FLEXRAIL_NXC; ++i) xt[i] = x[i] + dt * k3[i];
    flexrail_complete_derivatives(p, xt, gamma_noise, u, k4);
    for (i = 0; i < FLEXRAIL_NXC; ++i)
        x[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
}

static double now(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

volatile double sink;

/* ns per call: the loop count doubles until a pass takes 50 ms; best of 5 passes. */
#define TIME(label, body) do { \
    long n_ = 256, i; int r_; double t_, best_ = 1e300; \
    for (;;) { t_ = now(); for (i = 0; i < n_; ++i) { body; } t_ = now() - t_; \
               if (t_ > 0.05) break; n_ *= 2; } \
    for (r_ = 0; r_ < 5; ++r_) { t_ = now(); for (i = 0; i < n_; ++i) { body; } \
               t_ = now() - t_; if (t_ < best_) best_ = t_; } \
    printf("%s %.4f\n", label, 1e9 * best_ / (double)n_); } while (0)

#define NMAX 256
static double Ad[NMAX * NMAX], xd[NMAX], yd[NMAX];

int main(void)
{
    flexrail_params p;
    double x[FLEXRAIL_NX], zw[FLEXRAIL_NW], zwd[FLEXRAIL_NW], u[FLEXRAIL_NU];
    double xdot[FLEXRAIL_NX], xc[FLEXRAIL_NXC], xcdot[FLEXRAIL_NXC];
    static double A[FLEXRAIL_NX * FLEXRAIL_NX], B1[FLEXRAIL_NX * FLEXRAIL_NW],
        B2[FLEXRAIL_NX * FLEXRAIL_NW], B3[FLEXRAIL_NX * FLEXRAIL_NU];
    static double Ac[FLEXRAIL_NXC * FLEXRAIL_NXC], B1c[FLEXRAIL_NXC],
        B2c[FLEXRAIL_NXC * FLEXRAIL_NU];
    double W, acc = 0.0;
    int k, sizes[4] = {FLEXRAIL_NX, FLEXRAIL_NXC, 64, NMAX};
    char label[64];
    static double C1c[FLEXRAIL_NY * FLEXRAIL_NXC], D1c[FLEXRAIL_NY * FLEXRAIL_NU];
    double yl[FLEXRAIL_LQG_NY], ul[FLEXRAIL_LQG_NU], xl[FLEXRAIL_NXC] = {0.0};
    flexrail_lqg_state s;

    flexrail_params_default(&p);
    for (k = 0; k < FLEXRAIL_NX; ++k) x[k] = 1e-3 * (k + 1);
    for (k = 0; k < FLEXRAIL_NXC; ++k) xc[k] = 1e-3 * (k + 1);
    for (k = 0; k < FLEXRAIL_NW; ++k) { zw[k] = 1e-3 * k; zwd[k] = 1e-2 * k; }
    for (k = 0; k < FLEXRAIL_NU; ++k) u[k] = 100.0 * (k + 1);
    for (k = 0; k < NMAX * NMAX; ++k) Ad[k] = 1.0 / (1.0 + (k % 97));
    for (k = 0; k < NMAX; ++k) xd[k] = 1.0 / (2.0 + k);

    TIME("derivatives", { x[0] = 1e-9 * (double)(i & 15);
                          flexrail_derivatives(&p, x, zw, zwd, u, xdot); acc += xdot[6]; });
    TIME("complete_derivatives", { xc[0] = 1e-9 * (double)(i & 15);
                          flexrail_complete_derivatives(&p, xc, 1e-3, u, xcdot);
                          acc += xcdot[6]; });
    TIME("state_space", { p.Mb += 1e-9; flexrail_state_space(&p, A, B1, B2, B3);
                          acc += A[6 * FLEXRAIL_NX]; });
    TIME("complete_state_space", { p.Mb += 1e-9;
                          flexrail_complete_state_space(&p, Ac, B1c, B2c, &W);
                          acc += Ac[6 * FLEXRAIL_NXC]; });
    flexrail_params_default(&p);
    flexrail_complete_outputs(&p, C1c, D1c, NULL, NULL);
    flexrail_lqg_init(&s);
    for (k = 0; k < FLEXRAIL_LQG_NY; ++k) yl[k] = 1e-3 * (k + 1);
    TIME("lqg_step", { yl[0] = 1e-9 * (double)(i & 15); flexrail_lqg_step(&s, yl, ul);
                       acc += ul[0]; });
    flexrail_lqg_init(&s);
    TIME("loop_rk4", { loop_step(&p, C1c, D1c, &s, xl, 1e-3 * (double)((i & 7) - 3), ul, 1);
                       acc += xl[0]; });
    flexrail_lqg_init(&s);
    for (k = 0; k < FLEXRAIL_NXC; ++k) xl[k] = 0.0;
    TIME("loop_euler", { loop_step(&p, C1c, D1c, &s, xl, 1e-3 * (double)((i & 7) - 3), ul,
                                   0); acc += xl[0]; });
    for (k = 0; k < 4; ++k) {
        const int n = sizes[k];
        sprintf(label, "dense_matvec_%d", n);
        TIME(label, { xd[0] = 1e-9 * (double)(i & 15); dense_matvec(n, Ad, xd, yd);
                      acc += yd[0]; });
        if (n % 4 == 0) {
            sprintf(label, "dense_matvec4_%d", n);
            TIME(label, { xd[0] = 1e-9 * (double)(i & 15); dense_matvec4(n, Ad, xd, yd);
                          acc += yd[0]; });
        }
    }
    sink = acc;
    return 0;
}
"""

DENSE = r"""
void dense_matvec(int n, const double *A, const double *x, double *y)
{
    int i, j;
    for (i = 0; i < n; ++i) {
        double s = 0.0;
        for (j = 0; j < n; ++j) {
            s += A[i * n + j] * x[j];
        }
        y[i] = s;
    }
}

/* Four rows at a time: four independent sums, so the adds' latency overlaps (n % 4 == 0). */
void dense_matvec4(int n, const double *A, const double *x, double *y)
{
    int i, j;
    for (i = 0; i + 3 < n; i += 4) {
        double s0 = 0.0, s1 = 0.0, s2 = 0.0, s3 = 0.0;
        for (j = 0; j < n; ++j) {
            s0 += A[i * n + j] * x[j];
            s1 += A[(i + 1) * n + j] * x[j];
            s2 += A[(i + 2) * n + j] * x[j];
            s3 += A[(i + 3) * n + j] * x[j];
        }
        y[i] = s0; y[i + 1] = s1; y[i + 2] = s2; y[i + 3] = s3;
    }
}
"""


def c_timings(files: dict[str, str], cc: str) -> dict[str, float]:
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        for rel, text in files.items():
            if rel.startswith("c/"):
                (d / rel[2:]).write_text(text)
        (d / "bench.c").write_text(DRIVER)
        (d / "dense.c").write_text(DENSE)
        subprocess.run([cc, "-std=c99", "-O2", "-o", "bench", "bench.c", "dense.c",
                        "flexrail_model.c", "flexrail_lqg.c", "-lm"], cwd=d, check=True)
        out = subprocess.run(["./bench"], cwd=d, check=True, capture_output=True,
                             text=True).stdout
    return {name: float(v) for name, v in (line.split() for line in out.splitlines())}


def python_ns(fn, repeat: int = 5) -> float:
    timer = timeit.Timer(fn)
    n, _ = timer.autorange()
    return 1e9 * min(timer.repeat(repeat, n)) / n


def lqg_report(ct: dict[str, float], dlqg, cs: dict, cost: dict, peak: float,
               step_flops: int) -> None:
    """The controller's figures: C against Python and numpy, flops against the peak."""
    nxh, ny, nu = dlqg.n_states, len(dlqg.sensors), len(dlqg.actuators)
    nxc = np.asarray(cs["A"]).shape[0]     # the plant's (complete system) states
    rng = np.random.default_rng(1)
    xh, y = rng.normal(size=nxh) * 1e-3, rng.normal(size=ny) * 1e-3
    Ad, Bd, Cd = dlqg.Ad, dlqg.Bd, dlqg.Cd
    py_step = python_ns(lambda: dlqg.step(xh, y))
    np_step = python_ns(lambda: (Cd @ xh, Ad @ xh + Bd @ y))

    A, B1, B2 = cs["A"], cs["B1"][:, 0], cs["B2"]
    C1, D1, dt = cs["C1"], cs["D1"], dlqg.dt
    state = {"x": rng.normal(size=nxc) * 1e-3, "xh": xh.copy()}

    def numpy_loop(rk4: bool) -> None:
        x, xhat = state["x"], state["xh"]
        u = Cd @ xhat
        yk = C1 @ x + D1 @ u
        state["xh"] = Ad @ xhat + Bd @ yk
        g = 1e-3
        k1 = A @ x + B1 * g + B2 @ u
        if not rk4:
            state["x"] = x + dt * k1
            return
        k2 = A @ (x + 0.5 * dt * k1) + B1 * g + B2 @ u
        k3 = A @ (x + 0.5 * dt * k2) + B1 * g + B2 @ u
        k4 = A @ (x + dt * k3) + B1 * g + B2 @ u
        state["x"] = x + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)

    from flexrail.runtime.control.discrete import sampled_data_loop
    from flexrail.runtime.plant.system import Plant
    plant = Plant(A=A, Bw=cs["B1"], Bu=B2, C1=C1, D1=D1, C2=cs["C2"], D=cs["D"],
                  W=np.array([[float(cs["W"])]]), states=tuple(f"x{i}" for i in range(nxc)),
                  noise_inputs=("gamma",), control_inputs=dlqg.actuators,
                  measurements=dlqg.sensors,
                  performance=tuple(f"z{i}" for i in range(cs["C2"].shape[0])))
    L = sampled_data_loop(plant, dlqg)
    s, w = rng.normal(size=L.A.shape[0]) * 1e-3, rng.normal(size=L.B.shape[1])
    np_rk4 = python_ns(lambda: numpy_loop(True))
    np_euler = python_ns(lambda: numpy_loop(False))
    np_zoh = python_ns(lambda: L.A @ s + L.B @ w)

    deriv = cost["complete_derivatives"]["flops"]
    sensors = 2 * ny * (nxc + nu)
    loop_flops = {"loop_rk4": step_flops + sensors + 4 * deriv + 13 * nxc,
                  "loop_euler": step_flops + sensors + deriv + 2 * nxc}
    print(f"LQG controller: NY={ny}, NU={nu}, NXHAT={nxh}, dt = {dt:g} s "
          f"(design hash {dlqg.design_hash})")
    print(f"{'C':<32}{'C ns':>9}  {'against':<32}{'ns':>10}{'x C':>8}"
          f"{'flops':>7}{'GFLOP/s':>9}{'of peak':>9}")
    gf = step_flops / ct["lqg_step"]
    for label, pns in (("python DiscreteLQG.step", py_step), ("numpy Cd@x, Ad@x+Bd@y", np_step)):
        print(f"{'flexrail_lqg_step':<32}{ct['lqg_step']:9.1f}  {label:<32}{pns:10.0f}"
              f"{pns / ct['lqg_step']:8.0f}{step_flops:7d}{gf:9.2f}{gf / peak:9.0%}")
    print("closed loop, one 1 ms step (sensors + controller + plant):")
    for name, label, pns in (("loop_rk4", "numpy, same RK4 loop", np_rk4),
                             ("loop_euler", "numpy, same Euler loop", np_euler),
                             ("loop_rk4", "numpy, ZOH loop as one mat-vec", np_zoh)):
        f = loop_flops[name]
        gf = f / ct[name]
        print(f"  C {name:<28}{ct[name]:9.1f}  {label:<32}{pns:10.0f}{pns / ct[name]:8.1f}"
              f"{f:7d}{gf:9.2f}{gf / peak:9.0%}")
    for name in ("loop_rk4", "loop_euler"):
        print(f"  C {name}: {1e9 / ct[name]:,.0f} closed-loop steps/s "
              f"= {1e9 * dt / ct[name]:,.0f}x real time at {dt:g} s per step")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--modes", type=int, default=1)
    ap.add_argument("--cc", default=shutil.which("gcc") or "cc")
    args = ap.parse_args()

    from flexrail.generation import generated_files
    from flexrail.emit import c, c_controller
    from flexrail.params import load_parameters
    from flexrail.runtime.control.export import controller_context

    ir, dlqg, files, note = generated_files(load_parameters(modes=args.modes))
    if dlqg is None:
        sys.exit(f"no controller for this model: {note}")
    ctx = ir.to_context()
    cost = {k: f["cost"] for k, f in c.c_model(ctx)["functions"].items()}
    module = types.ModuleType("flexrail_model_bench")
    exec(compile(files["flexrail_model.py"], module.__name__, "exec"), module.__dict__)

    ct = c_timings(files, args.cc)
    params = {p["name"]: p["value"] for p in ctx["parameters"]}
    ss, cs = module.state_space(params), module.complete_system(params)
    nx, nxc = len(ss["A"]), len(cs["A"])
    rng = np.random.default_rng(0)
    x, zw, zwd, u = (rng.normal(size=n) for n in (nx, 4, 4, 2))
    A, B1, B2, B3 = (ss[k] for k in ("A", "B1", "B2", "B3"))
    Ac, B1c, B2c = cs["A"], cs["B1"][:, 0], cs["B2"]
    xc, g = rng.normal(size=nxc), 0.1
    py = {
        "derivatives": ("numpy A@x+B1@zwd+B2@zw+B3@u",
                        python_ns(lambda: A @ x + B1 @ zwd + B2 @ zw + B3 @ u)),
        "complete_derivatives": ("numpy A@x+B1*gamma+B2@u",
                                 python_ns(lambda: Ac @ xc + B1c * g + B2c @ u)),
        "state_space": ("python state_space(params)",
                        python_ns(lambda: module.state_space(params))),
        "complete_state_space": ("python complete_system(params)",
                                 python_ns(lambda: module.complete_system(params))),
    }
    dense = {int(k.rsplit("_", 1)[1]): v for k, v in ct.items() if k.startswith("dense_matvec_")}
    dense4 = {int(k.rsplit("_", 1)[1]): v for k, v in ct.items()
              if k.startswith("dense_matvec4_")}
    dense_gflops = {n: 2.0 * n * n / ns for n, ns in dense.items()}
    dense4_gflops = {n: 2.0 * n * n / ns for n, ns in dense4.items()}
    peak = max([*dense_gflops.values(), *dense4_gflops.values()])

    print(f"flexrail C speed: {Path(args.cc).name} -O2, {ir.n_modes} mode(s), Pade "
          f"{ir.pade_order}, NX={nx}, NXC={nxc}; best of 5 (ns per call)")
    print(f"{'C function':<32}{'C ns':>9}  {'against':<32}{'ns':>10}{'x C':>8}"
          f"{'flops':>7}{'calls':>6}{'GFLOP/s':>9}{'of peak':>9}")
    for name in ("derivatives", "complete_derivatives", "state_space", "complete_state_space"):
        label, pns = py[name]
        f = cost[name]
        gf = f["flops"] / ct[name]
        print(f"flexrail_{name:<23}{ct[name]:9.1f}  {label:<32}{pns:10.0f}{pns / ct[name]:8.0f}"
              f"{f['flops']:7d}{f['calls']:6d}{gf:9.2f}{gf / peak:9.0%}")
    lqg_report(ct, dlqg, cs, cost, peak,
               c_controller.c_controller(controller_context(dlqg, dlqg.model_content_hash,
                                                            "bench"))["flops"])
    print("dense C mat-vec (the practical limit, same compiler and flags):")
    for n in sorted(dense):
        four = (f"   four rows at a time {dense4[n]:10.1f} ns  {dense4_gflops[n]:6.2f} GFLOP/s"
                if n in dense4 else "")
        print(f"  {n:>3} x {n:<3} {dense[n]:10.1f} ns  {dense_gflops[n]:6.2f} GFLOP/s{four}")
    print(f"practical peak taken as {peak:.2f} GFLOP/s. 'calls' are exp/sin/cos of the mode "
          "shapes (not in flops);\nthe derivatives recompute every parameter-only temporary "
          "on each call (the API takes params).")


if __name__ == "__main__":
    sys.exit(main())
