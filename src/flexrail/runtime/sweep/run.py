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
``fixed-controller.json`` (the fixed controller, designed once), ``parts/<k>/points-
<first>-<last>.csv`` (one per finished chunk, written once and atomically: a killed sweep
loses no finished chunk; folder k holds points from 1000 k), then ``results.csv`` (every
verified part, in point order), ``results.parquet`` (with pyarrow), ``summary.txt`` and
``figures/*.png``.

The end of a sweep streams: no row is held by the run (which keeps one bit per point:
done or not), ``results.csv`` is written as :func:`flexrail.runtime.sweep.parts.
merged_rows` reads the verified parts in point order, and the same pass accumulates the
summary (:mod:`flexrail.runtime.sweep.results`) and the rows the figures are drawn from
(:class:`flexrail.runtime.sweep.figures.FigureSample`); Parquet, with pyarrow, is a
second pass, a row group at a time.  Memory: a few parts, the figures' sample, and 8
bytes per stable point for the summary's median margin.

A part starts with one line that binds its rows to the sweep: ``# flexrail-sweep-part/1
spec <spec hash> fixed <hash of the fixed controller's numbers> points <first>-<last> rows
<n> sha256 <digest>``, the digest over that line and the rows, written in the same atomic
write as the rows.  ``--resume`` verifies every part and ``fixed-controller.json`` (its
design hash over its numbers) before it uses any: a damaged, truncated, empty, foreign,
renumbered or non-UTF-8 part is named in one line and recomputed (its file replaced), or,
with ``strict``, the sweep is refused and nothing is written.  A damaged fixed controller
is designed again; the parts computed with other numbers than the new design's fail their
binding and are recomputed with it.
"""

from __future__ import annotations

import json
import math
import os
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from flexrail.errors import FlexrailError, ParameterError
from flexrail.params import SweepSpec, sweep_point_parameters
from flexrail.runtime.sweep.engines import DASK_HINT, WorkerDied, dask_engine, pool_engine
from flexrail.runtime.sweep.parts import (FIXED_FILE, PART_FORMAT, Unverified, controller_hash,
                                          fixed_document, format_value, merged_rows,
                                          parse_rows, part_name, render_part, render_table,
                                          verified_parts, verify_fixed)
from flexrail.runtime.sweep.point import (PointSet, SweepContext, columns, describe,
                                          evaluate_point, make_context)
from flexrail.runtime.sweep.results import finish, summary

__all__ = ["SweepPlan", "plan", "run_chunk", "run_sweep", "format_value", "parse_rows",
           "render_table", "summary", "SweepOutcome", "DASK_HINT", "estimate", "PART_FORMAT"]

FORMAT = "flexrail-sweep/1"
# threads per worker for the numerical libraries (set before a worker imports numpy):
# one, so that no result depends on how a BLAS call was split
_SINGLE_THREAD = {k: "1" for k in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS",
                                   "MKL_NUM_THREADS", "VECLIB_MAXIMUM_THREADS")}
# a chunk should take about this long, so that the per-task overhead of the engine (~1 ms
# for the pool, ~10 ms for Dask) stays far below 10 % of the compute
TARGET_CHUNK_SECONDS = 1.0
# a sweep of at most this many points has every point validated before any work (about
# 0.2 ms each); a bigger one has each chunk's points validated by its worker first
UPFRONT_POINTS = 5000
IN_FLIGHT_PER_WORKER = 3      # chunks submitted ahead of the workers: bounded memory


@dataclass(frozen=True, eq=False)
class SweepPlan:
    """Every point, the columns and the context, checked before any work."""

    spec: SweepSpec
    points: PointSet
    columns: list[str]
    context: SweepContext
    model_hash: str

    @property
    def text_columns(self) -> frozenset[str]:
        """The columns whose values are names, not numbers: axes such as ``spectrum``."""
        return frozenset(n for n, values in self.spec.axes
                         if any(isinstance(v, str) for v in values))

    @property
    def header(self) -> dict[str, Any]:
        return {"format": FORMAT, "spec_hash": self.spec.hash, "spec": self.spec.document,
                "spec_file": self.spec.source, "model_content_hash": self.model_hash,
                "n_points": len(self.points), "columns": self.columns,
                "meaning": describe(self.context)}


def plan(spec: SweepSpec, model_dir: str | None = None) -> SweepPlan:
    """Plan the sweep: the points (made on demand, :class:`PointSet`), each one's parameter
    set validated here when there are at most :data:`UPFRONT_POINTS` (a bad value stops
    the sweep before any work, naming the point; a bigger sweep validates each chunk in its
    worker, :func:`run_chunk`), then the fixed controller is made."""
    from flexrail.runtime.sweep.point import _model
    points = PointSet(spec)
    if len(points) <= UPFRONT_POINTS:
        for i, p in enumerate(points):
            try:
                sweep_point_parameters(spec, p)
            except ParameterError as exc:
                raise ParameterError(f"{exc.name} (sweep point {i}: {_fmt_point(p)})",
                                     exc.value, exc.allowed) from None
    model = _model(model_dir)
    ctx = make_context(spec, model_dir)
    perf = tuple(model.document["outputs"]["C2"])
    acts = tuple(model.document["inputs"]["B3"])
    return SweepPlan(spec, points, columns(spec, perf, acts), ctx, model.content_hash)


def _fmt_point(p: Mapping[str, Any]) -> str:
    return ", ".join(f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}" for k, v in p.items())


def run_chunk(ctx: SweepContext, items: Sequence[tuple[int, Mapping[str, Any]]]
              ) -> list[dict[str, Any]]:
    """Evaluate a chunk of (index, point) in a worker; rows in the chunk's order.  Every
    point of the chunk is validated first; an invalid one is a FlexrailError (a plain
    message: it crosses the process boundary) naming its index and parameters."""
    for i, p in items:
        try:
            sweep_point_parameters(ctx.spec, p)
        except ParameterError as exc:
            raise FlexrailError(f"sweep point {i} ({_fmt_point(p)}): {exc}") from None
    return [evaluate_point(ctx, i, p) for i, p in items]


def _seconds_per_point(spec: SweepSpec) -> float:
    """A measured mean cost per point on one core of this machine, idle, for the chunk
    size and the plan's estimate: passive 0.013 s; with the paper's LQG as the base's
    route a fixed controller 0.045 s and a redesign 0.15 s; with the LQG/LTR (the built-in
    default: two 54-state loops, judged behind the actuators, their margins) 0.17 s and
    0.26 s (the robustness spec: 1800 points in 396 s on 2 idle cores)."""
    ltr = True
    try:
        ltr = sweep_point_parameters(spec, {}).lqg.ltr_q > 0.0
    except (FlexrailError, OSError):       # the base is refused later, with its own line
        pass
    fixed, redesign = (0.17, 0.26) if ltr else (0.045, 0.15)
    return 0.013 + fixed * (spec.fixed is not None) + redesign * spec.redesigned


def _chunk_size(n_todo: int, workers: int, seconds_per_point: float) -> int:
    """Chunks of about TARGET_CHUNK_SECONDS each, at least 4 per worker when the sweep
    is long enough (load balance at the end), at most 256 points."""
    size = max(1, int(TARGET_CHUNK_SECONDS / max(seconds_per_point, 1e-4)))
    return min(size, 256, max(1, math.ceil(n_todo / (4 * workers))))


def _chunks(todo: Sequence[int], workers: int, seconds_per_point: float) -> list:
    if not len(todo):
        return []
    size = _chunk_size(len(todo), workers, seconds_per_point)
    return [todo[i:i + size] for i in range(0, len(todo), size)]


def estimate(spec: SweepSpec, workers: int) -> tuple[int, float]:
    """(chunks, seconds) of a fresh sweep on ``workers`` workers: the plan, from the counts
    alone (no point is made)."""
    n, per = spec.n_points, _seconds_per_point(spec)
    return math.ceil(n / _chunk_size(n, workers, per)), n * per / max(workers, 1)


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
    summary: str              # the text of summary.txt (without its last newline)
    computed: int
    skipped: int
    seconds: float
    engine: str
    files: list[str]


def _cpu_count() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


def _with_fixed_of(out: Path, p: SweepPlan, resume: bool) -> tuple[SweepPlan, str | None]:
    """On --resume, the fixed controller the interrupted sweep used (its bits, from
    ``fixed-controller.json``, verified), not one designed again in this process: a design
    is reproducible to ~1e-13, a table only to its last bit.  Returns the plan and, if the
    file fails verification, why (the plan then keeps the controller designed now)."""
    path = out / FIXED_FILE
    if not (resume and p.spec.fixed == "default" and (path.exists() or path.is_symlink())):
        return p, None
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise FlexrailError(f"{path}: cannot be read ({exc.strerror})") from None
    try:
        fixed = verify_fixed(data, str(path), p.context.fixed.sensors,
                             p.context.fixed.actuators)
    except Unverified as exc:
        return p, str(exc)
    from dataclasses import replace
    return replace(p, context=replace(p.context, fixed=fixed)), None


def _problems_line(out: Path, fixed_problem: str | None, bad, strict: bool) -> str:
    """One line naming what failed verification, and what happens to it."""
    named = []
    if fixed_problem:
        named.append(f"{FIXED_FILE} ({fixed_problem})")
    named += [f"{b.path.relative_to(out)} ({b.reason})" for b in bad]
    shown = ", ".join(named[:4]) + (f" and {len(named) - 4} more" if len(named) > 4 else "")
    what = ("refused (--strict-resume): nothing was used or written; run without "
            "--strict-resume to recompute them, or choose another --out") if strict else (
        "not used: " + ("the fixed controller is designed again and every point computed "
                        "with another one is recomputed; " if fixed_problem else "")
        + "their points are recomputed and the parts replaced")
    return f"--resume in {out}: {len(named)} file(s) failed verification: {shown}; {what}"


def _forced_chunks(bad, have, n_points: int) -> list[tuple[tuple[int, int], list[int]]]:
    """Chunks that replace the failed parts: each one's range, under its own name, and
    its points that no verified part holds (``have``: one bool per point)."""
    import numpy as np
    out = []
    for b in bad:
        if b.span is None or b.span[0] >= n_points:
            continue
        first, last = b.span[0], min(b.span[1], n_points - 1)
        if first > last:
            continue
        missing = first + np.flatnonzero(~have[first:last + 1])
        out.append((b.span, [int(i) for i in missing]))
    return out


def run_sweep(p: SweepPlan, out: str | Path, *, jobs: int | None = None,
              dask: str | None = None, resume: bool = False, progress: bool = True,
              write_figures: bool = True, strict_resume: bool = False,
              log: Callable[[str], None] = lambda s: None,
              warn: Callable[[str], None] | None = None) -> SweepOutcome:
    """Run the planned sweep into ``out``: its parts, then ``results.csv`` and the rest
    streamed from the verified parts (:func:`flexrail.runtime.sweep.results.finish`)."""
    from flexrail.emit.writer import write   # the one disk writer (DESIGN.md "Writing files")
    warn = warn or log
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
        if not isinstance(old, dict) or old.get("spec_hash") != p.spec.hash or \
                old.get("model_content_hash") != p.model_hash:
            raise FlexrailError(f"{out} holds the sweep of another spec or model (hash "
                                f"{old.get('spec_hash') if isinstance(old, dict) else None}, "
                                f"this one {p.spec.hash}); use another --out")
    if dask is not None:
        try:
            import distributed  # noqa: F401
        except ImportError:
            raise FlexrailError(DASK_HINT) from None
    p, fixed_problem = _with_fixed_of(out, p, resume)
    n = len(p.points)
    fixed_hash = (f"family-{p.context.family_hash}" if p.context.family is not None
                  else controller_hash(p.context.fixed))
    import numpy as np
    have, bad = (verified_parts(out, p.columns, p.spec.hash, fixed_hash, n, p.text_columns)
                 if resume else (np.zeros(n, dtype=bool), []))
    if fixed_problem or bad:
        line = _problems_line(out, fixed_problem, bad, strict_resume)
        if strict_resume:
            raise FlexrailError(line)
        warn(line)
    files = {"sweep.json": header_text}
    if p.context.fixed is not None and p.spec.fixed == "default" and (
            not resume or fixed_problem or not (out / FIXED_FILE).exists()):
        files[FIXED_FILE] = fixed_document(p.context.fixed)
    write(files, out)
    forced = _forced_chunks(bad, have, n)
    for span, c in forced:     # a failed part whose points are all verified elsewhere
        if not c:
            rows = list(merged_rows(out, p.columns, p.spec.hash, fixed_hash, n, span[0],
                                    min(span[1], n - 1), p.text_columns))
            if rows:
                folder, name = part_name(*span)
                write({name: render_part(p.columns, rows, p.spec.hash, fixed_hash, *span)},
                      out / folder)
    t0 = time.perf_counter()
    computed = 0
    n_done = int(np.count_nonzero(have))
    n_todo = n - n_done
    engine_name = "none (every point was done)"
    if n_todo:
        pending = have.copy()
        pending[[i for _, c in forced for i in c]] = True
        todo = np.flatnonzero(~pending)
        del pending
        for k, v in _SINGLE_THREAD.items():
            os.environ.setdefault(k, v)
        engine = dask_engine(dask, jobs) if dask is not None else pool_engine(jobs)
        engine_name = engine.name
        chunks = [(span, c) for span, c in forced if c] + [
            (None, c) for c in _chunks(todo, engine.workers, _seconds_per_point(p.spec))]
        log(f"{engine.name}; {n_todo} points in {len(chunks)} chunks")
        bar = _Progress(n, n_done, progress)
        finished = 0

        def keep(span, rows):
            nonlocal computed, finished
            first, last = span if span is not None else (rows[0]["point"], rows[-1]["point"])
            folder, name = part_name(first, last)
            write({name: render_part(p.columns, rows, p.spec.hash, fixed_hash, first, last)},
                  out / folder)
            computed += len(rows)
            finished += 1
            bar.update(len(rows))
        abort = True
        try:
            _run_chunks(engine, p, chunks, keep, out, lambda: finished)
            abort = False
        finally:
            bar.close()
            engine.close(abort)
    seconds = time.perf_counter() - t0
    text, written = finish(p, out, fixed_hash, write_figures, write)
    return SweepOutcome(text, computed, n - computed, seconds, engine_name,
                        [str(f) for f in written])


def _run_chunks(engine, p: SweepPlan, chunks, keep, out: Path, finished) -> None:
    """Submit the chunks a few per worker ahead (memory stays bounded however many there
    are), keep each as it finishes; a dead worker is one line naming its chunk."""
    window = max(2, IN_FLIGHT_PER_WORKER * engine.workers)
    pending: dict[Any, tuple] = {}
    it = iter(chunks)

    def fill():
        while len(pending) < window:
            nxt = next(it, None)
            if nxt is None:
                return
            span, c = nxt
            items = [(int(i), p.points[int(i)]) for i in c]
            pending[engine.submit(run_chunk, (p.context, items))] = (span, c)
    fill()
    while pending:
        for fut in engine.wait_any(pending):
            span, c = pending.pop(fut)
            try:
                rows = engine.result(fut)
            except WorkerDied as exc:
                for other in [f for f in pending if f.done()]:   # finished: keep them
                    try:
                        keep(*pending[other][:1], engine.result(other))
                    except FlexrailError:
                        pass
                raise WorkerDied(f"{exc} while computing the chunk of points {int(c[0])}-"
                                 f"{int(c[-1])} (killed, or out of memory); the "
                                 f"{finished()} finished chunks are kept in {out}/parts: "
                                 f"finish with --resume") from None
            keep(span, rows)
        fill()
