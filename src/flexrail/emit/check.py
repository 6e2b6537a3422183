"""``flexrail generate --check``: what on disk differs from what the generator makes now.

Files derived symbolically must be byte-identical.  The LQG controller's tables are the
result of a numerical design (Riccati equations, a matrix exponential): their last digits
depend on the LAPACK build, so for those two files the text outside the tables (and the
design hash, which hashes the coefficients) must match exactly while each coefficient
must agree within ``CONTROLLER_RTOL`` of the largest magnitude in its table.
"""

from __future__ import annotations

import difflib
import json
import os
import re
from pathlib import Path
from typing import Mapping

from flexrail import manifest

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


def _read_text(path: Path) -> str | None:
    """The file's text; None when it is missing; undecodable bytes shown as such."""
    try:
        return path.read_bytes().decode("utf-8", errors="replace")
    except FileNotFoundError:
        return None
    except IsADirectoryError:
        return "<a folder>\n"


def differences(files: Mapping[str, str], out: str | Path) -> list[str]:
    """Lines describing how ``out`` differs from ``files``: one per missing, changed and
    extra file, then the unified diffs of the changed ones.

    The manifest must list exactly the files on disk (so for the controller's two numeric
    files, the hash of the file on disk when it agrees numerically).  Extra files are those that the folder's manifest lists and
    the generator no longer makes, and temporary files a killed run left; files that
    flexrail did not make are none of its business.
    """
    out = Path(out)
    summary: list[str] = []      # one line per missing, changed or extra file
    diffs: list[str] = []        # the unified diffs of the changed ones
    effective = dict(files)
    for rel, text in files.items():
        if rel == manifest.NAME:
            continue
        path = out / rel
        old = _read_text(path)
        if old is None:
            summary.append(f"missing: {path}\n")
            continue
        if old == text:
            continue
        if NUMERIC_FILES.fullmatch(rel) and numerically_equal(old, text):
            effective[rel] = old
            continue
        summary.append(f"changed: {path}\n")
        diffs.extend(difflib.unified_diff(
            old.splitlines(keepends=True), text.splitlines(keepends=True),
            fromfile=f"{path} (on disk)", tofile=f"{path} (generated now)", n=2))
    on_disk = None
    if manifest.NAME in files:
        path = out / manifest.NAME
        new_doc = json.loads(files[manifest.NAME])
        want = manifest.render({k: v for k, v in effective.items() if k != manifest.NAME},
                               new_doc["_generated"], new_doc["generator"]["version"],
                               new_doc["generator"]["content_hash"])
        old = _read_text(path)
        if old is None:
            summary.append(f"missing: {path}\n")
        else:
            try:
                on_disk = manifest.parse(old, str(path))
            except Exception:  # noqa: BLE001 - any malformed manifest is just "changed"
                on_disk = None
            if old != want:
                summary.append(f"changed: {path}\n")
                diffs.extend(difflib.unified_diff(
                    old.splitlines(keepends=True), want.splitlines(keepends=True),
                    fromfile=f"{path} (on disk)", tofile=f"{path} (generated now)", n=2))
    extra = sorted(rel for rel in (on_disk.files if on_disk else ()) if rel not in files
                   and ((out / rel).exists() or (out / rel).is_symlink()))
    summary.extend(f"extra: {out / rel} (made by an earlier generation)\n" for rel in extra)
    folders = sorted({(out / rel).parent for rel in files})
    for folder in folders:
        if folder.is_dir():
            summary.extend(f"extra: {folder / name} (a temporary file of a killed run)\n"
                         for name in sorted(os.listdir(folder))
                         if name.startswith(manifest.TEMP_PREFIX))
    return summary + diffs
