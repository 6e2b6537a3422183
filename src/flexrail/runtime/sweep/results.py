"""What a finished sweep writes, streamed from its verified parts: ``results.csv``, the
summary, Parquet (with pyarrow) and the figures (:func:`finish`).

``results.csv`` is written as :func:`flexrail.runtime.sweep.parts.merged_rows` reads the
parts in point order; the same pass feeds the summary's counts and the figures' sample
(:class:`flexrail.runtime.sweep.figures.FigureSample`); Parquet is a second pass, a row
group at a time.  No row is held beyond a few parts, a row group and the sample.

:class:`SummaryCounts` takes the rows one at a time, in point order, and keeps the counts,
the worst point of each target (the row's swept names only) and one number per stable
point, the smallest disk margin, for the median (8 bytes a point: 80 MB for 10^7 points
and a controller).  Its text is that of taking the whole list at once: the same counts,
the same worst point (ties and NaN decided as ``min`` and ``max`` decide them over the
rows in point order), the same median element (``sorted(margins)[n // 2]``; numpy's
selection puts a NaN margin last, which ``sorted`` does not promise).
"""

from __future__ import annotations

import math
from array import array
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from flexrail.runtime.sweep.parts import csv_chunks, merged_rows
from flexrail.runtime.sweep.point import TARGETS

__all__ = ["SummaryCounts", "summary", "finish", "PARQUET_ROWS"]

PARQUET_ROWS = 10_000         # rows per Parquet row group (and in memory while writing)


def _where(r: Mapping[str, Any], names: Sequence[str]) -> str:
    return ", ".join(f"{n}={r[n]:.6g}" if isinstance(r[n], float) else f"{n}={r[n]}"
                     for n in names)


class _Case:
    """One controller's counts over the rows seen so far."""

    def __init__(self, case: str, margin_keys: Sequence[str]) -> None:
        self.case, self.margin_keys = case, list(margin_keys)
        self.holds = self.unstable = 0
        self.worst_unstable: tuple[tuple, dict] | None = None
        self.met = {t: 0 for t in TARGETS}
        self.seen = {t: 0 for t in TARGETS}           # stable points with a finite figure
        self.worst: dict[str, tuple[tuple, dict] | None] = {t: None for t in TARGETS}
        self.margins = array("d")


class SummaryCounts:
    """Counts and the worst point for each target of each controller, row by row."""

    def __init__(self, spec_hash: str, fixed_label: str, names: Sequence[str],
                 columns: Sequence[str]) -> None:
        self.spec_hash, self.fixed_label, self.names = spec_hash, fixed_label, list(names)
        self.n = 0
        self.cases = [_Case(c, [k for k in columns if k.startswith(f"{c}.disk_margin.")])
                      for c in ("fixed", "redesigned") if f"{c}.meets_targets" in columns]

    def _keep(self, r: Mapping[str, Any], *keys: str) -> dict[str, Any]:
        return {k: r[k] for k in ("point", *self.names, *keys)}

    def add(self, r: Mapping[str, Any]) -> None:
        self.n += 1
        for c in self.cases:
            case = c.case
            if r[f"{case}.meets_targets"] == 1:
                c.holds += 1
            a = r[f"{case}.spectral_abscissa"]
            if not a < 0:
                c.unstable += 1
                key = (a, -r["point"])                        # max(): replace if greater
                if c.worst_unstable is None or key > c.worst_unstable[0]:
                    c.worst_unstable = (key, self._keep(r, f"{case}.spectral_abscissa"))
                continue
            for t in TARGETS:
                x = r[f"{case}.target.{t}"]
                if not math.isfinite(x):
                    continue
                c.seen[t] += 1
                c.met[t] += x > 0
                key = (x, r["point"])                         # min(): replace if smaller
                if c.worst[t] is None or key < c.worst[t][0]:
                    c.worst[t] = (key, self._keep(r))
            if c.margin_keys:
                c.margins.append(min(r[k] for k in c.margin_keys))

    def text(self) -> str:
        import numpy as np
        n = self.n
        lines = [f"sweep {self.spec_hash}: {n} points on the exact-delay plant "
                 f"(continuous controllers; fixed = {self.fixed_label})"]
        if not n:
            return "\n".join(lines)
        for c in self.cases:
            case = c.case
            lines.append(f"{case}: meets every target at {c.holds} of {n} points "
                         f"({100.0 * c.holds / n:.1f} %); unstable at {c.unstable}")
            if c.worst_unstable is not None:
                r = c.worst_unstable[1]
                lines.append(f"  {'stability':<24} worst: spectral abscissa "
                             f"{r[f'{case}.spectral_abscissa']:+.3g} 1/s at point "
                             f"{r['point']} ({_where(r, self.names)})")
            for t in TARGETS:
                if not c.seen[t]:
                    lines.append(f"  {t:<24} met at      0; no stable point")
                    continue
                (worst, _), r = c.worst[t]
                lines.append(f"  {t:<24} met at {c.met[t]:>6}; worst stable {worst:+.3f} at "
                             f"point {r['point']} ({_where(r, self.names)})")
            if len(c.margins):
                m = np.frombuffer(c.margins, dtype=float)     # a view: no copy
                k = len(m) // 2
                smallest = float(m.min())
                m.partition(k)                                # in place: sorted(m)[k] at k
                median = float(m[k])
                del m
                lines.append(f"  {'disk margin':<24} smallest {smallest:.3g}, median "
                             f"{median:.3g} (stable points)")
        return "\n".join(lines)


