"""Shared fixtures: the model generated in-process for a given structure (cached)."""

from __future__ import annotations

import json
import os
import sys
import types
from functools import lru_cache
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))   # tests/reference.py


def pytest_configure(config):
    """The signal tests stand for a Ctrl-C on a terminal's foreground job, whose SIGINT and
    SIGTERM are at their defaults.  A pytest started as a script's background job (``cmd
    &`` without job control) inherits them ignored, and so would every flexrail it starts,
    which then rightly keeps ignoring them (test_faults has the test): give the children
    the defaults back, as a terminal would."""
    import signal
    if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    if signal.getsignal(signal.SIGTERM) is signal.SIG_IGN:
        signal.signal(signal.SIGTERM, signal.SIG_DFL)


@lru_cache(maxsize=None)
def generated(modes: int = 1, pade_order: int = 2):
    """(module, model.json document) rendered by the generator for this structure."""
    from flexrail.derive.model import build_model
    from flexrail.emit import render_all
    from flexrail.params import load_parameters

    params = load_parameters(overrides=[f"modes={modes}", f"pade_order={pade_order}"])
    files = render_all(build_model(params))
    module = types.ModuleType(f"flexrail_model_{modes}_{pade_order}")
    exec(compile(files["flexrail_model.py"], module.__name__, "exec"), module.__dict__)
    return module, json.loads(files["model.json"]), files


@lru_cache(maxsize=None)
def generated_with_controller(modes: int = 1, pade_order: int = 2):
    """(discrete LQG controller or None, files) that ``flexrail generate`` writes.

    ``generated`` renders the model alone (its ``c/`` has the passive example); this adds
    the controller designed at 1 ms, as the command does (None where it cannot).
    """
    from flexrail.generation import generated_files
    from flexrail.params import load_parameters

    params = load_parameters(overrides=[f"modes={modes}", f"pade_order={pade_order}"])
    result = generated_files(params)
    return result.controller, result.files


@pytest.fixture(scope="session")
def root() -> Path:
    return ROOT


def sibling_with_links(tmp_path: Path) -> Path:
    """A folder holding a regular file, a symlink to it, a hard link to it and a FIFO: what
    flexrail must never touch beside its output (test_writer, test_faults)."""
    d = tmp_path / "sibling"
    d.mkdir()
    (d / "data.txt").write_text("precious\n")
    os.symlink("data.txt", d / "link")
    os.link(d / "data.txt", d / "hard")
    os.mkfifo(d / "fifo")
    return d


def same_generated_file(rel: str, old: str | bytes, new: str | bytes) -> bool:
    """Symbolic output byte for byte; the numerically designed controller (its .c, .h and
    the example quoting its design hash) within DESIGN.md's 1e-9 of each table's scale,
    the text around the tables exact."""
    from flexrail.emit.check import CONTROLLER_TOL, NUMERIC_FILES, table_distance
    if old == new:
        return True
    if not NUMERIC_FILES.fullmatch(rel):
        return False
    as_text = (lambda t: t.decode("utf-8") if isinstance(t, bytes) else t)
    return table_distance(as_text(old), as_text(new)) <= CONTROLLER_TOL


SMALL_SPEEDS, SMALL_PAYLOADS = (280.0, 320.0), (0.0, 1.0)


@pytest.fixture(scope="session")
def small_family():
    """(parameters, model, family): the scheduled family on 280, 320 km/h x empty, full
    (the rule's weights, no tune; continuous and at 1 ms), designed once per session."""
    from flexrail.params import load_parameters, preset_path
    from flexrail.runtime.control.schedule import design_family
    from flexrail.runtime.model import load_model
    base = load_parameters(preset_path("ltr_20hz"))
    return base, load_model(), design_family(base, None, SMALL_SPEEDS, SMALL_PAYLOADS,
                                             evaluations=0, dt=1e-3)
