"""DESIGN.md's layers: the runtime and the generated module never load SymPy."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _modules_after(code: str) -> set[str]:
    out = subprocess.run([sys.executable, "-c", code + "\nimport sys\nprint(' '.join(sys.modules))"],
                         capture_output=True, text=True, check=True)
    return set(out.stdout.split())


def test_runtime_and_generated_module_do_not_import_sympy():
    """The one test of DESIGN.md's rule, in a fresh interpreter: every runtime module and
    the generated module imported, and the runtime's lazily imported paths run (the
    built-in model loaded and evaluated, the track report of the delays)."""
    base = ROOT / "src" / "flexrail" / "runtime"
    runtime = sorted(".".join(p.relative_to(base).with_suffix("").parts)
                     for p in base.rglob("*.py") if p.stem != "__init__")
    assert {"control.lqg", "plant.simulate", "model", "report.comfort",
            "report.comparison"} <= set(runtime)
    code = "import flexrail, flexrail.params, flexrail.cli, flexrail.emit\n" + "".join(
        f"import flexrail.runtime.{m}\n" for m in runtime) + (
        "from flexrail.generated import flexrail_model\n"
        "from flexrail.params import load_parameters\n"
        "from flexrail.runtime.model import load_model, systems\n"
        "systems(load_model(), load_parameters())\n"
        "from flexrail.runtime.report.track_report import track_report\n"
        "track_report(load_parameters(), max_order=3)\n")
    mods = _modules_after(code)
    assert "sympy" not in mods and "mpmath" not in mods


def test_sympy_is_imported_only_under_derive():
    offenders = []
    for path in (ROOT / "src" / "flexrail").rglob("*.py"):
        if "derive" in path.parts:
            continue
        text = path.read_text()
        if "import sympy" in text or "from sympy" in text:
            offenders.append(str(path))
    assert not offenders


def test_generated_module_imports_numpy_only():
    text = (ROOT / "generated" / "flexrail_model.py").read_text()
    imports = [line for line in text.splitlines() if line.startswith(("import ", "from "))]
    assert imports == ["import numpy as np"]
