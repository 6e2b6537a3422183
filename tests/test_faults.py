"""Fault injection: kill -9 at seeded random instants, Ctrl-C, a closed pipe.

After every kill the model folder loads or is refused in one line, each file in it is
the old or the new version, a sibling folder holding a symlink, a hard link and a FIFO
is untouched, and the next run succeeds and leaves no temporary file (DESIGN.md "Writing
files").  Most kills land in the writing itself: a child process writes two different
model outputs (the committed ``generated/`` and a Padé-1 model without controller, so
stale files are removed too) with each write, replace and unlink slowed by 5 ms; four
more kill the real ``flexrail generate`` and ``flexrail run`` at random instants.
"""

from __future__ import annotations

import hashlib
import json
import os
import random
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path

import pytest

from conftest import ROOT, generated, sibling_with_links
from flexrail import manifest
from flexrail.errors import ModelError

GENERATED = ROOT / "generated"
SEED = 2026

CHILD = r"""
import json, os, sys, time
real = {n: getattr(os, n) for n in ("write", "replace", "unlink")}
def slow(name):
    def f(*a, **k):
        time.sleep(0.005)
        return real[name](*a, **k)
    return f
for n in real:
    setattr(os, n, slow(n))
from flexrail.emit import write, write_file
job = json.load(open(sys.argv[1]))
print("go", flush=True)
if job["kind"] == "model":
    write(job["files"], job["out"])
else:          # what `flexrail run` writes: the figures, then the results file
    write({k: v.encode("latin-1") for k, v in job["files"].items()}, job["out"])
    write_file(job["json"], job["doc"])
"""


def folder_files(folder: Path) -> dict[str, str]:
    return {str(p.relative_to(folder)): p.read_text() for p in sorted(folder.rglob("*"))
            if p.is_file() and "__pycache__" not in p.parts}


def checksums(folder: Path) -> dict[str, tuple]:
    out = {}
    for p in sorted(folder.rglob("*")):
        st = os.lstat(p)
        data = (os.readlink(p) if stat.S_ISLNK(st.st_mode) else
                hashlib.sha256(p.read_bytes()).hexdigest() if stat.S_ISREG(st.st_mode) else "")
        out[p.name] = (stat.S_IFMT(st.st_mode), st.st_ino, st.st_nlink, st.st_size, data)
    return out


@pytest.fixture
def sibling(tmp_path):
    d = sibling_with_links(tmp_path)
    (tmp_path / "outside.txt").write_text("outside\n")
    os.symlink(tmp_path / "outside.txt", d / "abs_link")
    return d


def old_or_new(rel: str, text: str, versions: dict[str, set[str]]) -> bool:
    """The file is one of its two versions; the manifest may also be the writer's record
    that a write is under way (it lists every file of both)."""
    if text in versions[rel]:
        return True
    if rel != manifest.NAME:
        return False
    record = manifest.parse(text, rel)
    return not record.complete and set(record.files) == set(versions) - {manifest.NAME}


def temporaries(folder: Path) -> list[Path]:
    return [p for p in folder.rglob(manifest.TEMP_PREFIX + "*")]


def loads_or_refused_in_one_line(folder: Path) -> str:
    from flexrail.runtime.model import load_model
    try:
        model = load_model(folder)
    except ModelError as exc:
        assert "\n" not in str(exc) and str(folder) in str(exc)
        return "refused"
    return model.content_hash


