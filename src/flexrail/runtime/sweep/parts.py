"""The parts of a sweep: one file per finished chunk, bound to its sweep by a checksum,
and ``fixed-controller.json``; written by the caller with :func:`flexrail.emit.write`,
verified here before ``--resume`` uses any of them.

A part starts with one line that binds its rows to the sweep: ``# flexrail-sweep-part/1
spec <spec hash> fixed <hash of the fixed controller's numbers> points <first>-<last> rows
<n> sha256 <digest>``, the digest over that line (without ``# `` and the digest) and the
rows, so that the checksum is written in the same atomic write as the rows.  A part that
is damaged, truncated, empty, of another sweep or another fixed controller, renumbered,
renamed or not UTF-8 fails :func:`verify_part` with the reason.

A finished sweep's table is :func:`merged_rows`: every part verified again as it is read,
in point order, one point once, holding only the few parts that overlap the point it is
at (a part holds one chunk, at most a few hundred points), so that a sweep of 10^7 points
is merged in the memory of a few parts.
"""

from __future__ import annotations

import csv
import hashlib
import heapq
import io
import json
import math
import re
from collections.abc import Collection, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from flexrail.errors import FlexrailError

__all__ = ["PART_FORMAT", "FIXED_FILE", "format_value", "render_table", "parse_rows",
           "part_name", "render_part", "verify_part", "verified_parts", "Unverified", "Bad",
           "merged_rows", "csv_chunks", "fixed_document", "controller_hash", "verify_fixed"]

PART_FORMAT = "flexrail-sweep-part/1"
FIXED_FILE = "fixed-controller.json"     # the sweep's fixed controller, as designed once
_PART_NAME = re.compile(r"points-(\d{8})-(\d{8})\.csv")


def format_value(v: Any) -> str:
    if isinstance(v, bool):
        return str(int(v))
    if isinstance(v, float):
        return repr(v)
    return str(v)


def render_table(cols: Sequence[str], rows: Iterable[Mapping[str, Any]]) -> str:
    return "".join(csv_chunks(cols, rows))