def summary(plan, rows: Iterable[Mapping[str, Any]]) -> str:
    """Counts, and the worst point for each target of each controller (``rows`` in point
    order, all of them: a list, or a stream such as
    :func:`flexrail.runtime.sweep.parts.merged_rows`)."""
    counts = SummaryCounts(plan.spec.hash, plan.context.fixed_label, plan.spec.names,
                           plan.columns)
    for r in rows:
        counts.add(r)
    return counts.text()


def finish(p, out: Path, fixed_hash: str, write_figures: bool,
           write: Callable[[Mapping[str, Any], Path], list[Path]]) -> tuple[str, list[Path]]:
    """``results.csv`` streamed from the verified parts in point order, the summary and
    the figures' sample accumulated on the way; then ``summary.txt``, Parquet (a second
    pass) and the figures, each through ``write`` (:func:`flexrail.emit.write`, which the
    caller passes: the one disk writer).  Returns the summary's text and the files."""
    n = len(p.points)
    counts = SummaryCounts(p.spec.hash, p.context.fixed_label, p.spec.names, p.columns)
    sample = None
    if write_figures:
        from flexrail.runtime.sweep.figures import FigureSample, render_sweep_figures
        sample = FigureSample(p)

    def rows():
        for r in merged_rows(out, p.columns, p.spec.hash, fixed_hash, n,
                             text_columns=p.text_columns):
            counts.add(r)
            if sample is not None:
                sample.add(r)
            yield r
    written = write({"results.csv": csv_chunks(p.columns, rows())}, out)
    text = counts.text()
    files: dict[str, Any] = {"summary.txt": text + "\n"}
    parquet = _parquet(p.columns, merged_rows(out, p.columns, p.spec.hash, fixed_hash, n,
                                              text_columns=p.text_columns))
    if parquet is not None:
        files["results.parquet"] = parquet
    if sample is not None:
        files.update({f"figures/{k}": v for k, v in
                      render_sweep_figures(p, sample.rows, of=sample.n).items()})
    return text, written + write(files, out)


class _Chunks:
    """A file-like sink (write, tell, flush) whose bytes are taken as they come."""

    def __init__(self) -> None:
        self.parts: list[bytes] = []
        self.pos, self.closed = 0, False

    def write(self, data) -> int:
        b = bytes(data)
        self.parts.append(b)
        self.pos += len(b)
        return len(b)

    def tell(self) -> int:
        return self.pos

    def flush(self) -> None:
        pass

    def close(self) -> None:
        self.closed = True

    def take(self) -> bytes:
        data, self.parts = b"".join(self.parts), []
        return data


def _parquet(cols: Sequence[str], rows: Iterable[Mapping[str, Any]]):
    """``results.parquet`` as a stream of bytes, a row group of :data:`PARQUET_ROWS`
    rows at a time (None without pyarrow)."""
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        return None

    def chunks():
        sink, writer = _Chunks(), None
        batch: dict[str, list] = {c: [] for c in cols}
        k = 0

        def flush():
            nonlocal writer
            table = pa.table(batch)
            if writer is None:
                writer = pq.ParquetWriter(sink, table.schema)
            else:
                table = table.cast(writer.schema)
            writer.write_table(table)
            for v in batch.values():
                v.clear()
        for r in rows:
            for c in cols:
                batch[c].append(r.get(c))
            k += 1
            if k == PARQUET_ROWS:
                flush()
                k = 0
                yield sink.take()
        if k or writer is None:
            flush()
        writer.close()
        yield sink.take()
    return chunks()
