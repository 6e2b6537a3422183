"""Wall time of a cold `flexrail generate` for N = 1, 3, 6 against `import sympy` (the floor).

Each run is a fresh interpreter (nothing cached in memory), writing into a new, empty
folder (so no controller on disk is reused).  The machine may be shared, so
`python -c "import sympy"` and `flexrail generate` run side by side, alternating, and the
figure is the median over the pairs of each pair's ratio; the ratio of CPU times and the
load average are printed beside it.  Issue 15 asks for <= 5x `import sympy` at N = 1
(aim 3x).

    python benchmarks/generate.py [--pairs 5] [--modes 1,3,6]

Measured (this machine: 2 shared cores, load average about 4, PYTHONDONTWRITEBYTECODE=1;
median of 5 pairs, wall time; x cpu in brackets), before and after issue 15's work on
generate's time (branch gentime2):

    modes   before (025a8e4)     after
      1      7.40x (7.55)     5.63x (5.57)
      3     11.97x (11.87)    7.86x (7.63)
      6     19.76x (20.19)   11.91x (12.06)

With the actuator block derived too (derive/actuator.py, about 0.1 s), at load 0.8:
5.18x (spread 4.09-6.00 over 5 pairs; x cpu 5.44) at N = 1.  With the 1 ms LQG/LTR and
its roll-off (56 states), at load 1.1: 4.94x (4.83-5.72; x cpu 5.20) at N = 1, 6.97x at
N = 3, 10.97x at N = 6; NumPy and SciPy's linalg, imported for the design, are 1.0 s of
the 4.2 s (``python -X importtime``), the design itself 0.3 s.

Importing what generate needs, before any work (SymPy, NumPy, SciPy's linalg, Jinja2), is
by itself about 2.1x ``import sympy``, and flexrail's own modules, compiled on every run
without a bytecode cache, add about 0.3x.
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time


def run(cmd: list[str]) -> tuple[float, float]:
    """Wall time and CPU time (user + system) of one run of ``cmd``."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    elapsed = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return elapsed, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def pairs(n_modes: int, count: int):
    """``count`` pairs ((wall, cpu) of import sympy, (wall, cpu) of flexrail generate)."""
    out = []
    for _ in range(count):
        floor = run([sys.executable, "-c", "import sympy"])
        with tempfile.TemporaryDirectory() as tmp:
            gen = run([sys.executable, "-m", "flexrail", "generate", "--modes", str(n_modes),
                       "--out", os.path.join(tmp, "generated")])
        out.append((floor, gen))
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--pairs", type=int, default=5)
    ap.add_argument("--modes", default="1,3,6", help="comma-separated numbers of modes")
    args = ap.parse_args()
    run([sys.executable, "-c", "import sympy"])           # warm the file cache once
    print(f"{'modes':>5} {'sympy s':>8} {'generate s':>10} {'x import':>9} {'spread':>13} "
          f"{'x cpu':>6} {'load':>5}")
    for n in (int(v) for v in args.modes.split(",")):
        ps = pairs(n, args.pairs)
        ratios = sorted(g[0] / f[0] for f, g in ps)
        cpu = statistics.median(g[1] / f[1] for f, g in ps)
        floor = statistics.median(f[0] for f, _ in ps)
        gen = statistics.median(g[0] for _, g in ps)
        print(f"{n:>5} {floor:8.3f} {gen:10.3f} {statistics.median(ratios):9.2f} "
              f"{ratios[0]:6.2f}-{ratios[-1]:<6.2f} {cpu:6.2f} {os.getloadavg()[0]:5.2f}")
    print("x import: median over the pairs of (generate / import sympy), wall time; spread: "
          "its min-max; x cpu: the median ratio of CPU times (user + system), steadier on a "
          "loaded machine; load: 1-minute load average after the pairs")


if __name__ == "__main__":
    main()