def run_child(job: dict, path: Path, kill_after: float | None) -> float:
    path.write_text(json.dumps(job))
    env = dict(os.environ, PYTHONHASHSEED="0")
    proc = subprocess.Popen([sys.executable, "-c", CHILD, str(path)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, env=env, text=True)
    assert proc.stdout.readline() == "go\n"
    t0 = time.perf_counter()
    if kill_after is not None:
        time.sleep(kill_after)
        proc.send_signal(signal.SIGKILL)
    _, err = proc.communicate(timeout=60)
    if kill_after is None:
        assert proc.returncode == 0, err
    return time.perf_counter() - t0


def test_kill_9_while_writing_a_model_folder(tmp_path, sibling):
    """16 kills during the writing of alternating outputs, each checked."""
    old = folder_files(GENERATED)
    new = generated(1, 1)[2]
    assert set(old) != set(new)                       # new has no controller: stale files
    out = tmp_path / "model"
    versions = {rel: {old.get(rel), new.get(rel)} - {None} for rel in set(old) | set(new)}
    rng = random.Random(SEED)
    before = checksums(sibling)
    run_child({"kind": "model", "files": old, "out": str(out)}, tmp_path / "j.json", None)
    duration = run_child({"kind": "model", "files": new, "out": str(out)},
                         tmp_path / "j.json", None)
    outcomes = []
    for k in range(16):
        files = (old, new)[k % 2]
        run_child({"kind": "model", "files": files, "out": str(out)}, tmp_path / "j.json",
                  rng.uniform(0.0, 1.1 * duration))
        now = folder_files(out)
        for rel, text in now.items():
            if not rel.startswith(".") and "/." not in rel:
                assert old_or_new(rel, text, versions), f"kill {k}: {rel} is neither old nor new"
        for rel in set(old) & set(new):          # in both: never missing, not even briefly
            assert rel in now, f"kill {k}: {rel} is missing"
        outcomes.append(loads_or_refused_in_one_line(out))
        assert checksums(sibling) == before
    assert "refused" in outcomes and len(set(outcomes)) >= 2, outcomes   # kills hit writing
    run_child({"kind": "model", "files": new, "out": str(out)}, tmp_path / "j.json", None)
    assert temporaries(out) == [] and folder_files(out) == new
    assert loads_or_refused_in_one_line(out) == json.loads(new["model.json"])[
        "generator"]["content_hash"]
    assert checksums(sibling) == before


def test_kill_9_while_writing_the_results_of_run(tmp_path, sibling):
    """4 kills while the figures and the results file are written: each old or new."""
    out, result = tmp_path / "results", tmp_path / "r.json"
    jobs = [{"kind": "run", "out": str(out), "json": str(result),
             "files": {f"fig{i}.png": chr(65 + v) * 20000 for i in range(4)},
             "doc": json.dumps({"v": v})} for v in range(2)]
    rng = random.Random(SEED + 1)
    before = checksums(sibling)
    duration = run_child(jobs[0], tmp_path / "j.json", None)
    for k in range(4):
        run_child(jobs[(k + 1) % 2], tmp_path / "j.json", rng.uniform(0.0, 1.1 * duration))
        for p in out.glob("fig*.png"):
            assert p.read_text() in ("A" * 20000, "B" * 20000)
        if result.exists():
            assert json.loads(result.read_text())["v"] in (0, 1)
        assert checksums(sibling) == before
    run_child(jobs[1], tmp_path / "j.json", None)
    assert temporaries(out) == [] and not list(tmp_path.glob(manifest.TEMP_PREFIX + "*"))
    assert json.loads(result.read_text()) == {"v": 1}


def flexrail(*args: str) -> list[str]:
    return [sys.executable, "-m", "flexrail", *args]


def test_kill_9_of_the_real_commands_at_random_instants(tmp_path, sibling):
    """flexrail generate over another model, and flexrail run, killed twice each at
    random instants of their life; then each runs to the end."""
    out = tmp_path / "model"
    # "new" is what generate makes on this machine: the committed folder agrees with it
    # byte for byte in its symbolic files and within 1e-9 in the controller's (test_cli)
    ref = tmp_path / "reference"
    made = subprocess.run(flexrail("generate", "--out", str(ref)), cwd=tmp_path,
                          capture_output=True, text=True, timeout=300)
    assert made.returncode == 0, made.stderr
    old, new = generated(1, 1)[2], folder_files(ref)
    run_child({"kind": "model", "files": old, "out": str(out)}, tmp_path / "j.json", None)
    versions = {rel: {old.get(rel), new.get(rel)} - {None} for rel in set(old) | set(new)}
    before = checksums(sibling)
    rng = random.Random(SEED + 2)
    generate = flexrail("generate", "--out", str(out))
    run = flexrail("run", "--model", str(out), "--out", str(tmp_path / "res"),
                   "--json", str(tmp_path / "r.json"), "--front", "0")
    for args, life in ((generate, 4.5), (run, 5.0)):
        for _ in range(2):
            proc = subprocess.Popen(args, cwd=tmp_path, stdout=subprocess.DEVNULL,
                                    stderr=subprocess.DEVNULL)
            time.sleep(rng.uniform(0.3, life))
            proc.kill()
            proc.wait(timeout=60)
            for rel, text in folder_files(out).items():
                assert old_or_new(rel, text, versions), f"{rel} is neither old nor new"
            loads_or_refused_in_one_line(out)
            if (tmp_path / "r.json").exists():
                assert json.loads((tmp_path / "r.json").read_text())["format"]
            assert checksums(sibling) == before
        done = subprocess.run(args, cwd=tmp_path, capture_output=True, text=True, timeout=300)
        assert done.returncode == 0, done.stderr
        assert temporaries(tmp_path) == []
        assert folder_files(out) == new and loads_or_refused_in_one_line(out) != "refused"
    assert json.loads((tmp_path / "r.json").read_text())["format"] == "flexrail-results/1"
    assert checksums(sibling) == before


def test_ctrl_c_is_one_line_and_exit_130_and_nothing_is_written(tmp_path):
    """SIGINT once `flexrail run` says it is designing (so the interpreter is in main)."""
    proc = subprocess.Popen(flexrail("run", "--out", "res", "--json", "r.json"), cwd=tmp_path,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    first = proc.stderr.readline()
    assert first.startswith("... "), first
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130
    assert [line for line in err.splitlines() if not line.startswith("... ")] == \
        ["flexrail: interrupted"]
    assert sorted(os.listdir(tmp_path)) == []


def test_a_closed_pipe_ends_quietly(tmp_path):
    """`flexrail generate | head -1`: the files are written, no BrokenPipe message."""
    out = tmp_path / "g"
    proc = subprocess.run(f"'{sys.executable}' -m flexrail generate --out '{out}' 2>err.txt "
                          f"| head -1", shell=True, cwd=tmp_path, capture_output=True,
                          text=True, timeout=300)
    assert proc.stdout.startswith("wrote ")
    assert (tmp_path / "err.txt").read_text() == ""
    assert loads_or_refused_in_one_line(out) != "refused"


def test_a_signal_its_parent_ignores_stays_ignored(tmp_path):
    """``nohup flexrail ...`` or ``flexrail ... &`` in a script: SIGINT and SIGTERM are
    ignored when flexrail starts, and flexrail keeps them ignored (as the interpreter and
    shell tools do) instead of stopping; it ends normally and writes its files."""
    def ignoring():
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
    proc = subprocess.Popen(flexrail("generate", "--out", "g"), cwd=tmp_path,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=ignoring)
    for instant in (0.05, 0.5, 1.0):           # before main and while it derives
        time.sleep(instant)
        proc.send_signal(signal.SIGINT)
        proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err
    assert out.startswith("wrote ")
    assert loads_or_refused_in_one_line(tmp_path / "g") != "refused"


STOP_COMMANDS = {
    "run": ("run", "--out", "res", "--json", "r.json", "--front", "0"),
    "generate": ("generate", "--out", "g"),
    "tune": ("tune", "--maxiter", "3"),
    "sweep": ("sweep", "robustness", "--out", "sw", "--jobs", "2", "--no-progress"),
}


def wait_until_flexrail_catches_sigterm(proc, timeout: float = 120.0) -> None:
    """Until the child's flexrail code has installed its handlers (``__main__``'s first
    lines: SIGTERM caught, which the interpreter alone never does), read from
    /proc/PID/status.  Before that the interpreter is still starting (under load, 0.3 s
    and more), and a signal then is CPython's, not flexrail's: a Ctrl-C in ``site``'s
    import is a "Fatal Python error"."""
    bit = 1 << (int(signal.SIGTERM) - 1)
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and proc.poll() is None:
        try:
            with open(f"/proc/{proc.pid}/status") as f:
                caught = next(int(line.split()[1], 16) for line in f
                              if line.startswith("SigCgt:"))
        except (OSError, StopIteration):       # not Linux: give the interpreter a second
            time.sleep(1.0)
            return
        if caught & bit:
            return
        time.sleep(0.005)


@pytest.mark.parametrize("name", sorted(STOP_COMMANDS))
@pytest.mark.parametrize("sig,code,word", [(signal.SIGINT, 130, "interrupted"),
                                           (signal.SIGTERM, 143, "terminated")])
def test_a_signal_under_load_is_one_line_and_its_exit_status(tmp_path, name, sig, code, word):
    """SIGINT (130) or SIGTERM (143) at a random instant of each long command's life (from
    the moment its code runs), with a competing process keeping both cores busy: one
    line, and each file old or new."""
    rng = random.Random(f"{SEED}-{name}-{int(sig)}")
    burner = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(2)]
    try:
        proc = subprocess.Popen(flexrail(*STOP_COMMANDS[name]), cwd=tmp_path,
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        wait_until_flexrail_catches_sigterm(proc)
        time.sleep(rng.uniform(0.0, 2.5))
        proc.send_signal(sig)
        # (a sweep's workers finish the point they are on: with the LQG/LTR default a point
        # costs ~3.5 s, ~4x that with the burners; 120 s was once exceeded in CI)
        _, err = proc.communicate(timeout=300)
    finally:
        for b in burner:
            b.kill()
            b.wait()
    said = [line for line in err.splitlines() if not line.startswith("... ")]
    if proc.returncode == 0:          # it finished before the signal came
        pytest.skip(f"{name} ended before the signal")
    assert proc.returncode == code, err
    assert said == [f"flexrail: {word}"], err
    assert temporaries(tmp_path) == []