def csv_chunks(cols: Sequence[str], rows: Iterable[Mapping[str, Any]],
               rows_per_chunk: int = 1000) -> Iterator[str]:
    """The table of :func:`render_table` as consecutive pieces of text (the header, then
    ``rows_per_chunk`` rows each): their concatenation is that table, byte for byte."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(cols)
    k = 0
    for r in rows:
        w.writerow([format_value(r.get(c, math.nan)) for c in cols])
        k += 1
        if k == rows_per_chunk:
            yield buf.getvalue()
            buf.seek(0)
            buf.truncate()
            k = 0
    yield buf.getvalue()


def parse_rows(text: str, cols: Sequence[str], source: str) -> list[dict[str, Any]]:
    """Rows of a part file (our own format); a part with other columns is refused."""
    reader = csv.reader(io.StringIO(text))
    head = next(reader, None)
    if head != list(cols):
        raise FlexrailError(f"{source}: its columns are not this sweep's; use another --out")
    return [dict(zip(cols, map(_parse_value, rec))) for rec in reader]


def _parse_value(s: str) -> Any:
    """The inverse of format_value: an int if ``int`` takes it, else a float if ``float``
    does, else the text.  repr of a float always has '.', 'e' or 'n' (inf, nan), which
    ``int`` never takes: those go to ``float`` at once (the same result, 10x faster)."""
    if "." in s or "e" in s or "n" in s:
        try:
            return float(s)
        except ValueError:
            return s
    try:
        return int(s)
    except ValueError:
        try:
            return float(s)
        except ValueError:
            return s


def part_name(first: int, last: int) -> tuple[str, str]:
    """(folder, file) of a chunk's part: folders of 1000 points, so that a writer that
    stages a whole folder (emit.write) copies a few dozen files, not every part."""
    return f"parts/{first // 1000:05d}", f"points-{first:08d}-{last:08d}.csv"


def _binding(spec_hash: str, fixed_hash: str, first: int, last: int, n: int) -> str:
    return f"{PART_FORMAT} spec {spec_hash} fixed {fixed_hash} points {first}-{last} rows {n}"


def render_part(cols: Sequence[str], rows: Sequence[Mapping[str, Any]], spec_hash: str,
                fixed_hash: str, first: int, last: int) -> str:
    """A part: the binding line with the sha256 of itself and the rows, then the rows."""
    body = render_table(cols, rows)
    line = _binding(spec_hash, fixed_hash, first, last, len(rows))
    digest = hashlib.sha256(f"{line}\n{body}".encode()).hexdigest()
    return f"# {line} sha256 {digest}\n{body}"


class Unverified(Exception):
    """A part that fails verification; the message says why."""


def verify_part(path: Path, data: bytes, cols: Sequence[str], spec_hash: str,
                fixed_hash: str, n_points: int, text_columns: Collection[str] = ()
                ) -> list[dict[str, Any]]:
    """The rows of a part that passes every check, else :class:`Unverified` saying why.
    Every value is a number but in ``text_columns`` (an axis of names, ``spectrum``)."""
    m = _PART_NAME.fullmatch(path.name)
    if m is None:
        raise Unverified("not a part's name")
    first, last = int(m.group(1)), int(m.group(2))
    if path.parent.name != f"{first // 1000:05d}":
        raise Unverified("in another folder than its points'")
    if not data:
        raise Unverified("empty")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise Unverified(f"not UTF-8 text (byte {exc.start})") from None
    head, _, body = text.partition("\n")
    words = head.split()
    if len(words) != 12 or words[:2] != ["#", PART_FORMAT] or words[10] != "sha256":
        raise Unverified("no checksum line (truncated, or not written by this flexrail)")
    if words[3] != spec_hash:
        raise Unverified(f"of another sweep (spec hash {words[3][:16]})")
    if words[5] != fixed_hash:
        raise Unverified("computed with another fixed controller")
    if words[7] != f"{first}-{last}":
        raise Unverified(f"renamed (its checksum line says points {words[7][:40]})")
    line = " ".join(words[1:10])
    if hashlib.sha256(f"{line}\n{body}".encode()).hexdigest() != words[11]:
        raise Unverified("its rows do not match their checksum (edited or truncated)")
    try:
        rows = parse_rows(body, cols, str(path))
    except FlexrailError:
        raise Unverified("its columns are not this sweep's") from None
    points = [r.get("point") for r in rows]
    if (str(len(rows)) != words[9] or not rows
            or not all(isinstance(i, int) and first <= i <= last < n_points for i in points)
            or any(a >= b for a, b in zip(points, points[1:]))):
        raise Unverified("its point numbers are not those of its name")
    if any(isinstance(v, str) and c not in text_columns for r in rows for c, v in r.items()):
        raise Unverified("a value is not a number")
    return rows


@dataclass(frozen=True)
class Bad:
    path: Path
    reason: str
    span: tuple[int, int] | None      # the points its name claims, if it names any


def _part_files(out: Path) -> list[tuple[int, int, Path]]:
    """(first, last, path) of every file named as a part, in path order (which is point
    order: folders and names have fixed-width numbers); other names are (-1, -1, path)."""
    parts = out / "parts"
    if not parts.is_dir():
        return []
    found = []
    for f in sorted(parts.glob("*/points-*.csv")):
        m = _PART_NAME.fullmatch(f.name)
        found.append((int(m.group(1)), int(m.group(2)), f) if m else (-1, -1, f))
    return found


def _read_part(f: Path) -> bytes:
    try:
        return f.read_bytes()
    except OSError as exc:
        raise FlexrailError(f"{f}: cannot be read ({exc.strerror})") from None


def verified_parts(out: Path, cols: Sequence[str], spec_hash: str, fixed_hash: str,
                   n_points: int, text_columns: Collection[str] = ()):
    """Which points the verified parts hold (a bool array of ``n_points``), and the parts
    that failed (none is used).  The rows themselves are not kept: a finished sweep reads
    them again (:func:`merged_rows`)."""
    import numpy as np
    have = np.zeros(n_points, dtype=bool)
    bad: list[Bad] = []
    for first, _, f in _part_files(out):
        span = (first, _) if first >= 0 and f.is_file() else None
        if f.is_dir():
            bad.append(Bad(f, "a folder, not a part", None))
            continue
        try:
            rows = verify_part(f, _read_part(f), cols, spec_hash, fixed_hash, n_points,
                               text_columns)
        except Unverified as exc:
            bad.append(Bad(f, str(exc), span))
            continue
        have[[r["point"] for r in rows]] = True
    return have, bad


def merged_rows(out: Path, cols: Sequence[str], spec_hash: str, fixed_hash: str,
                n_points: int, first: int = 0, last: int | None = None,
                text_columns: Collection[str] = ()) -> Iterator[dict[str, Any]]:
    """The rows of the verified parts for the points ``first..last`` (default: all), in
    point order, each point once (of two parts that hold it, the first in path order, as
    on --resume).  Every part is verified again as it is read; one that fails is left
    out.  A point that no verified part holds is a :class:`FlexrailError` (a part changed
    or went away while the sweep ran).  Memory: the parts that overlap the current point."""
    last = n_points - 1 if last is None else last
    files = [(a, b, f) for a, b, f in _part_files(out) if a >= 0 and a <= last and b >= first]
    heap: list[tuple[int, int, int, dict[str, Any]]] = []   # (point, rank, row, row dict)
    loaded: dict[int, list[dict[str, Any]]] = {}
    nxt = 0                                                    # the next file to open
    expect = first

    def load(rank: int) -> None:
        f = files[rank][2]
        if not f.is_file():
            return
        try:
            rows = verify_part(f, _read_part(f), cols, spec_hash, fixed_hash, n_points,
                               text_columns)
        except Unverified:
            return
        rows = [r for r in rows if first <= r["point"] <= last]
        if rows:
            loaded[rank] = rows
            heapq.heappush(heap, (rows[0]["point"], rank, 0, rows[0]))

    while expect <= last:
        # before taking the smallest point held, open every part that may hold a smaller
        # one (the unopened parts start after it), or the next part if none is open
        while nxt < len(files) and (not heap or files[nxt][0] <= max(expect, heap[0][0])):
            load(nxt)
            nxt += 1
        if not heap:
            break
        point, rank, k, row = heapq.heappop(heap)
        rows = loaded[rank]
        if k + 1 < len(rows):
            heapq.heappush(heap, (rows[k + 1]["point"], rank, k + 1, rows[k + 1]))
        else:
            del loaded[rank]
        if point < expect:               # held by an earlier part too: that one counts
            continue
        if point > expect:
            break
        yield row
        expect += 1
    if expect <= last:
        raise FlexrailError(f"{out}/parts: no verified part holds point {expect} (a part "
                            f"was changed or removed while the sweep ran); run the sweep "
                            f"again with --resume")


def controller_hash(ctrl) -> str:
    """sha256 (16 hex digits) of a controller's signals and numbers: what a part binds."""
    if ctrl is None:
        return "none"
    numbers = {"sensors": list(ctrl.sensors), "actuators": list(ctrl.actuators),
               **{k: [[float(v) for v in row] for row in getattr(ctrl, k)]
                  for k in ("A", "B", "C", "D")}}
    text = json.dumps(numbers, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def fixed_document(ctrl) -> str:
    from flexrail.runtime.control.controller_file import controller_document
    doc = controller_document(ctrl, None, {"model": ctrl.name, "role": "the sweep's fixed "
                                           "controller, designed once at the base point"})
    return json.dumps(doc, indent=1, sort_keys=True, allow_nan=False) + "\n"


def verify_fixed(data: bytes, source: str, sensors: Sequence[str], actuators: Sequence[str]):
    """The continuous controller of a ``fixed-controller.json`` whose numbers match its
    design hash and whose signals are the sweep's, else :class:`Unverified` saying why."""
    from flexrail.errors import ModelError
    from flexrail.runtime.control.controller_file import read_controller_document
    if not data:
        raise Unverified("empty")
    try:
        doc = json.loads(data.decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise Unverified(f"not UTF-8 text (byte {exc.start})") from None
    except ValueError:
        raise Unverified("not JSON (truncated or edited)") from None
    try:
        ctrl, _ = read_controller_document(doc, source)
    except ModelError as exc:
        raise Unverified(str(exc).removeprefix(f"{source}: ")) from None
    numbers = json.dumps({k: doc[k] for k in ("sensors", "actuators", "continuous")},
                         sort_keys=True, separators=(",", ":"))
    stored = doc.get("design", {}).get("design_hash") if isinstance(doc.get("design"),
                                                                    Mapping) else None
    if hashlib.sha256(numbers.encode()).hexdigest()[:16] != stored:
        raise Unverified("its numbers do not match its design hash (edited)")
    if (ctrl.sensors, ctrl.actuators) != (tuple(sensors), tuple(actuators)):
        raise Unverified("its sensors or actuators are not this sweep's")
    return ctrl
