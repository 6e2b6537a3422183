"""The parts of a sweep: one file per finished chunk, bound to its sweep by a checksum,
and ``fixed-controller.json``; written by the caller with :func:`flexrail.emit.write`,
verified here before ``--resume`` uses any of them.

A part starts with one line that binds its rows to the sweep: ``# flexrail-sweep-part/1
spec <spec hash> fixed <hash of the fixed controller's numbers> points <first>-<last> rows
<n> sha256 <digest>``, the digest over that line (without ``# `` and the digest) and the
rows, so that the checksum is written in the same atomic write as the rows.  A part that
is damaged, truncated, empty, of another sweep or another fixed controller, renumbered,
renamed or not UTF-8 fails :func:`verify_part` with the reason.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import math
import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from flexrail.errors import FlexrailError

__all__ = ["PART_FORMAT", "FIXED_FILE", "format_value", "render_table", "parse_rows",
           "part_name", "render_part", "verify_part", "verified_parts", "Unverified", "Bad",
           "fixed_document", "controller_hash", "verify_fixed"]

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
                fixed_hash: str, n_points: int) -> list[dict[str, Any]]:
    """The rows of a part that passes every check, else :class:`Unverified` saying why."""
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
    if any(isinstance(v, str) for r in rows for v in r.values()):
        raise Unverified("a value is not a number")
    return rows


@dataclass(frozen=True)
class Bad:
    path: Path
    reason: str
    span: tuple[int, int] | None      # the points its name claims, if it names any


def verified_parts(out: Path, cols: Sequence[str], spec_hash: str, fixed_hash: str,
                    n_points: int) -> tuple[dict[int, dict[str, Any]], list[Bad]]:
    """Rows of every verified part, and the parts that failed (none is used)."""
    done: dict[int, dict[str, Any]] = {}
    bad: list[Bad] = []
    parts = out / "parts"
    if not parts.is_dir():
        return done, bad
    for f in sorted(parts.glob("*/points-*.csv")):
        m = _PART_NAME.fullmatch(f.name)
        span = (int(m.group(1)), int(m.group(2))) if m and f.is_file() else None
        try:
            data = f.read_bytes()
        except IsADirectoryError:
            bad.append(Bad(f, "a folder, not a part", None))
            continue
        except OSError as exc:
            raise FlexrailError(f"{f}: cannot be read ({exc.strerror})") from None
        try:
            rows = verify_part(f, data, cols, spec_hash, fixed_hash, n_points)
        except Unverified as exc:
            bad.append(Bad(f, str(exc), span))
            continue
        for row in rows:
            done.setdefault(row["point"], row)
    return done, bad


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
