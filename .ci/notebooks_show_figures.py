"""Each derivation notebook, opened in Jupyter, shows its plots in the cell that makes them.

Usage: python .ci/notebooks_show_figures.py [derivation/NN_name.py ...]
(default: every ``derivation/[0-9][0-9]_*.py``).  Needs jupytext, nbclient and ipykernel.

Each percent-format file is converted in memory with jupytext (nothing is written beside
it) and executed by nbclient in a ``python3`` kernel started in the notebook's folder, as
Jupyter would: ``MPLBACKEND`` is dropped from the kernel's environment, so matplotlib uses
the kernel's inline backend, and ``FLEXRAIL_FIGURES`` (where the notebooks save their
figures) is a temporary folder unless set.  A cell that fails fails the check.

A cell *makes a plot* when its code opens a matplotlib figure (``plt.subplots(``,
``plt.figure(``) or renders the run's figures (``render_figures(``); each such cell must
carry at least one ``image/png`` output.  Exit status 1 names every cell that does not.
"""

from __future__ import annotations

import os
import re
import sys
import tempfile
import time
from pathlib import Path

import jupytext
from nbclient import NotebookClient
from nbclient.exceptions import CellExecutionError

ROOT = Path(__file__).resolve().parent.parent
MAKES_A_PLOT = re.compile(r"\bplt\.(subplots|figure)\(|\brender_figures\(")
TIMEOUT_S = 600          # per cell


def images(cell) -> int:
    """The number of ``image/png`` outputs of a code cell."""
    return sum(1 for out in cell.get("outputs", ())
               if out.get("output_type") in ("display_data", "execute_result")
               and "image/png" in out.get("data", {}))


def check(path: Path) -> list[str]:
    """Execute one notebook; the problems found (empty when every plot shows)."""
    nb = jupytext.read(path)
    client = NotebookClient(nb, kernel_name="python3", timeout=TIMEOUT_S,
                            resources={"metadata": {"path": str(path.parent)}})
    try:
        client.execute()
    except CellExecutionError as exc:
        return [f"{path.name}: a cell failed in Jupyter:\n{exc}"]
    problems, plots, shown = [], 0, 0
    code = [c for c in nb.cells if c.cell_type == "code"]
    for i, cell in enumerate(code, start=1):
        if not MAKES_A_PLOT.search(cell.source):
            continue
        n = images(cell)
        plots, shown = plots + 1, shown + n
        if n == 0:
            first = next((ln for ln in cell.source.splitlines() if MAKES_A_PLOT.search(ln)), "")
            problems.append(f"{path.name}, code cell {i}: makes a plot ({first.strip()!r}) "
                            f"but carries no image/png output")
    print(f"-- {path.relative_to(ROOT) if path.is_relative_to(ROOT) else path}: "
          f"{plots} cell(s) with plots, {shown} inline image(s)")
    return problems


def main(argv: list[str]) -> int:
    paths = [Path(a).resolve() for a in argv] or sorted((ROOT / "derivation").glob(
        "[0-9][0-9]_*.py"))
    os.environ.pop("MPLBACKEND", None)           # as in Jupyter: the inline backend
    if not os.environ.get("FLEXRAIL_FIGURES"):
        os.environ["FLEXRAIL_FIGURES"] = tempfile.mkdtemp(prefix="flexrail-nb-")
    start = time.perf_counter()
    problems = [p for path in paths for p in check(path)]
    print(f"{len(paths)} notebook(s) in {time.perf_counter() - start:.0f} s")
    for p in problems:
        print(p, file=sys.stderr)
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
