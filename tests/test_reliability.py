"""Issue 19: sweeps, controller files, sample times and FMUs under faults and misuse.

Each case: one line (progress lines, which start with "... ", aside), its exit status,
nothing merged, and nothing left running (psutil on the process tree)."""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import psutil
import pytest

from flexrail.cli import main

SPEC = """
[axes]
speed_kmh = [250.0, 330.0]
Ks = {relative = [0.8, 1.2], n = 2}
[random]
n = 3
seed = 7
Cs = {normal = [113000.0, 15000.0]}
"""


def said(err: str) -> list[str]:
    return [line for line in err.strip().splitlines() if not line.startswith("... ")]


def tree(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*"))
            if p.is_file()}


@pytest.fixture(scope="module")
def swept(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("rel")
    (tmp / "spec.toml").write_text(SPEC)
    out = tmp / "ref"
    assert main(["sweep", str(tmp / "spec.toml"), "--jobs", "2", "--out", str(out),
                 "--no-progress", "--no-figures"]) == 0
    return tmp / "spec.toml", out


def _edit_value(text: str) -> str:
    lines = text.splitlines(keepends=True)
    cells = lines[2].split(",")
    cells[5] = "hello"
    lines[2] = ",".join(cells)
    return "".join(lines)


def _renumber(text: str) -> str:
    lines = text.splitlines(keepends=True)
    a, b = lines[2].split(",", 1), lines[3].split(",", 1)
    lines[2], lines[3] = a[0] + "," + b[1], b[0] + "," + a[1]
    return "".join(lines)


def _foreign(text: str) -> str:
    head, rest = text.split("\n", 1)
    words = head.split()
    words[3] = "0123456789abcdef"
    return " ".join(words) + "\n" + rest


DAMAGE = {
    "a value replaced by text": lambda b: _edit_value(b.decode()).encode(),
    "a row renumbered": lambda b: _renumber(b.decode()).encode(),
    "truncated": lambda b: b[:len(b) // 2],
    "empty": lambda b: b"",
    "non-UTF-8": lambda b: b[:40] + b"\xff\xfe" + b[42:],
    "foreign": lambda b: _foreign(b.decode()).encode(),
}


@pytest.mark.parametrize("kind", sorted(DAMAGE))
def test_a_damaged_part_is_named_recomputed_or_refused_never_merged(swept, tmp_path, capsys,
                                                                     kind):
    spec, ref = swept
    out = tmp_path / "s"
    shutil.copytree(ref, out)
    (out / "results.csv").unlink()
    part = sorted((out / "parts").glob("*/points-*.csv"))[0]
    part.write_bytes(DAMAGE[kind](part.read_bytes()))
    before = tree(out)
    args = ["sweep", str(spec), "--jobs", "1", "--out", str(out), "--no-progress",
            "--no-figures", "--resume"]
    assert main(args + ["--strict-resume"]) == 2
    lines = said(capsys.readouterr().err)
    assert len(lines) == 1 and part.name in lines[0] and "refused" in lines[0], lines
    assert tree(out) == before                  # nothing used, nothing written
    assert main(args) == 0
    lines = said(capsys.readouterr().err)
    assert len(lines) == 1 and part.name in lines[0] and "recomputed" in lines[0], lines
    assert (out / "results.csv").read_bytes() == (ref / "results.csv").read_bytes()
    assert main(args) == 0                      # the part was replaced: nothing to say
    assert said(capsys.readouterr().err) == []


def test_a_damaged_fixed_controller_is_named_and_designed_again(swept, tmp_path, capsys):
    spec, ref = swept
    out = tmp_path / "s"
    shutil.copytree(ref, out)
    path = out / "fixed-controller.json"
    doc = json.loads(path.read_text())
    doc["continuous"]["A"][0][0] *= 1.5
    path.write_text(json.dumps(doc))
    args = ["sweep", str(spec), "--jobs", "1", "--out", str(out), "--no-progress",
            "--no-figures", "--resume"]
    assert main(args + ["--strict-resume"]) == 2
    assert "fixed-controller.json" in said(capsys.readouterr().err)[0]
    assert main(args) == 0
    lines = said(capsys.readouterr().err)
    assert len(lines) == 1 and "fixed-controller.json" in lines[0] and "designed again" in \
        lines[0]
    assert (out / "results.csv").read_bytes() == (ref / "results.csv").read_bytes()


def _flexrail(*args):
    return [sys.executable, "-m", "flexrail", *args]


def _gone(procs, timeout=10.0) -> list:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        alive = [p for p in procs if p.is_running() and p.status() != psutil.STATUS_ZOMBIE]
        if not alive:
            return []
        time.sleep(0.1)
    return alive


def _start_sweep(tmp_path, *extra):
    proc = subprocess.Popen(_flexrail("sweep", "robustness", "--out", str(tmp_path / "k"),
                                      "--no-progress", "--no-figures", *extra),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and not list((tmp_path / "k").glob("parts/*/*.csv")):
        time.sleep(0.05)
    return proc, psutil.Process(proc.pid).children(recursive=True)


def test_kill_9_of_the_sweep_leaves_no_process_behind(tmp_path):
    proc, kids = _start_sweep(tmp_path, "--jobs", "2")
    assert len(kids) >= 2
    proc.kill()
    proc.communicate(timeout=60)
    assert _gone(kids) == []


def test_a_killed_worker_is_one_line_naming_its_chunk_and_the_parts_stay(tmp_path):
    proc, kids = _start_sweep(tmp_path, "--jobs", "2")
    workers = [k for k in kids if "resource_tracker" not in " ".join(k.cmdline())]
    workers[0].kill()
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 2
    lines = said(err)
    assert len(lines) == 1 and "worker process died" in lines[0] and "chunk of points" in \
        lines[0] and "--resume" in lines[0], err
    assert list((tmp_path / "k").glob("parts/*/*.csv"))
    assert not (tmp_path / "k" / "results.csv").exists()
    assert _gone(kids) == []


@pytest.mark.parametrize("sig,code,word", [(signal.SIGINT, 130, "interrupted"),
                                           (signal.SIGTERM, 143, "terminated")])
def test_a_signal_on_dask_local_is_one_line(tmp_path, sig, code, word):
    pytest.importorskip("distributed")
    proc, kids = _start_sweep(tmp_path, "--dask", "local", "--workers", "2")
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == code and said(err) == [f"flexrail: {word}"], err
    assert _gone(kids) == []


def test_ctrl_c_to_the_process_group_while_pool_workers_start(tmp_path):
    """The terminal's Ctrl-C reaches every process of the group: the workers, even
    those still importing, print nothing."""
    for delay in (1.0, 1.8, 2.6):
        proc = subprocess.Popen(_flexrail("sweep", "robustness", "--out", str(tmp_path / "g"),
                                          "--jobs", "2", "--no-progress"),
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                start_new_session=True)
        time.sleep(delay)
        kids = psutil.Process(proc.pid).children(recursive=True)
        os.killpg(proc.pid, signal.SIGINT)
        _, err = proc.communicate(timeout=120)
        assert proc.returncode == 130 and said(err) == ["flexrail: interrupted"], err
        assert _gone(kids) == []
        shutil.rmtree(tmp_path / "g", ignore_errors=True)


def _marked(mark: str) -> list:
    """Every process on the machine that carries ``mark`` in its environment: a sweep and
    all it started (the environment is inherited), wherever it was re-parented."""
    found = []
    for proc in psutil.process_iter():
        try:
            if proc.environ().get("FLEXRAIL_TEST_TREE") == mark and \
                    proc.status() != psutil.STATUS_ZOMBIE:
                found.append(proc)
        except (psutil.NoSuchProcess, psutil.AccessDenied, psutil.ZombieProcess):
            pass
    return found


@pytest.mark.parametrize("sig,code,word,n", [(signal.SIGINT, 130, "interrupted", 4),
                                             (signal.SIGTERM, 143, "terminated", 2)])
def test_a_signal_to_the_process_group_of_a_dask_local_sweep_at_random_instants(
        tmp_path, sig, code, word, n):
    """A terminal's Ctrl-C (or a SIGTERM) reaches every process of the sweep's group, at
    a random instant: half of them while it imports, plans or starts the LocalCluster
    (scheduler, nannies, workers importing), half while it computes (after its first part
    is on disk).  Exactly one line, the exit status, no traceback from anyone, and no
    process of the sweep's left on the machine."""
    pytest.importorskip("distributed")
    import random
    import uuid
    rng = random.Random(f"2026-dask-group-{int(sig)}")
    (tmp_path / "spec.toml").write_text(SPEC.replace("n = 3", "n = 50"))   # 200 points
    for k in range(n):
        computing = k % 2 == 1
        delay = rng.uniform(0.0, 1.5) if computing else rng.uniform(0.2, 8.0)
        out, mark = tmp_path / f"d{k}", uuid.uuid4().hex
        proc = subprocess.Popen(_flexrail("sweep", str(tmp_path / "spec.toml"), "--out",
                                          str(out), "--dask", "local", "--workers", "2",
                                          "--no-progress"),
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                start_new_session=True,
                                env=dict(os.environ, FLEXRAIL_TEST_TREE=mark))
        deadline = time.monotonic() + 120
        while computing and not list(out.glob("parts/*/*.csv")) and proc.poll() is None \
                and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(delay)
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, sig)
        _, err = proc.communicate(timeout=120)
        left = _gone(_marked(mark))
        for p in left:                          # not to spoil the next test
            with contextlib.suppress(psutil.NoSuchProcess):
                p.kill()
        print(f"{'computing' if computing else 'starting'} + {delay:.2f} s: exit "
              f"{proc.returncode}, {len(list(out.glob('parts/*/*.csv')))} parts")
        if proc.returncode == 0:                # it finished before the signal came
            continue
        assert proc.returncode == code and said(err) == [f"flexrail: {word}"], (delay, err)
        assert "Traceback" not in err and "distributed" not in err, (delay, err)
        assert left == [], (delay, [p.cmdline() for p in left])


@pytest.mark.parametrize("became", [ImportError("initialization failed"),
                                    OSError(4, "Interrupted system call"),
                                    RuntimeError("a library's own error")])
@pytest.mark.parametrize("sig,code,word", [(signal.SIGINT, 130, "interrupted"),
                                           (signal.SIGTERM, 143, "terminated")])
def test_a_signal_that_a_library_turns_into_another_error_is_still_its_one_line(
        monkeypatch, capsys, became, sig, code, word):
    """An extension module that gets the interrupt while it initialises raises
    "ImportError: initialization failed" (seen with scipy.optimize's HiGHS under Ctrl-C);
    whatever the signal became, the user sees the signal's one line and status."""
    import flexrail.cli as cli
    saved = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}

    def command(args):
        try:
            os.kill(os.getpid(), sig)
            time.sleep(5)                       # the handler raises here
        except KeyboardInterrupt:
            raise became from None
        return 0
    monkeypatch.setitem(cli.COMMANDS, "sweep", command)
    try:
        assert main(["sweep", "robustness"]) == code
    finally:
        for s, handler in saved.items():
            signal.signal(s, handler)
    assert capsys.readouterr().err == f"flexrail: {word}\n"


CONTROLLERS = {
    "ragged": lambda d: d["continuous"].__setitem__("A", [[0.0, 1.0], [1.0]]),
    "non-numeric": lambda d: d["continuous"]["B"][0].__setitem__(0, "x"),
    "wrong dimensions": lambda d: d["continuous"].__setitem__("C", [[1.0]]),
    "non-finite": lambda d: d["continuous"]["D"][0].__setitem__(0, float("nan")),
    "a boolean": lambda d: d["continuous"]["A"][0].__setitem__(0, True),
}


@pytest.mark.parametrize("kind", sorted(CONTROLLERS))
def test_a_bad_controller_file_is_one_line(tmp_path, capsys, kind):
    doc = {"format": "flexrail-controller/1", "sensors": ["a", "b"], "actuators": ["u"],
           "continuous": {"A": [[0.0, 1.0], [-1.0, -1.0]], "B": [[1.0, 0.0], [0.0, 1.0]],
                          "C": [[1.0, 0.0]], "D": [[0.0, 0.0]]}}
    CONTROLLERS[kind](doc)
    (tmp_path / "c.json").write_text(json.dumps(doc))
    (tmp_path / "s.toml").write_text('[compute]\nfixed = "c.json"\n')
    assert main(["sweep", str(tmp_path / "s.toml"), "--out", str(tmp_path / "o")]) == 2
    lines = said(capsys.readouterr().err)
    assert len(lines) == 1 and "compute.fixed" in lines[0], lines
    assert not (tmp_path / "o").exists()


MISUSE = [
    (["--dask", "tls://127.0.0.1:8786"], "TLS"),
    (["--dask", "ucx://127.0.0.1:8786"], "ucx://"),
    (["--dask", "local", "--workers", "0"], "--workers"),
    (["--dask", "local", "--workers", "-1"], "--workers"),
    (["--jobs", "0"], "--jobs"),
    (["--strict-resume"], "--strict-resume"),
]


@pytest.mark.parametrize("extra,needle", MISUSE, ids=[" ".join(m[0]) for m in MISUSE])
def test_sweep_misuse_is_one_line(tmp_path, capsys, extra, needle):
    (tmp_path / "s.toml").write_text("[axes]\nspeed_kmh = [300.0]\n")
    assert main(["sweep", str(tmp_path / "s.toml"), "--out", str(tmp_path / "o"),
                 "--no-progress", *extra]) == 2
    lines = said(capsys.readouterr().err)
    assert len(lines) == 1 and needle in lines[0], lines
    assert not (tmp_path / "o").exists()


TOML = {
    "5000 digits": ("x = " + "1" * 5000, "longer than"),
    "beyond float": ("x = 1e400", "beyond the range"),
    "nested 100 000 deep": ("x = " + "[" * 100000 + "]" * 100000, "nested deeper"),
}


@pytest.mark.parametrize("kind", sorted(TOML))
def test_toml_numbers_and_nesting_beyond_reason_name_the_key(tmp_path, capsys, kind):
    value, needle = TOML[kind]
    (tmp_path / "p.toml").write_text('base = "e6_shinkansen"\n[vehicle]\n'
                                     + value.replace("x =", "Ks =") + "\n")
    assert main(["track-report", "--params", str(tmp_path / "p.toml")]) == 2
    lines = said(capsys.readouterr().err)
    assert len(lines) == 1 and "vehicle.Ks" in lines[0] and needle in lines[0]
    assert len(lines[0]) < 400
    (tmp_path / "s.toml").write_text("[axes]\n" + value.replace("x =", "Ks =") + "\n")
    assert main(["sweep", str(tmp_path / "s.toml"), "--out", str(tmp_path / "o")]) == 2
    lines = said(capsys.readouterr().err)
    assert len(lines) == 1 and "axes.Ks" in lines[0] and needle in lines[0]


def test_an_inf_literal_and_numbers_in_strings_and_comments_are_fine(tmp_path):
    from flexrail.params.toml_file import loads_limited
    assert loads_limited('a = inf # 1e999\nb = "1e999"\nc = [[1, 2], [3, 4]]\n', "t") == {
        "a": float("inf"), "b": "1e999", "c": [[1, 2], [3, 4]]}


def test_export_controller_refuses_a_sample_time_it_cannot_stand_by(tmp_path, capsys):
    out, js = tmp_path / "c", tmp_path / "c.json"
    assert main(["export-controller", "--dt", "0.002", "--out", str(out), "--json",
                 str(js)]) == 2
    lines = said(capsys.readouterr().err)
    assert len(lines) == 1 and "refused" in lines[0] and "--force" in lines[0]
    assert not out.exists() and not js.exists()
    assert main(["export-controller", "--dt", "0.002", "--json", str(js), "--force"]) == 0
    doc = json.loads(js.read_text())
    # the LQG/LTR at 2 ms is stable but 1.9 / 3.3 points short of the continuous design
    assert "misses the stated accuracy" in doc["design"]["warning"]


@pytest.mark.parametrize("dt", ["5e-324", "1e-9"])
def test_a_tiny_sample_time_is_one_line_without_warnings(tmp_path, capsys, dt):
    assert main(["export-controller", "--dt", dt, "--out", str(tmp_path / "c")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--dt" in err and "Warning" not in err


def test_a_big_sweep_prints_its_plan_at_once_in_bounded_memory(tmp_path):
    (tmp_path / "big.toml").write_text(
        "[axes]\nspeed_kmh = {range = [200.0, 320.0], n = 10}\n[random]\nn = 1000000\n"
        "seed = 1\nKp = {normal = [2.37e6, 2.0e5]}\nCs = {uniform = [1e5, 1.2e5]}\n"
        "Ks = {lognormal = [3.5e5, 0.1]}\n")
    t0 = time.monotonic()
    proc = subprocess.Popen(_flexrail("sweep", str(tmp_path / "big.toml"), "--out",
                                      str(tmp_path / "o"), "--jobs", "2", "--no-progress"),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    first = proc.stderr.readline()
    took = time.monotonic() - t0
    assert first.startswith("... plan: 10000000 points in about ") and "chunks" in first
    assert took < 2.0 + 1.0, took       # 2 s, and 1 s for a loaded test machine
    peak = 0
    while not list((tmp_path / "o").glob("parts/*/*.csv")) and proc.poll() is None:
        tree_ = [psutil.Process(proc.pid)] + psutil.Process(proc.pid).children(recursive=True)
        peak = max(peak, sum(p.memory_info().rss for p in tree_ if p.is_running()))
        time.sleep(0.2)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130 and said(err) == ["flexrail: interrupted"], err
    assert peak < 500e6 + 2 * 250e6, peak     # parent within 500 MB, two workers beside it


def test_an_invalid_point_of_a_big_sweep_names_its_index(tmp_path, capsys, monkeypatch):
    import flexrail.runtime.sweep.run as run
    monkeypatch.setattr(run, "UPFRONT_POINTS", 0)        # as if it were 1e7 points
    (tmp_path / "s.toml").write_text("[axes]\nL = [24.5, 16.0]\n")
    assert main(["sweep", str(tmp_path / "s.toml"), "--out", str(tmp_path / "o"),
                 "--jobs", "1", "--no-progress"]) == 2
    lines = said(capsys.readouterr().err)
    assert len(lines) == 1 and "sweep point 1 (L=16)" in lines[0] and "Lb" in lines[0], lines
    assert not (tmp_path / "o" / "results.csv").exists()


def test_the_co_simulation_sub_step_follows_the_fastest_mode():
    from flexrail.fmu_export import ACCURACY, MAX_STEP, integrator, rk4_error
    from flexrail.params import load_parameters
    from flexrail.runtime.model import load_model, systems
    model = load_model()
    for sets in ([], ["It=5"], ["It=1"], ["Kp=1e10"], ["It=1", "Kp=1e10"]):
        A = systems(model, load_parameters(None, sets)).vehicle["A"]
        step = integrator(A)["max_step"]
        assert step <= MAX_STEP and rk4_error(A, step)[2] <= ACCURACY, sets
    assert integrator(systems(model, load_parameters()).vehicle["A"])["max_step"] == MAX_STEP


def test_a_stiff_fmu_at_it_5_co_simulates_as_the_exact_solution(tmp_path):
    """The issue's case: It = 5, a 1 kN step on the command u1 (behind the preset's 20 Hz
    actuators); Co-Simulation (its chosen sub-step) against the exact zero-order hold of
    the same model, the actuators composed by hand (reference.actuated)."""
    fmpy = pytest.importorskip("fmpy")
    import control
    from reference import actuated

    from flexrail.derive.model import build_model
    from flexrail.emit import fmu as fmu_emit
    from flexrail.fmu_export import build_binary, trees_from_context
    from flexrail.params import load_parameters
    from flexrail.runtime.model import load_model, systems
    params = load_parameters(None, ["It=5"])
    ctx = build_model(params).to_context()
    [(ident, files)] = trees_from_context(ctx, params, ("vehicle",), "both", 1e-3).items()
    so = build_binary(ident, files)
    path = tmp_path / f"{ident}.fmu"
    path.write_bytes(fmu_emit.archive({**files, f"binaries/linux64/{ident}.so": so}))
    dt, t_end = 1e-3, 0.2
    t = np.round(np.arange(0.0, t_end + 0.5 * dt, dt), 12)
    table = np.zeros(len(t), dtype=[("time", float), ("u1", float)])
    table["time"], table["u1"] = t, 1e3
    outs = ["az_center", "pitch_acc", "travel_front"]
    res = fmpy.simulate_fmu(str(path), fmi_type="CoSimulation", stop_time=t_end,
                            output_interval=dt, input=table, output=outs)
    v = actuated(systems(load_model(), params).exact_vehicle(), params.actuator_bandwidth_hz)
    B = np.hstack([v.B1, v.B2, v.B3])
    sysv = control.StateSpace(v.A, B, v.C2, np.hstack([np.zeros((v.C2.shape[0], 8)), v.D]))
    assert np.abs(np.linalg.eigvals(v.A)).max() > 1e4      # stiff: It = 5 alone
    U = np.zeros((10, len(t)))
    U[8] = 1e3
    ref = control.forced_response(control.sample_system(sysv, dt, "zoh"), t, U).outputs
    for k, o in enumerate(outs):
        assert np.all(np.isfinite(res[o]))
        err = np.abs(res[o] - ref[k][:len(res)]).max() / np.abs(ref[k]).max()
        assert err < 1e-5, (o, err)


def test_export_fmu_refuses_a_model_too_stiff_naming_the_parameter(tmp_path, capsys,
                                                                   monkeypatch):
    import flexrail.fmu_export as fe
    monkeypatch.setattr(fe, "MIN_STEP", 1e-6)      # as if It = 1 were beyond reason
    assert main(["export-fmu", "--what", "vehicle", "--set", "It=1", "--sources-only",
                 "--out", str(tmp_path / "f")]) == 2
    lines = said(capsys.readouterr().err)
    assert len(lines) == 1 and "'It = 1'" in lines[0] and "sub-step of" in lines[0], lines
    assert not (tmp_path / "f").exists()
