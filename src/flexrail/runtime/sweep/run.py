"""Running a sweep: chunks, engines (a local process pool or Dask), the results table,
resuming, and the summary.

The results do not depend on the engine, the worker count or the order in which chunks
finish: each point is evaluated alone (:func:`flexrail.runtime.sweep.point.evaluate_point`)
by a worker with one BLAS thread, from the same inputs (the fixed controller is made
once by the caller and shipped to the workers), and the table is assembled in point
order.  Floats are written with ``repr`` (shortest round trip), so equal tables are
byte-identical.

Files, all through :func:`flexrail.emit.write` (the one disk writer), under DIR:
``sweep.json`` (the spec, its hash, what the columns mean),
``parts/<k>/points-<first>-<last>.csv`` (one per finished chunk, written once and
atomically: a killed sweep loses no finished chunk; folder k holds points from 1000 k),
then ``results.csv`` (every part, in point order), ``results.parquet`` (with pyarrow),
``summary.txt`` and ``figures/*.png``.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import sys
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from flexrail.errors import FlexrailError, ParameterError
from flexrail.params import SweepSpec, sweep_point_parameters
from flexrail.runtime.sweep.point import (TARGETS, SweepContext, columns, describe, evaluate_point,
                                          make_context, plan_points)

__all__ = ["SweepPlan", "plan", "run_chunk", "run_sweep", "format_value", "parse_rows",
           "render_table", "summary", "SweepOutcome", "DASK_HINT"]

FORMAT = "flexrail-sweep/1"
DASK_HINT = ('the Dask engine needs the sweep extra: pip install "flexrail[sweep]" (in a '
             'checkout: pip install ".[sweep]")')
# threads per worker for the numerical libraries (set before a worker imports numpy):
# one, so that no result depends on how a BLAS call was split
_SINGLE_THREAD = {k: "1" for k in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS",
                                   "MKL_NUM_THREADS", "VECLIB_MAXIMUM_THREADS")}
# a chunk should take about this long, so that the per-task overhead of the engine (~1 ms
# for the pool, ~10 ms for Dask) stays far below 10 % of the compute
TARGET_CHUNK_SECONDS = 1.0


@dataclass(frozen=True, eq=False)
class SweepPlan:
    """Every point, the columns and the context, checked before any work."""

    spec: SweepSpec
    points: list[dict[str, Any]]
    columns: list[str]
    context: SweepContext
    model_hash: str

    @property
    def header(self) -> dict[str, Any]:
        return {"format": FORMAT, "spec_hash": self.spec.hash, "spec": self.spec.document,
                "spec_file": self.spec.source, "model_content_hash": self.model_hash,
                "n_points": len(self.points), "columns": self.columns,
                "meaning": describe(self.context)}


def plan(spec: SweepSpec, model_dir: str | None = None) -> SweepPlan:
    """Plan the sweep: every point's parameter set is validated here (a bad value stops
    the sweep before any work, naming the point), then the fixed controller is made."""
    from flexrail.runtime.sweep.point import _model
    points = plan_points(spec)
    for i, p in enumerate(points):
        try:
            sweep_point_parameters(spec, p)
        except ParameterError as exc:
            raise ParameterError(f"{exc.name} (sweep point {i}: {_fmt_point(p)})", exc.value,
                                 exc.allowed) from None
    model = _model(model_dir)
    ctx = make_context(spec, model_dir)
    perf = tuple(model.document["outputs"]["C2"])
    acts = tuple(model.document["inputs"]["B3"])
    return SweepPlan(spec, points, columns(spec, perf, acts), ctx, model.content_hash)


def _fmt_point(p: Mapping[str, Any]) -> str:
    return ", ".join(f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}" for k, v in p.items())


def run_chunk(ctx: SweepContext, items: Sequence[tuple[int, Mapping[str, Any]]]
              ) -> list[dict[str, Any]]:
    """Evaluate a chunk of (index, point) in a worker; rows in the chunk's order."""
    return [evaluate_point(ctx, i, p) for i, p in items]


def format_value(v: Any) -> str:
    if isinstance(v, bool):
        return str(int(v))
    if isinstance(v, float):
        return repr(v)
    return str(v)


