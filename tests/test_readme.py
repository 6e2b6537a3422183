"""README.md followed literally: its shell blocks run, its C compiles, its TOML loads, the
paths it names exist, and the figures it quotes beside a command are that command's.

Every fenced ``sh`` block runs in a temporary folder holding a copy of ``generated/`` (the
installed ``flexrail`` on PATH), except those the README marks slow (``readme-test: slow``
in the comment line above the block): their ``flexrail`` commands are parsed by flexrail's
own command-line parser and the files they name must exist.  ``console`` blocks are
commands with their exact output.
"""

from __future__ import annotations

import os
import re
import shlex
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from cbuild import GCC
from conftest import ROOT

README = (ROOT / "README.md").read_text()
FENCE = re.compile(r"^( *)```(\w*)\n(.*?)^\1```", re.S | re.M)
BASES = [ROOT, ROOT / "src" / "flexrail", ROOT / "src" / "flexrail" / "derive",
         ROOT / "src" / "flexrail" / "emit", ROOT / "src" / "flexrail" / "emit" / "fmi",
         ROOT / "src" / "flexrail" / "runtime",
         ROOT / "generated", ROOT / "generated" / "c"]


def blocks(kind: str) -> list[tuple[str, bool]]:
    """(text, slow) of every fenced block of ``kind``."""
    out = []
    for m in FENCE.finditer(README):
        if m.group(2) == kind:
            before = README[:m.start()].rstrip("\n").rsplit("\n", 1)[-1]
            text = textwrap.dedent(m.group(3)) if m.group(1) else m.group(3)
            out.append((text, "readme-test: slow" in before))
    return out


def row(output: str, name: str) -> str:
    """The first line of ``output`` that starts with ``name``."""
    for line in output.splitlines():
        if line.split() and line.split()[0] == name:
            return line
    raise AssertionError(f"no line {name!r} in the output")


def percent(text: str) -> float:
    return float(text.replace("−", "-").replace(" %", "").replace("%", ""))


@pytest.fixture(scope="module")
def copy(tmp_path_factory) -> Path:
    """A temporary folder that holds what the README's commands expect: generated/."""
    folder = tmp_path_factory.mktemp("readme")
    shutil.copytree(ROOT / "generated", folder / "generated",
                    ignore=shutil.ignore_patterns("__pycache__"))
    return folder


def sh(command: str, cwd: Path) -> subprocess.CompletedProcess:
    env = dict(os.environ, MPLBACKEND="Agg",
               PATH=f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}")
    return subprocess.run(["bash", "-euo", "pipefail", "-c", command], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=600)


@pytest.fixture(scope="module")
def default_run() -> str:
    """What the README's first command prints (without writing the figures)."""
    first = FENCE.search(README).group(3).splitlines()[0]
    command = first.split("&&", 1)[1].strip()
    assert command == "flexrail run"
    out = sh(command + " --no-figures", ROOT)
    assert out.returncode == 0, out.stderr
    return out.stdout


@pytest.fixture(scope="module")
def ran(copy) -> dict[str, str]:
    """Each runnable shell block, run in order in the copy: {block text: stdout}."""
    if not GCC or not shutil.which("make"):
        pytest.fail("the README's build lines need gcc and make")
    out = {}
    for text, slow in blocks("sh"):
        if slow or ("cmake" in text and not shutil.which("cmake")):
            continue          # (without cmake, the test of the builds says so)
        proc = sh(text, copy)
        assert proc.returncode == 0, f"README block failed:\n{text}\n{proc.stderr[-3000:]}"
        out[text] = proc.stdout
    return out


def test_the_first_block_is_install_and_run_then_install_tests_and_pytest():
    first = FENCE.search(README)
    assert README.startswith("```\n") and first.group(2) == ""
    assert first.group(3).splitlines() == ['pip install . && flexrail run',
                                           'pip install ".[test]" && pytest']


