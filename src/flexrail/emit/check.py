"""``flexrail generate --check``: what on disk differs from what the generator makes now.

Files derived symbolically must be byte-identical.  The LQG controller's tables are the
result of a numerical design (Riccati equations, a matrix exponential): their last digits
depend on the LAPACK build, so for those two files the text outside the tables (and the
design hash, which hashes the coefficients) must match exactly while each coefficient
must agree within ``CONTROLLER_RTOL`` of the largest magnitude in its table.
"""

from __future__ import annotations

import difflib
import re
from pathlib import Path
from typing import Mapping

NUMERIC_FILES = re.compile(r"c/[A-Za-z]\w*_lqg\.[ch]")     # c/<prefix>_lqg.c, .h
CONTROLLER_RTOL = 1e-6

_TABLE = re.compile(r"(=\s*\{)([^{}]*)(\};)")
_NUMBER = re.compile(r"[-+]?(?:\d+\.\d*|\.\d+|\d+)(?:[eE][-+]?\d+)?")
_DESIGN_HASH = re.compile(r"(design hash |DESIGN_HASH \")[0-9a-f]{16}")


def _split(text: str) -> tuple[str, list[list[float]]]:
    """Text with every table's contents and the design hash masked, and the tables."""
    tables: list[list[float]] = []

    def keep(m: re.Match) -> str:
        tables.append([float(v) for v in _NUMBER.findall(re.sub(r"/\*.*?\*/", "", m.group(2)))])
        return f"{m.group(1)}<table {len(tables)}>{m.group(3)}"

    masked = _TABLE.sub(keep, text)
    return _DESIGN_HASH.sub(lambda m: m.group(1) + "<hash>", masked), tables


def numerically_equal(old: str, new: str, rtol: float = CONTROLLER_RTOL) -> bool:
    """Same text around the tables, tables of the same length agreeing within ``rtol``."""
    (t_old, tab_old), (t_new, tab_new) = _split(old), _split(new)
    if t_old != t_new or len(tab_old) != len(tab_new):
        return False
    for a, b in zip(tab_old, tab_new):
        if len(a) != len(b):
            return False
        # each entry within rtol of itself, plus a floor of 1e-3 rtol of the table's
        # scale for entries that are round-off zeros (a table spans many decades)
        scale = max((abs(v) for v in a + b), default=0.0)
        if any(abs(x - y) > rtol * (abs(y) + 1e-3 * scale) for x, y in zip(a, b)):
            return False
    return True


def differences(files: Mapping[str, str], out: str | Path) -> list[str]:
    """Unified-diff lines for every file under ``out`` that is missing or differs."""
    out = Path(out)
    diffs: list[str] = []
    for rel, text in files.items():
        path = out / rel
        old = path.read_text(encoding="utf-8") if path.exists() else ""
        if old == text or (NUMERIC_FILES.fullmatch(rel) and path.exists()
                           and numerically_equal(old, text)):
            continue
        if not path.exists():
            diffs.append(f"missing: {path}\n")
        diffs.extend(difflib.unified_diff(
            old.splitlines(keepends=True), text.splitlines(keepends=True),
            fromfile=f"{path} (on disk)", tofile=f"{path} (generated now)", n=2))
    return diffs
