"""Throughput of `flexrail sweep`: points/s by engine and worker count, efficiency
against ideal scaling, and the projected wall time of a 1e5-point Monte Carlo on 64 cores.

Peer: the same points evaluated one after another in this process (no engine).  Each
engine is started and warmed up (every worker has imported flexrail and loaded the
model) before the clock starts, so the figures are the steady-state rate a long sweep
sees; the start-up cost is printed apart.

    python benchmarks/sweep.py [--points N]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

for _k in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_k, "1")   # as the workers run (before numpy is imported)

from flexrail.params import load_sweep_spec  # noqa: E402
from flexrail.runtime import sweep_run  # noqa: E402

SPEC = """
base = "e6_shinkansen"
[random]
n = {n}
seed = 5
method = "lhs"
speed_kmh = {{uniform = [200.0, 360.0]}}
Ks = {{uniform = [284720.0, 427080.0]}}
payload = {{uniform = [0.0, 1.0]}}
[compute]
passive = true
fixed = {fixed}
"""


def _plan(n: int, fixed: bool):
    d = Path(tempfile.mkdtemp())
    (d / "s.toml").write_text(SPEC.format(n=n, fixed='"default"' if fixed else "false"))
    return sweep_run.plan(load_sweep_spec(d / "s.toml"))


def _serial(p) -> float:
    items = list(enumerate(p.points))
    sweep_run.run_chunk(p.context, items[:2])          # warm the caches
    t = time.perf_counter()
    sweep_run.run_chunk(p.context, items)
    return len(items) / (time.perf_counter() - t)


def _engine(p, kind: str, workers: int) -> tuple[float, float]:
    t0 = time.perf_counter()
    if kind == "pool":
        submit, completed, close, _ = sweep_run._engine_pool(workers)
    else:
        submit, completed, close, _ = sweep_run._engine_dask("local", workers)
    try:
        warm = [submit(p.context, [(0, p.points[0])]) for _ in range(2 * workers)]
        for f in completed(warm):
            f.result()
        startup = time.perf_counter() - t0
        todo = list(range(len(p.points)))
        chunks = sweep_run._chunks(todo, workers, sweep_run._seconds_per_point(p.spec))
        t = time.perf_counter()
        futs = [submit(p.context, [(i, p.points[i]) for i in c]) for c in chunks]
        n = sum(len(f.result()) for f in completed(futs))
        return n / (time.perf_counter() - t), startup
    finally:
        close()


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--points", type=int, default=240)
    ap.add_argument("--repeat", type=int, default=2, help="best of N runs of each")
    args = ap.parse_args()
    print(f"cores: {len(os.sched_getaffinity(0))}; load average before "
          f"{os.getloadavg()[0]:.1f} (other work on the machine takes cores from the "
          f"workers); {args.points} points per measurement (random speed, Ks, payload); "
          f"exact-delay plant, continuous controller; best of {args.repeat}")
    results = {}
    for fixed in (False, True):
        label = "fixed controller (+ passive)" if fixed else "passive"
        p = _plan(args.points, fixed)
        serial = max(_serial(p) for _ in range(args.repeat))
        print(f"\n{label}: serial in-process {serial:7.2f} points/s  (peer)")
        rows = {}
        for kind, w in (("pool", 1), ("pool", 2), ("dask", 2)):
            try:
                rate, startup = max(_engine(p, kind, w) for _ in range(args.repeat))
            except Exception as exc:  # noqa: BLE001 - e.g. no Dask installed
                print(f"  {kind} x{w}: not measured ({exc})")
                continue
            rows[(kind, w)] = rate
            print(f"  {kind:<4} x{w}: {rate:7.2f} points/s = {rate / serial:5.2f} x serial; "
                  f"efficiency vs ideal ({w} x serial) {100 * rate / (w * serial):5.1f} %; "
                  f"start-up {startup:4.1f} s")
        results[label] = (serial, rows)
    serial, rows = results["fixed controller (+ passive)"]
    if ("dask", 2) in rows:
        per_worker = rows[("dask", 2)] / 2
        eff = rows[("dask", 2)] / (2 * serial)
        t = 1e5 / (64 * per_worker)
        print(f"\nprojection: 1e5 fixed-controller points on a 64-core Dask cluster at the "
              f"measured {per_worker:.2f} points/s per worker (efficiency {100 * eff:.0f} % "
              f"of ideal kept): {t:.0f} s = {t / 60:.1f} min (+ start-up); load average "
              f"after {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