def render_table(cols: Sequence[str], rows: Iterable[Mapping[str, Any]]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(cols)
    for r in rows:
        w.writerow([format_value(r.get(c, math.nan)) for c in cols])
    return buf.getvalue()


def parse_rows(text: str, cols: Sequence[str], source: str) -> list[dict[str, Any]]:
    """Rows of a part file (our own format); a part with other columns is refused."""
    reader = csv.reader(io.StringIO(text))
    head = next(reader, None)
    if head != list(cols):
        raise FlexrailError(f"{source}: its columns are not this sweep's; use another --out")
    out = []
    for rec in reader:
        row: dict[str, Any] = {}
        for c, s in zip(cols, rec):
            # the inverse of format_value: repr of a float always has '.', 'e', 'inf'
            # or 'nan', an int (point, meets_targets) never
            try:
                row[c] = int(s)
            except ValueError:
                try:
                    row[c] = float(s)
                except ValueError:
                    row[c] = s
        out.append(row)
    return out


def _part_name(first: int, last: int) -> tuple[str, str]:
    """(folder, file) of a chunk's part: folders of 1000 points, so that a writer that
    stages a whole folder (emit.write) copies a few dozen files, not every part."""
    return f"parts/{first // 1000:05d}", f"points-{first:08d}-{last:08d}.csv"


def _read_done(out: Path, cols: Sequence[str]) -> dict[int, dict[str, Any]]:
    done: dict[int, dict[str, Any]] = {}
    parts = out / "parts"
    if not parts.is_dir():
        return done
    for f in sorted(parts.glob("*/points-*.csv")):
        try:
            text = f.read_text(encoding="utf-8")
        except OSError as exc:
            raise FlexrailError(f"{f}: cannot be read ({exc.strerror})") from None
        for row in parse_rows(text, cols, str(f)):
            done[row["point"]] = row
    return done


def _seconds_per_point(spec: SweepSpec) -> float:
    """A measured mean cost per point on one core (benchmarks/sweep.py), for the chunk
    size: passive ~0.01 s, a fixed controller ~0.045 s, a redesign ~0.15 s."""
    return 0.01 + 0.045 * (spec.fixed is not None) + 0.15 * spec.redesigned


def _chunks(todo: list[int], workers: int, seconds_per_point: float) -> list[list[int]]:
    """Chunks of about TARGET_CHUNK_SECONDS each, at least 4 per worker when the sweep
    is long enough (load balance at the end), at most 256 points."""
    if not todo:
        return []
    size = max(1, int(TARGET_CHUNK_SECONDS / max(seconds_per_point, 1e-4)))
    size = min(size, 256, max(1, math.ceil(len(todo) / (4 * workers))))
    return [todo[i:i + size] for i in range(0, len(todo), size)]


class _Progress:
    """tqdm on stderr (points/s, time left from the mean rate of this run); a plain line
    every few seconds without tqdm."""

    def __init__(self, total: int, initial: int, enabled: bool = True) -> None:
        self.total, self.n, self.start = total, initial, time.perf_counter()
        self.initial, self.enabled, self.bar, self.last = initial, enabled, None, 0.0
        if enabled:
            try:
                from tqdm import tqdm
                # smoothing=0: the rate and time left are this run's mean, not the last chunk
                self.bar = tqdm(total=total, initial=initial, unit="pt", smoothing=0,
                                file=sys.stderr, desc="sweep", dynamic_ncols=True)
            except ImportError:
                pass

    def update(self, k: int) -> None:
        self.n += k
        if self.bar is not None:
            self.bar.update(k)
        elif self.enabled:
            now = time.perf_counter()
            if now - self.last > 5.0 or self.n == self.total:
                rate = (self.n - self.initial) / max(now - self.start, 1e-9)
                left = (self.total - self.n) / rate if rate > 0 else math.inf
                print(f"sweep: {self.n}/{self.total} points, {rate:.1f} points/s, "
                      f"{left:.0f} s left", file=sys.stderr, flush=True)
                self.last = now

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


@dataclass(frozen=True)
class SweepOutcome:
    rows: list[dict[str, Any]]
    computed: int
    skipped: int
    seconds: float
    engine: str
    files: list[str]


def _engine_pool(jobs: int):
    import concurrent.futures
    import multiprocessing
    # spawn: a fresh interpreter that reads the one-thread settings when numpy loads
    ex = concurrent.futures.ProcessPoolExecutor(jobs, mp_context=multiprocessing.get_context(
        "spawn"))

    def submit(ctx, items):
        return ex.submit(run_chunk, ctx, items)

    def completed(futures):
        return concurrent.futures.as_completed(futures)

    def close():
        # after an error or Ctrl-C the chunks not started are dropped, not run
        ex.shutdown(wait=True, cancel_futures=True)

    return submit, completed, close, f"local process pool, {jobs} workers", jobs


def _engine_dask(address: str, jobs: int):
    try:
        from distributed import Client, LocalCluster, as_completed
    except ImportError:
        raise FlexrailError(DASK_HINT) from None
    if address == "local":
        cluster = LocalCluster(n_workers=jobs, threads_per_worker=1, processes=True,
                               dashboard_address=None)
        client = Client(cluster)
        name = f"Dask LocalCluster, {jobs} workers"
    else:
        try:
            client = Client(address, timeout="20s")
        except (OSError, TimeoutError, ValueError) as exc:
            raise FlexrailError(f"--dask {address}: cannot connect ({exc})") from None
        cluster = None
        name = f"Dask cluster at {address}"

    def submit(ctx, items):
        return client.submit(run_chunk, ctx, items, pure=False)

    def completed(futures):
        return as_completed(futures)

    def close():
        client.close()
        if cluster is not None:
            cluster.close()

    try:
        workers = max(1, sum(client.nthreads().values()))
    except Exception:  # noqa: BLE001 - a scheduler that cannot say: assume one per core here
        workers = jobs
    return submit, completed, close, name, workers


def _cpu_count() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


FIXED_FILE = "fixed-controller.json"     # the sweep's fixed controller, as designed once


def _fixed_document(ctrl) -> str:
    from flexrail.runtime.control.controller_file import controller_document
    doc = controller_document(ctrl, None, {"model": ctrl.name, "role": "the sweep's fixed "
                                           "controller, designed once at the base point"})
    return json.dumps(doc, indent=1, sort_keys=True, allow_nan=False) + "\n"


def _with_fixed_of(out: Path, p: SweepPlan, resume: bool) -> SweepPlan:
    """On --resume, the fixed controller the interrupted sweep used (its bits, from
    ``fixed-controller.json``), not one designed again in this process: a design is
    reproducible to ~1e-13, a table only to its last bit."""
    path = out / FIXED_FILE
    if not (resume and p.spec.fixed == "default" and path.exists()):
        return p
    from dataclasses import replace

    from flexrail.runtime.sweep.point import load_controller_json
    fixed = load_controller_json(path)
    if (fixed.sensors, fixed.actuators) != (p.context.fixed.sensors, p.context.fixed.actuators):
        raise FlexrailError(f"{path}: its sensors or actuators are not this sweep's; use "
                            f"another --out")
    return replace(p, context=replace(p.context, fixed=fixed))


def run_sweep(p: SweepPlan, out: str | Path, *, jobs: int | None = None,
              dask: str | None = None, resume: bool = False, progress: bool = True,
              write_figures: bool = True,
              log: Callable[[str], None] = lambda s: None) -> SweepOutcome:
    """Run the planned sweep into ``out`` and return every row in point order."""
    from flexrail.emit.writer import write   # the one disk writer (DESIGN.md "Writing files")
    out = Path(out)
    jobs = jobs or _cpu_count()
    if jobs < 1:
        raise ParameterError("--jobs", jobs, "must be an integer >= 1")
    header_text = json.dumps(p.header, indent=1, sort_keys=True, allow_nan=False) + "\n"
    meta = out / "sweep.json"
    if meta.exists():
        try:
            old = json.loads(meta.read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            raise FlexrailError(f"{meta}: not a readable sweep file ({exc})") from None
        if not resume:
            raise FlexrailError(f"{out} already holds a sweep; pass --resume to finish it or "
                                f"choose another --out")
        if old.get("spec_hash") != p.spec.hash or old.get("model_content_hash") != p.model_hash:
            raise FlexrailError(f"{out} holds the sweep of another spec or model (hash "
                                f"{old.get('spec_hash')}, this one {p.spec.hash}); use "
                                f"another --out")
    if dask is not None:
        try:
            import distributed  # noqa: F401
        except ImportError:
            raise FlexrailError(DASK_HINT) from None
    p = _with_fixed_of(out, p, resume)
    files = {"sweep.json": header_text}
    if p.context.fixed is not None and p.spec.fixed == "default":
        files[FIXED_FILE] = _fixed_document(p.context.fixed)
    write(files, out)
    done = _read_done(out, p.columns) if resume else {}
    todo = [i for i in range(len(p.points)) if i not in done]
    t0 = time.perf_counter()
    computed = 0
    if todo:
        for k, v in _SINGLE_THREAD.items():
            os.environ.setdefault(k, v)
        per_point = _seconds_per_point(p.spec)
        submit, completed, close, engine, workers = (
            _engine_dask(dask, jobs) if dask is not None else _engine_pool(jobs))
        bar = _Progress(len(p.points), len(done), progress)
        chunks = _chunks(todo, workers, per_point)
        log(f"{engine}; {len(todo)} points in {len(chunks)} chunks")
        try:
            futures = {submit(p.context, [(i, p.points[i]) for i in c]): c for c in chunks}
            for fut in completed(list(futures)):
                rows = fut.result()
                c = futures[fut]
                folder, name = _part_name(c[0], c[-1])
                write({name: render_table(p.columns, rows)}, out / folder)
                for r in rows:
                    done[r["point"]] = r
                computed += len(rows)
                bar.update(len(rows))
        finally:
            bar.close()
            close()
    else:
        engine = "none (every point was done)"
    seconds = time.perf_counter() - t0
    rows = [done[i] for i in range(len(p.points))]
    files = {"results.csv": render_table(p.columns, rows),
             "summary.txt": summary(p, rows) + "\n"}
    parquet = _parquet(p.columns, rows)
    if parquet is not None:
        files["results.parquet"] = parquet
    if write_figures:
        from flexrail.runtime.sweep.figures import render_sweep_figures
        files.update({f"figures/{k}": v for k, v in render_sweep_figures(p, rows).items()})
    written = write(files, out)
    return SweepOutcome(rows, computed, len(p.points) - computed, seconds, engine,
                        [str(f) for f in written])


def _parquet(cols: Sequence[str], rows: Sequence[Mapping[str, Any]]) -> bytes | None:
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        return None
    table = pa.table({c: [r.get(c) for r in rows] for c in cols})
    sink = pa.BufferOutputStream()
    pq.write_table(table, sink)
    return sink.getvalue().to_pybytes()


def _where(r: Mapping[str, Any], names: Sequence[str]) -> str:
    return ", ".join(f"{n}={r[n]:.6g}" if isinstance(r[n], float) else f"{n}={r[n]}"
                     for n in names)


def summary(p: SweepPlan, rows: Sequence[Mapping[str, Any]]) -> str:
    """Counts, and the worst point for each target of each controller."""
    lines = [f"sweep {p.spec.hash}: {len(rows)} points on the exact-delay plant "
             f"(continuous controllers; fixed = {p.context.fixed_label})"]
    names = p.spec.names
    for case in ("fixed", "redesigned"):
        key = f"{case}.meets_targets"
        if not rows or key not in rows[0]:
            continue
        holds = sum(1 for r in rows if r[key] == 1)
        unstable = [r for r in rows if not r[f"{case}.spectral_abscissa"] < 0]
        lines.append(f"{case}: meets every target at {holds} of {len(rows)} points "
                     f"({100.0 * holds / len(rows):.1f} %); unstable at {len(unstable)}")
        if unstable:
            r = max(unstable, key=lambda e: (e[f"{case}.spectral_abscissa"], -e["point"]))
            lines.append(f"  {'stability':<24} worst: spectral abscissa "
                         f"{r[f'{case}.spectral_abscissa']:+.3g} 1/s at point {r['point']} "
                         f"({_where(r, names)})")
        stable = [r for r in rows if r[f"{case}.spectral_abscissa"] < 0]
        for t in TARGETS:
            vals = [(r[f"{case}.target.{t}"], r) for r in stable
                    if math.isfinite(r[f"{case}.target.{t}"])]
            met = sum(1 for x, _ in vals if x > 0)
            if not vals:
                lines.append(f"  {t:<24} met at      0; no stable point")
                continue
            worst, r = min(vals, key=lambda e: (e[0], e[1]["point"]))
            lines.append(f"  {t:<24} met at {met:>6}; worst stable {worst:+.3f} at point "
                         f"{r['point']} ({_where(r, names)})")
        margins = [min(r[k] for k in r if k.startswith(f"{case}.disk_margin.")) for r in stable]
        if margins:
            lines.append(f"  {'disk margin':<24} smallest {min(margins):.3g}, median "
                         f"{sorted(margins)[len(margins) // 2]:.3g} (stable points)")
    return "\n".join(lines)
