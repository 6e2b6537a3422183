"""The command line: generate, --check, and one clear line with exit 2 for every bad input."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

from conftest import same_generated_file
from flexrail import manifest
from flexrail.cli import main

ROOT = Path(__file__).resolve().parents[1]
GENERATED = ROOT / "generated"


def _snapshot(folder: Path) -> dict[str, bytes]:
    # (a __pycache__ that importing the generated module leaves is not generated output)
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*"))
            if p.is_file() and "__pycache__" not in p.parts}


def test_check_passes_on_committed_files(capsys):
    assert main(["generate", "--check", "--out", str(GENERATED)]) == 0
    assert "up to date" in capsys.readouterr().out


def test_check_fails_with_a_diff_after_an_edit(tmp_path, capsys):
    out = tmp_path / "generated"
    shutil.copytree(GENERATED, out)
    path = out / "flexrail_model.py"
    path.write_text(path.read_text().replace("N_MODES = 1", "N_MODES = 2"))
    assert main(["generate", "--check", "--out", str(out)]) == 1
    captured = capsys.readouterr()
    assert "-N_MODES = 2" in captured.out and "+N_MODES = 1" in captured.out
    assert "differs" in captured.err


def test_generate_writes_the_same_bytes_as_committed(tmp_path, capsys):
    out = tmp_path / "g"
    assert main(["generate", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "8.5024 Hz" in text and "passive vehicle eigenvalues" in text
    new, committed = _snapshot(out), _snapshot(GENERATED)
    assert sorted(new) == sorted(committed)
    changed = [rel for rel in new if new[rel] != committed[rel] and rel != manifest.NAME]
    assert set(changed) <= {"c/flexrail_lqg.c", "c/flexrail_lqg.h", "c/example_main.c"}
    assert all(same_generated_file(rel, committed[rel], new[rel]) for rel in changed), changed
    # another BLAS: the manifest lists the controller's files as they are here, the rest
    # exactly as committed
    listed = {k: json.loads(v)["files"] for k, v in (("new", new[manifest.NAME]),
                                                     ("old", committed[manifest.NAME]))}
    assert {k: v for k, v in listed["new"].items() if k not in changed} == \
        {k: v for k, v in listed["old"].items() if k not in changed}


def test_generate_over_an_agreeing_controller_leaves_it_alone(tmp_path, capsys):
    """Regenerating on another machine does not rewrite a controller that agrees within
    1e-9 of each table's scale; one that differs by more is rewritten."""
    out = tmp_path / "generated"
    shutil.copytree(GENERATED, out)
    path = out / "c" / "flexrail_lqg.c"
    text = path.read_text()
    table = text.index("flexrail_lqg_Ad[")
    first = re.search(r"-?\d+\.\d+(e-?\d+)?", text[table:])
    scale = max(abs(float(v)) for v in re.findall(
        r"-?\d+\.\d+(?:e-?\d+)?", text[table:text.index("};", table)]))
    for shift, kept in ((1e-11, True), (1e-7, False)):
        value = float(first.group(0)) + shift * scale
        edited = text[:table + first.start()] + repr(value) + text[table + first.end():]
        path.write_text(edited)
        listed = out / manifest.NAME
        doc = json.loads(listed.read_text())
        doc["files"]["c/flexrail_lqg.c"] = manifest.sha256(path.read_bytes())
        listed.write_text(json.dumps(doc, indent=1) + "\n")
        assert main(["generate", "--out", str(out)]) == 0
        said = capsys.readouterr().out
        assert (path.read_text() == edited) is kept, shift
        assert ("were kept" in said) is kept
        assert main(["generate", "--check", "--out", str(out)]) == 0


def _write(tmp_path, text):
    p = tmp_path / "p.toml"
    p.write_text(text)
    return str(p)


def test_params_file_missing_parameter_and_wrong_type(tmp_path, capsys):
    full = (ROOT / "src/flexrail/presets/e6_shinkansen.toml").read_text()
    missing = _write(tmp_path, full.replace("Ks = 355900.0", ""))
    assert main(["generate", "--out", str(tmp_path / "g"), "--params", missing]) == 2
    assert "parameter 'Ks' is missing: must be a finite number in [1000, 1e+10] (N/m)" \
        in capsys.readouterr().err
    wrong = _write(tmp_path, full.replace("Ks = 355900.0", 'Ks = "stiff"'))
    assert main(["generate", "--out", str(tmp_path / "g"), "--params", wrong]) == 2
    assert "'Ks' = 'stiff'" in capsys.readouterr().err
    assert not (tmp_path / "g").exists()


def test_params_file_with_base_overrides_preset(tmp_path):
    from flexrail.params import load_parameters
    p = load_parameters(_write(tmp_path, 'base = "e6_shinkansen"\n[vehicle]\nKs = 400000.0\n'))
    assert p.vehicle["Ks"] == 400000.0 and p.vehicle["Mb"] == 26000.0


def test_console_script_version_and_module_entry():
    out = subprocess.run([sys.executable, "-m", "flexrail", "--version"], capture_output=True,
                         text=True, check=True)
    assert out.stdout.startswith("flexrail ")


def test_track_report_prints_delays_phase_errors_and_needed_order(capsys):
    assert main(["track-report"]) == 0
    out = capsys.readouterr().out
    assert "zeta2 = 30.000 ms" in out and "zeta3 = 210.000 ms" in out
    assert "order needed for 1 % on every output" in out
    assert main(["track-report", "--set", "speed_kmh=0"]) == 2
    assert "'speed_kmh' = 0.0" in capsys.readouterr().err


def test_check_tolerates_last_digit_changes_of_the_numerical_controller_only(tmp_path, capsys):
    """The controller's tables come from a numerical design: their last digits may move
    with the LAPACK build; --check accepts that, and nothing else."""
    import re
    out = tmp_path / "generated"
    shutil.copytree(GENERATED, out)
    path = out / "c" / "flexrail_lqg.c"
    text = path.read_text()

    def nudge(m, factor):
        return repr(float(m.group(0)) * factor)

    table = text.index("flexrail_lqg_Ad[")
    head, tail = text[:table], text[table:]
    tail = re.sub(r"-?\d+\.\d+(e-?\d+)?", lambda m: nudge(m, 1 + 1e-10), tail, count=5)
    path.write_text(head + tail.replace(text.split("design hash ")[1][:16], "0123456789abcdef"))
    # as if generated with another LAPACK: the manifest lists the file as it is on disk
    listed = out / manifest.NAME
    committed = listed.read_text()
    doc = json.loads(committed)
    doc["files"]["c/flexrail_lqg.c"] = manifest.sha256(path.read_bytes())
    listed.write_text(json.dumps(doc, indent=1) + "\n")
    assert main(["generate", "--check", "--out", str(out)]) == 0
    listed.write_text(committed)          # but a manifest that does not list it: changed
    assert main(["generate", "--check", "--out", str(out)]) == 1
    assert f"changed: {listed}" in capsys.readouterr().out
    path.write_text(head + re.sub(r"-?\d+\.\d+(e-?\d+)?", lambda m: nudge(m, 1.01),
                                  text[table:], count=1))
    assert main(["generate", "--check", "--out", str(out)]) == 1
    path.write_text(text.replace("flexrail_lqg_step", "flexrail_lqg_stepp", 1))
    assert main(["generate", "--check", "--out", str(out)]) == 1
    (out / "model.json").write_text((GENERATED / "model.json").read_text().replace("1", "2", 1))
    path.write_text(text)
    assert main(["generate", "--check", "--out", str(out)]) == 1
    capsys.readouterr()
