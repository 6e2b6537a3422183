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
from flexrail.runtime.sweep import run as sweep_run  # noqa: E402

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
        submit, completed, close, _, _ = sweep_run._engine_pool(workers)
    else:
        submit, completed, close, _, _ = sweep_run._engine_dask("local", workers)
    try:
        warm = [submit(p.context, [(0, p.points[0])]) for _ in range(2 * workers)]
        for f in completed(warm):
            f.result()
        startup = time.perf_counter() - t0
        # the engine's cost of one task: an empty chunk there and back (context included)
        t = time.perf_counter()
        for _ in range(20):
            submit(p.context, []).result()
        latency = (time.perf_counter() - t) / 20
        todo = list(range(len(p.points)))
        chunks = sweep_run._chunks(todo, workers, sweep_run._seconds_per_point(p.spec))
        t = time.perf_counter()
        futs = [submit(p.context, [(i, p.points[i]) for i in c]) for c in chunks]
        n = sum(len(f.result()) for f in completed(futs))
        wall = time.perf_counter() - t
        chunk_seconds = wall * workers / len(chunks)
        return n / wall, startup, latency, chunk_seconds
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
                rate, startup, latency, chunk = max(_engine(p, kind, w)
                                                    for _ in range(args.repeat))
            except Exception as exc:  # noqa: BLE001 - e.g. no Dask installed
                print(f"  {kind} x{w}: not measured ({exc})")
                continue
            rows[(kind, w)] = rate
            rows[(kind, w, "overhead")] = latency / chunk
            print(f"  {kind:<4} x{w}: {rate:7.2f} points/s = {rate / serial:5.2f} x serial; "
                  f"efficiency vs ideal ({w} x serial) {100 * rate / (w * serial):5.1f} %; "
                  f"start-up {startup:4.1f} s; per task {1e3 * latency:5.1f} ms = "
                  f"{100 * latency / chunk:4.1f} % of a {chunk:.2f} s chunk")
        results[label] = (serial, rows)
    serial, rows = results["fixed controller (+ passive)"]
    if ("dask", 2) in rows:
        # two estimates: the serial rate less Dask's measured per-task overhead (the cost
        # that grows with the cluster), and the rate per worker measured here with 2
        # workers on a shared machine (a lower bound: other work took cores)
        lean = serial / (1.0 + rows[("dask", 2, "overhead")])
        loaded = rows[("dask", 2)] / 2
        for what, per_worker in (("serial rate less the Dask per-task overhead", lean),
                                 ("Dask x2 rate per worker measured here", loaded)):
            t = 1e5 / (64 * per_worker)
            print(f"projection ({what}, {per_worker:.1f} points/s per core): 1e5 "
                  f"fixed-controller points on a 64-core Dask cluster in {t:.0f} s = "
                  f"{t / 60:.1f} min (+ start-up)")
    print(f"load average after: {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
