"""``flexrail generate --check``: what on disk differs from what the generator makes now.

Files derived symbolically must be byte-identical.  The LQG controller's tables are the
result of a numerical design (Riccati equations, a matrix exponential): their last digits
depend on the BLAS and LAPACK that computed them (DESIGN.md, "Generated files").  The
design is posed well-conditioned and agrees across OpenBLAS kernels to ~1e-13 of each
table's largest entry; the files that carry it (the controller's ``.c`` and ``.h`` and the
example, which quotes its design hash) are therefore compared as numbers: the text around
the tables must match exactly (the design hash, which hashes the coefficients, masked),
and each coefficient must agree within ``CONTROLLER_TOL`` of the largest magnitude in
its table.  :func:`settle` keeps such files as they are on disk, so that regenerating on
another machine does not rewrite them.
"""

from __future__ import annotations

import difflib
import json
import os
import re
from pathlib import Path
from typing import Mapping

from flexrail import manifest

NUMERIC_FILES = re.compile(r"c/(?:[A-Za-z]\w*_lqg\.[ch]|example_main\.c)")
CONTROLLER_TOL = 1e-9      # of each table's largest entry (DESIGN.md)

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


def table_distance(old: str, new: str) -> float:
    """The largest difference of a coefficient, relative to its table's largest entry,
    between two renders whose text around the tables is the same; inf when the text
    differs, or the tables differ in number or length."""
    (t_old, tab_old), (t_new, tab_new) = _split(old), _split(new)
    if t_old != t_new or len(tab_old) != len(tab_new):
        return float("inf")
    worst = 0.0
    for a, b in zip(tab_old, tab_new):
        if len(a) != len(b):
            return float("inf")
        scale = max((abs(v) for v in a + b), default=0.0)
        diff = max((abs(x - y) for x, y in zip(a, b)), default=0.0)
        if diff:
            worst = max(worst, diff / scale)
    return worst


def numerically_equal(old: str, new: str, tol: float = CONTROLLER_TOL) -> bool:
    """Same text around the tables, each coefficient within ``tol`` of its table's scale."""
    return table_distance(old, new) <= tol


def _settled(files: Mapping[str, str], out: Path) -> dict[str, str]:
    """``files`` with the numerically designed files replaced by those on disk where all
    of them agree within :data:`CONTROLLER_TOL` (all or none: the example quotes the
    controller's design hash), and the manifest re-rendered to match."""
    numeric = [rel for rel in files if NUMERIC_FILES.fullmatch(rel)]
    on_disk = {rel: _read_text(out / rel) for rel in numeric}
    if not numeric or any(on_disk[rel] is None or not numerically_equal(on_disk[rel], files[rel])
                          for rel in numeric):
        return dict(files)
    effective = {**files, **on_disk}
    if manifest.NAME in files:
        doc = json.loads(files[manifest.NAME])
        effective[manifest.NAME] = manifest.render(
            {k: v for k, v in effective.items() if k != manifest.NAME}, doc["_generated"],
            doc["generator"]["version"], doc["generator"]["content_hash"])
    return effective


def settle(files: Mapping[str, str], out: str | Path) -> dict[str, str]:
    """What to write into ``out``: ``files``, except that a controller on disk that agrees
    with the one designed now within :data:`CONTROLLER_TOL` is kept as it is."""
    return _settled(files, Path(out))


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
    effective = _settled(files, out)
    for rel, text in effective.items():
        if rel == manifest.NAME:
            continue
        path = out / rel
        old = _read_text(path)
        if old is None:
            summary.append(f"missing: {path}\n")
            continue
        if old == text:
            continue
        summary.append(f"changed: {path}\n")
        diffs.extend(difflib.unified_diff(
            old.splitlines(keepends=True), text.splitlines(keepends=True),
            fromfile=f"{path} (on disk)", tofile=f"{path} (generated now)", n=2))
    on_disk = None
    if manifest.NAME in files:
        path = out / manifest.NAME
        want = effective[manifest.NAME]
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