def test_every_runnable_shell_block_succeeds_and_builds(ran, copy):
    assert len(ran) >= 3
    assert (copy / "generated" / "c" / "example").is_file()
    assert (copy / "mymodel" / "flexrail-manifest.json").is_file()
    example = next(out for text, out in ran.items() if "generated/c/example" in text)
    assert "az_center" in example
    if not shutil.which("cmake"):
        pytest.skip("no cmake here: the README's cmake lines were not run")
    assert (copy / "cmake-build" / "example").is_file()


def test_the_c_snippet_compiles_against_the_generated_library_and_runs(ran, copy):
    [(code, _)] = blocks("c")
    command = re.match(r"/\* (cc .*?) \*/", code).group(1)
    (copy / "my_sim.c").write_text(code)
    build = sh(command.replace("cc ", f"{GCC} -Wall -Wextra -Werror -pedantic ", 1), copy)
    assert build.returncode == 0, build.stderr
    run = sh("./a.out", copy)
    assert run.returncode == 0, run.stderr
    assert re.fullmatch(r"xdot\[0\] = \S+, fdot\[0\] = \S+\n", run.stdout)


def test_the_toml_example_loads(tmp_path):
    from flexrail.params import load_parameters
    [(text, _)] = blocks("toml")
    (tmp_path / "p.toml").write_text(text)
    p = load_parameters(tmp_path / "p.toml")
    assert p.vehicle["Ks"] == 400000.0 and p.speed_kmh == pytest.approx(250.0)


def test_the_console_examples_print_exactly_what_is_shown(copy):
    [(text, _)] = blocks("console")
    lines = text.splitlines()
    commands = [i for i, line in enumerate(lines) if line.startswith("$ ")]
    assert len(commands) >= 2
    for i, j in zip(commands, commands[1:] + [len(lines)]):
        proc = sh(lines[i][2:], copy)
        assert (proc.stdout + proc.stderr).splitlines() == lines[i + 1:j]
        assert proc.returncode == 2


def test_slow_blocks_parse_and_name_existing_files():
    from flexrail.cli import _parser
    slow = [text for text, is_slow in blocks("sh") if is_slow]
    assert slow
    for text in slow:
        for line in text.splitlines():
            for part in line.split("#")[0].split(";"):
                words = shlex.split(part)
                if not words:
                    continue
                if words[0] == "flexrail":
                    _parser().parse_args(words[1:])        # SystemExit on a wrong option
                elif words[0] == "python":
                    assert (ROOT / words[1]).is_file(), words[1]
                else:
                    assert words[0] in ("pip", "pytest"), words


def _table3(out: str) -> dict[str, list[str]]:
    """Table III of a run: output -> its cells (RMS passive, LQG, skyhook, % LQG, % skyhook)."""
    body = out.split("Table III", 1)[1].split("Table IV", 1)[0]
    return {name: row(body, name).split("|")[0].split()[2:]
            for name in ("az_center", "pitch_acc", "travel_front", "travel_rear", "az_front",
                         "az_rear")}


def _forces(out: str, case: int) -> list[float]:
    """RMS forces of the first (LQG, case 0) or the last controller (skyhook, case -1) of
    Table IV (its columns: the RMS of each controller, then the LQG's maximum)."""
    body = out.split("Table IV", 1)[1]
    out_ = []
    for u in ("u1", "u2"):
        values = row(body, u).split("|")[0].split()[1::2]
        out_.append(float(values[:-1][case]))
    return out_


