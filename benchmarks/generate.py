"""Wall time of a cold `flexrail generate` for N = 1, 3, 6 against `import sympy` (the floor).

Each run is a fresh interpreter (nothing cached in memory), writing into a new, empty
temporary folder (so no controller on disk is reused).  The machine may be shared, so
`python -c "import sympy"` and `flexrail generate` run side by side, alternating, and the
figure is the median over the pairs of each pair's ratio; the load average is printed
beside it.  Issue 15 asks for <= 5x `import sympy` at N = 1 (aim 3x).

    python benchmarks/generate.py [--pairs 5] [--modes 1,3,6]
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time


def wall(cmd: list[str]) -> float:
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    return time.perf_counter() - t0


def pairs(n_modes: int, count: int) -> list[tuple[float, float]]:
    """``count`` pairs (import sympy, flexrail generate), each generate into a new folder."""
    out = []
    for _ in range(count):
        floor = wall([sys.executable, "-c", "import sympy"])
        with tempfile.TemporaryDirectory() as tmp:
            gen = wall([sys.executable, "-m", "flexrail", "generate", "--modes", str(n_modes),
                        "--out", os.path.join(tmp, "generated")])
        out.append((floor, gen))
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--pairs", type=int, default=5)
    ap.add_argument("--modes", default="1,3,6", help="comma-separated numbers of modes")
    args = ap.parse_args()
    wall([sys.executable, "-c", "import sympy"])          # warm the file cache once
    print(f"{'modes':>5} {'sympy s':>8} {'generate s':>10} {'x import':>9} {'spread':>13} "
          f"{'load':>5}")
    for n in (int(v) for v in args.modes.split(",")):
        ps = pairs(n, args.pairs)
        ratios = sorted(g / f for f, g in ps)
        floor = statistics.median(f for f, _ in ps)
        gen = statistics.median(g for _, g in ps)
        load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
        print(f"{n:>5} {floor:8.3f} {gen:10.3f} {statistics.median(ratios):9.2f} "
              f"{ratios[0]:6.2f}-{ratios[-1]:<6.2f} {load:5.2f}")
    print("x import: median over the pairs of (generate / import sympy); spread: min-max; "
          "load: 1-minute load average after the pairs")


if __name__ == "__main__":
    main()
