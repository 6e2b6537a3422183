"""The house as drawn in docs/architecture.md: public names importable, imports one way and
without cycles, and the document's module list equal to the tree.

The import graph is read with ``ast`` from the sources (every ``import`` statement,
including those inside functions and under ``TYPE_CHECKING``): a lazy import is an import.
"""

from __future__ import annotations

import ast
import importlib
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src" / "flexrail"


# ---------------------------------------------------------------- the import graph
def _module_name(path: Path) -> str:
    parts = ("flexrail",) + path.relative_to(SRC).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _modules() -> dict[str, Path]:
    return {_module_name(p): p for p in sorted(SRC.rglob("*.py"))}


def _imports(text: str, path: Path, name: str, known: set[str]) -> set[str]:
    """Every module ``name`` (source ``text``) imports, ``from pkg import module`` resolved."""
    tree = ast.parse(text, str(path))
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            out.add(mod)
            for a in node.names:                  # `from pkg import module`
                if f"{mod}.{a.name}" in known:
                    out.add(f"{mod}.{a.name}")
    return out


def import_graph(sources: dict[str, str] | None = None) -> dict[str, set[str]]:
    """module -> the modules it imports.  ``sources`` (module -> text) stands in for files,
    for the tests that plant a violation."""
    mods = _modules()
    sources = sources or {}
    return {name: _imports(sources.get(name) or path.read_text(encoding="utf-8"), path, name,
                           set(mods))
            for name, path in mods.items()}