def test_the_default_figures_quoted_are_those_of_flexrail_run(default_run):
    """The README's exact-plant table is Table III and IV of `flexrail run`."""
    t3 = _table3(default_run)
    table = {k: v for k, v in re.findall(r"^\| (.+?) \| (.+? \| .+?) \| .+? \|$", README, re.M)}
    def cells(key):
        return [c.strip() for c in table[key].split("|")]
    ncases = (len(next(iter(t3.values()))) + 1) // 2     # passive + controllers, then %
    lqg = {n: percent(v[ncases]) for n, v in t3.items()}
    sky = {n: percent(v[-1]) for n, v in t3.items()}
    assert cells("`az_center` RMS reduction ≥ 60 %") == [f"{lqg['az_center']:.1f} %",
                                                         f"{sky['az_center']:.1f} %"]
    assert cells("`pitch_acc` RMS reduction ≥ 50 %") == [f"{lqg['pitch_acc']:.1f} %",
                                                         f"{sky['pitch_acc']:.1f} %"]
    assert cells("each suspension travel ≤ 10 % above passive") == [
        f"+{-lqg['travel_front']:.1f} % front, +{-lqg['travel_rear']:.1f} % rear",
        f"+{-sky['travel_front']:.1f} %, +{-sky['travel_rear']:.1f} %"]
    assert cells("accelerations above the bogies no worse than passive") == [
        f"−{lqg['az_front']:.1f} %, −{lqg['az_rear']:.1f} %",
        f"−{sky['az_front']:.1f} %, −{sky['az_rear']:.1f} %"]
    (u1, u2), (s1, s2) = _forces(default_run, 0), _forces(default_run, -1)
    assert cells("actuator RMS within Table IV (7.9 kN, 19.1 kN)") == [
        f"{u1 / 1000:.1f} kN, {u2 / 1000:.1f} kN", f"{s1 / 1000:.1f} kN, {s2 / 1000:.1f} kN"]
    assert "| 300 | " + f"{lqg['az_center']:.1f} % / {lqg['pitch_acc']:.1f} % | met |" in README