def internal(graph: dict[str, set[str]]) -> dict[str, set[str]]:
    """Only the edges between flexrail's own modules (the implicit import of a package's
    ``__init__`` by its submodules is not an edge)."""
    return {m: {t for t in targets if t in graph and t != m} for m, targets in graph.items()}


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Every strongly connected component with more than one module (Tarjan)."""
    g = internal(graph)
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(g[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))
    for v in sorted(g):
        if v not in index:
            visit(v)
    return out


def _under(module: str, prefix: str) -> bool:
    return module == prefix or module.startswith(prefix + ".")


PLANT = ("flexrail.runtime.plant", "flexrail.runtime.model")
CONTROL = ("flexrail.runtime.control",)
REPORT = ("flexrail.runtime.report",)
SWEEP = ("flexrail.runtime.sweep",)
# (who, what it must not import, why)
RULES = [
    ("flexrail.runtime", ("flexrail.derive", "sympy", "mpmath"), "the runtime never loads SymPy"),
    ("flexrail.runtime", ("flexrail.emit",), "the runtime never imports the emitters"),
    ("flexrail.runtime", ("flexrail.cli", "flexrail.generation", "flexrail.fmu_export",
                          "flexrail.schedule_export"),
     "the pipelines and the cli sit on top"),
    (PLANT, CONTROL + REPORT + SWEEP, "plant imports no control, report or sweep"),
    (CONTROL, REPORT + SWEEP, "control imports no report or sweep"),
    (REPORT, SWEEP, "report imports no sweep"),
    ("flexrail.params", ("flexrail.derive", "flexrail.ir", "flexrail.emit", "flexrail.runtime",
                         "flexrail.cli", "flexrail.generation", "flexrail.fmu_export",
                         "flexrail.schedule_export"),
     "params sits below everything but errors"),
    ("flexrail.derive", ("flexrail.emit", "flexrail.runtime", "flexrail.cli"),
     "derive produces the IR and knows nothing downstream"),
    ("flexrail.ir", ("flexrail.derive", "flexrail.emit", "flexrail.runtime"),
     "the IR is the contract, it imports neither side"),
    ("flexrail.emit", ("flexrail.derive", "flexrail.runtime", "flexrail.cli"),
     "the emitters render a context"),
    (("flexrail.errors", "flexrail.manifest"),
     ("flexrail.params", "flexrail.derive", "flexrail.emit", "flexrail.runtime", "flexrail.cli"),
     "errors and manifest are the floor"),
]
# the one arrow DESIGN.md's "Writing files" asks for: one disk writer for every file
ALLOWED = {("flexrail.runtime.sweep.run", "flexrail.emit.writer")}


def violations(graph: dict[str, set[str]]) -> list[str]:
    out = []
    for who, banned, why in RULES:
        who = (who,) if isinstance(who, str) else who
        for m, targets in graph.items():
            if not any(_under(m, w) for w in who):
                continue
            for t in sorted(targets):
                if (m, t) not in ALLOWED and any(_under(t, b) for b in banned):
                    out.append(f"{m} imports {t}: {why}")
    return out


def test_there_is_no_import_cycle_in_src_flexrail():
    assert cycles(import_graph()) == []


def test_no_module_imports_from_a_higher_layer():
    assert violations(import_graph()) == []


def test_the_layer_rules_see_the_graph():
    """The graph holds the arrows it must (else the checks above would pass on nothing)."""
    g = import_graph()
    assert "flexrail.runtime.plant.blocks" in g["flexrail.runtime.plant.exact"]
    assert "flexrail.runtime.control.design" in g["flexrail.runtime.report.comparison"]
    assert "flexrail.runtime.report.comfort" in g["flexrail.runtime.report.comparison"]
    assert "flexrail.runtime.plant.system" in g["flexrail.runtime.model"]   # a lazy import
    assert len(g) >= 60


@pytest.mark.parametrize("module, planted, expect", [
    ("flexrail.runtime.plant.exact", "from flexrail.runtime.control.lqg import design_lqg",
     "plant imports no control"),
    ("flexrail.runtime.model", "def f():\n    from flexrail.runtime.report import comfort",
     "plant imports no control"),
    ("flexrail.runtime.control.tune", "from flexrail.runtime.report.tables import format_tables",
     "control imports no report"),
    ("flexrail.runtime.report.tables", "import flexrail.runtime.sweep.run",
     "report imports no sweep"),
    ("flexrail.runtime.plant.simulate", "import sympy", "never loads SymPy"),
    ("flexrail.runtime.report.figures", "from flexrail.emit import write",
     "never imports the emitters"),
    ("flexrail.params.schema", "from flexrail.runtime.model import load_model",
     "params sits below"),
])
def test_a_planted_upward_import_is_refused(module, planted, expect):
    text = _modules()[module].read_text(encoding="utf-8") + "\n" + planted + "\n"
    found = violations(import_graph({module: text}))
    assert any(expect in v and v.startswith(module) for v in found), found


def test_a_planted_cycle_is_found():
    module = "flexrail.runtime.plant.blocks"
    text = _modules()[module].read_text(encoding="utf-8") + \
        "\ndef f():\n    from flexrail.runtime.plant.exact import exact_rms\n"
    found = cycles(import_graph({module: text}))
    assert any({"flexrail.runtime.plant.blocks", "flexrail.runtime.plant.exact"} <= set(c)
               for c in found), found


# ---------------------------------------------------------------- public names
def _public_imports() -> dict[tuple[str, str | None], set[str]]:
    """(module, name or None) -> where it is used: every flexrail import of README.md,
    derivation/*.py and benchmarks/*.py."""
    used: dict[tuple[str, str | None], set[str]] = {}
    files = sorted(ROOT.glob("derivation/*.py")) + sorted(ROOT.glob("benchmarks/*.py"))
    for path in files:
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("flexrail"):
                for a in node.names:
                    used.setdefault((node.module, a.name), set()).add(path.name)
            elif isinstance(node, ast.Import):
                for a in node.names:
                    if a.name.startswith("flexrail"):
                        used.setdefault((a.name, None), set()).add(path.name)
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    for m in re.finditer(r"from (flexrail[\w.]*) import \(?([\w, \n]+?)\)?(?:$|[;\"'`)])",
                         readme, re.M):
        for name in m.group(2).replace("\n", " ").split(","):
            name = name.strip().split(" as ")[0]
            if name:
                used.setdefault((m.group(1), name), set()).add("README.md")
    for m in re.finditer(r"(?:^|[;\s\"'])import (flexrail[\w.]*)", readme, re.M):
        used.setdefault((m.group(1), None), set()).add("README.md")
    for m in re.finditer(r"`(flexrail(?:\.\w+)+)`", readme):   # a dotted name in the text
        module, _, name = m.group(1).rpartition(".")
        used.setdefault((module, name), set()).add("README.md")
    return used


def test_the_public_names_are_collected_from_every_source():
    used = _public_imports()
    sources = set().union(*used.values())
    assert "README.md" in sources
    assert any(s.startswith("0") for s in sources)            # the notebooks
    assert {"exact.py", "sweep.py"} <= sources                 # the benchmarks
    assert ("flexrail.runtime.model", "load_model") in used
    assert ("flexrail.params", "load_parameters") in used


def test_every_name_the_readme_notebooks_and_benchmarks_import_exists():
    missing = []
    for (module, name), where in sorted(_public_imports().items(),
                                        key=lambda kv: (kv[0][0], kv[0][1] or "")):
        try:
            mod = importlib.import_module(module)
        except ImportError as exc:
            missing.append(f"{module} ({', '.join(sorted(where))}): {exc}")
            continue
        if name is None or name == "*" or hasattr(mod, name):
            continue
        try:
            importlib.import_module(f"{module}.{name}")
        except ImportError:
            missing.append(f"{module}.{name} ({', '.join(sorted(where))})")
    assert not missing


# ---------------------------------------------------------------- the document
def _documented() -> list[str]:
    text = (ROOT / "docs" / "architecture.md").read_text(encoding="utf-8")
    return re.findall(r"^- `([\w/]+\.py)` — \S", text, re.M)


def test_docs_architecture_lists_exactly_the_modules_that_exist():
    documented = _documented()
    assert len(documented) == len(set(documented)), "a module is listed twice"
    tree = sorted(str(p.relative_to(SRC)) for p in SRC.rglob("*.py"))
    assert sorted(documented) == tree, (
        f"not in docs/architecture.md: {sorted(set(tree) - set(documented))}; "
        f"listed but absent: {sorted(set(documented) - set(tree))}")