def test_the_claim_about_a_smaller_R_is_what_the_run_prints(ran, default_run):
    [(text, out)] = [(t, o) for t, o in ran.items() if "lqg.R1=" in t]
    m = re.search(r"from (\d+) N and (\d+) N to (\d+) N and (\d+) N", README)
    got = [f"{v:.0f}" for v in _forces(default_run, 0) + _forces(out, 0)]
    assert got == list(m.groups())
    m = re.search(r"\(([\d.]+) m/s² against the default's ([\d.]+) m/s²\)", README)
    assert [_table3(out)["az_center"][1], _table3(default_run)["az_center"][1]] == list(m.groups())
    m = re.search(r"`travel_front` \+([\d.]+) % over passive\)", README)
    cells = _table3(out)["travel_front"]
    assert percent(cells[(len(cells) + 1) // 2]) == -float(m.group(1))


def test_every_path_the_readme_names_exists():
    made = {"mymodel", "model12", "m12", "cmake-build", "results", "mine", "controller", "fmu",
            "generated/c/example", "flexrail_lqg.h/.c",     # made by the commands; a pair
            "flexrail_lqg_schedule.h/.c",
            "fmu_config.h", "fmu_model.c", "flexrail_vehicle.fmu", "flexrail_complete.fmu",
            "flexrail_lqg.fmu", "modelDescription.xml", "sources", "binaries",
            "documentation",      # inside an exported FMU
            "fixed-controller.json"}     # written by `flexrail sweep`
    names = set(re.findall(r"`(\.{0,2}/?[\w./-]+/[\w./-]*|[\w-]+\.(?:py|toml|json|md|c|h))`",
                           README))
    checked = 0
    for name in sorted(names):
        first = name.strip("./").split("/")[0]
        if first in made or name in made or "*" in name or re.fullmatch(r"flexrail-\w+/\d+", name):
            continue
        assert any((base / name).exists() for base in BASES), name
        checked += 1
    assert checked >= 10


def test_the_cost_of_the_pade_delays_quoted_is_what_track_report_prints():
    out = sh("flexrail track-report", ROOT)
    assert out.returncode == 0, out.stderr
    report = {line.split()[-7]: line.split()[-6:-2] for line in out.stdout.splitlines()
              if re.match(r"^\s*\*?\s+order \d+ ", line)}
    table = README.split("| Padé order |", 1)[1].split("\n\n", 1)[0]
    rows = re.findall(r"^\| \**(\d+)[^|]*\| (.+) \|$", table, re.M)
    assert [r[0] for r in rows] == ["1", "2", "4", "6", "12"]
    tail = re.search(r"orders (\d+)-(\d+): at most ([\d.]+) %", out.stdout).groups()
    assert f"| {tail[0]}–{tail[1]} | within {float(tail[2]):.1f} % on every output |" in table
    for order, cells in rows[:-1]:
        quoted = [float(c.strip(" *%").replace("−", "-")) for c in cells.split("|")]
        assert quoted == [round(float(v), 1) + 0.0 for v in report[order]], order
    m = re.search(r"order needed for 1 % on every output: (\d+)", out.stdout)
    assert f"every output is within 1 % from order {m.group(1)} on" in README
    phase = re.search(r"^ \*    2\s+(\S+)\s+(\S+)\s+(\S+)$", out.stdout, re.M).groups()
    assert (f"approximant is {abs(float(phase[0])):.1f}° off" in README
            and f"but {abs(float(phase[1])):.0f}° and {abs(float(phase[2])):.0f}°" in README)


def test_the_refusals_the_readme_promises_are_made(tmp_path):
    """"from 2 ms on ... `export-controller` refuses (one line, exit 2, nothing written;
    `--force` writes it anyway, the warning in the `design` block)", and a shorter one is
    written: each promise run."""
    import json
    m = re.search(r"from (\d+) ms on the discrete controller falls more than 1 point", README)
    assert m, "the README's refusal promise moved: update this test with it"
    dt = f"{int(m.group(1)) / 1000:g}"
    refused = sh(f"flexrail export-controller --dt {dt} --json r.json --out r", tmp_path)
    assert refused.returncode == 2 and refused.stderr.count("\n") == 1
    assert "refused" in refused.stderr and not list(tmp_path.iterdir())
    forced = sh(f"flexrail export-controller --dt {dt} --json r.json --force", tmp_path)
    assert forced.returncode == 0, forced.stderr
    assert "warning" in json.loads((tmp_path / "r.json").read_text())["design"]
    shorter = sh("flexrail export-controller --dt 0.001 --json s.json", tmp_path)
    assert shorter.returncode == 0 and "warning" not in json.loads(
        (tmp_path / "s.json").read_text())["design"]
    assert "`--strict-resume` refuses instead and writes nothing" in README
    assert "is refused in one line naming the parameter and the step" in README


def test_the_fmu_actuator_limits_the_readme_quotes_are_what_export_fmu_does(tmp_path):
    """"the schema's fastest actuator, 1e5 Hz, is refused so, naming actuator_bandwidth_hz
    and the fastest one that exports with Co-Simulation (N Hz)", and the default export's
    Co-Simulation range of the bandwidth parameter ("165 Hz for the default export")."""
    import zipfile
    m = re.search(r"exports with Co-Simulation \((\d+) Hz\)", README)
    d = re.search(r"keeping its stated accuracy \((\d+) Hz for the default export", README)
    assert m and d, "the README's FMU actuator promises moved: update this test with them"
    refused = sh("flexrail export-fmu --what vehicle --sources-only --set "
                 "actuator_bandwidth_hz=100000 --out f", tmp_path)
    lines = [s for s in refused.stderr.splitlines() if not s.startswith("...")]
    assert refused.returncode == 2 and len(lines) == 1, refused.stderr
    assert "'actuator_bandwidth_hz' = 100000.0" in lines[0]
    assert f"at most {m.group(1)} Hz" in lines[0] and not (tmp_path / "f").exists()
    made = sh("flexrail export-fmu --what vehicle --sources-only --out g", tmp_path)
    assert made.returncode == 0, made.stderr
    with zipfile.ZipFile(tmp_path / "g" / "flexrail_vehicle.fmu") as zf:
        md = zf.read("modelDescription.xml").decode()
    assert re.search(r'name="actuator_bandwidth_hz"[^>]*>\s*<Real [^>]*max="'
                     + re.escape(f"{float(d.group(1))!r}") + '"', md)
