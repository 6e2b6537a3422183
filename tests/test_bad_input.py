"""Every user mistake and OS fault: exit status 2, one line naming the parameter or file
(no traceback), and nothing on disk changed (DESIGN.md "Errors").

The table runs each case through ``flexrail.cli.main`` in a fresh folder holding a copy of
``generated/`` (the output folder), a model folder and the files a case needs; the whole
folder's bytes are compared before and after.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
from pathlib import Path

import pytest

from flexrail import manifest
from flexrail.cli import main

ROOT = Path(__file__).resolve().parents[1]
GENERATED = ROOT / "generated"
PRESET = (ROOT / "src/flexrail/presets/e6_shinkansen.toml").read_text()


def tree(folder: Path) -> dict[str, str]:
    out = {}
    for p in sorted(folder.rglob("*")):
        if "__pycache__" in p.parts:
            continue
        out[str(p.relative_to(folder))] = (hashlib.sha256(p.read_bytes()).hexdigest()
                                           if p.is_file() else "dir")
    return out


def toml(tmp: Path, text: str, name: str = "p.toml") -> str:
    (tmp / name).write_text(text)
    return name


def base(text: str) -> str:
    return 'base = "e6_shinkansen"\n' + text


def folder(tmp: Path, name: str = "d") -> str:
    (tmp / name).mkdir()
    return name


def latin1(tmp: Path, name: str) -> str:
    (tmp / name).write_bytes("name = 'caf\xe9'\n".encode("latin-1"))
    return name


def model_copy(tmp: Path, edit=None, name: str = "m") -> str:
    folder = tmp / name
    shutil.copytree(GENERATED, folder, ignore=shutil.ignore_patterns("__pycache__"))
    if edit:
        edit(folder)
    return name


def edit_w(folder: Path) -> None:
    p = folder / "flexrail_model.py"
    text = p.read_text()
    assert '    out["W"] = np.pi*' in text
    p.write_text(text.replace('    out["W"] = np.pi*', '    out["W"] = 100*np.pi*'))


def wrong_shape_consistent(folder: Path) -> None:
    """model.json replaced by [] and the manifest updated to match: the shape check."""
    (folder / "model.json").write_text("[]\n")
    doc = json.loads((folder / manifest.NAME).read_text())
    doc["files"]["model.json"] = manifest.sha256(b"[]\n")
    (folder / manifest.NAME).write_text(json.dumps(doc))


def missing_key_consistent(folder: Path) -> None:
    doc = json.loads((folder / "model.json").read_text())
    del doc["structure"]
    text = json.dumps(doc)
    (folder / "model.json").write_text(text)
    m = json.loads((folder / manifest.NAME).read_text())
    m["files"]["model.json"] = manifest.sha256(text)
    (folder / manifest.NAME).write_text(json.dumps(m))


GEN = ["generate", "--out", "out"]
RUN = ["run", "--no-figures"]

# (id, arguments (a function of the case folder), what the line names, what it says)
CASES = [
    ("unknown", lambda t: GEN + ["--set", "Foo=1"], "'Foo'", "unknown parameter"),
    ("not-a-number", lambda t: GEN + ["--set", "Ks=abc"], "'Ks'", "must be a number"),
    ("nan", lambda t: GEN + ["--set", "Ks=nan"], "'Ks'", "in [1000, 1e+10] (N/m)"),
    ("inf", lambda t: GEN + ["--set", "Ks=inf"], "'Ks'", "in [1000, 1e+10]"),
    ("negative-mass", lambda t: GEN + ["--set", "Mb=-1"], "'Mb'", "in [100, 1e+07] (kg)"),
    ("huge-mass", lambda t: GEN + ["--set", "Mb=1e300"], "'Mb'", "in [100, 1e+07]"),
    ("subnormal-mass", lambda t: GEN + ["--set", "Mb=5e-324"], "'Mb'", "in [100, 1e+07]"),
    ("minus-zero", lambda t: GEN + ["--set", "Mt=-0.0"], "'Mt'", "in [100, 1e+07]"),
    ("beyond-double", lambda t: GEN + ["--set", "Mt=1e400"], "'Mt'", "in [100, 1e+07]"),
    ("zero-stiffness", lambda t: GEN + ["--set", "Kp=0"], "'Kp'", "in [1000, 1e+10]"),
    ("stiffness-high", lambda t: GEN + ["--set", "Kp=1e11"], "'Kp'", "in [1000, 1e+10]"),
    ("negative-length", lambda t: GEN + ["--set", "L=-24.5"], "'L'", "in [1, 100] (m)"),
    ("bogie-off-body", lambda t: GEN + ["--set", "Lb=12.25"], "'Lb'", "must be < L/2"),
    ("bogies-overlap", lambda t: GEN + ["--set", "Lw=9"], "'Lw'", "must be < Lb"),
    ("EI-high", lambda t: GEN + ["--set", "EI=1e20"], "'EI'", "in [100000, 1e+13]"),
    ("muI-zero", lambda t: GEN + ["--set", "muI=0"], "'muI'", "in [1, 1e+10]"),
    ("speed-zero", lambda t: GEN + ["--set", "speed_kmh=0"], "'speed_kmh'", "in [1, 600]"),
    ("speed-high", lambda t: GEN + ["--set", "speed_kmh=601"], "'speed_kmh'", "in [1, 600]"),
    ("track-class", lambda t: GEN + ["--set", "spectrum=FRA9"], "'spectrum'", "one of FRA1"),
    ("Av-negative", lambda t: GEN + ["--set", "Av=-1e-6"], "'Av'", "in [4e-09, 0.013]"),
    ("Av-huge", lambda t: GEN + ["--set", "Av=1e300"], "'Av'", "in [4e-09, 0.013]"),
    ("Omega_c-zero", lambda t: GEN + ["--set", "Omega_c=0"], "'Omega_c'", "in [0.0002, 100]"),
    ("Omega_s-huge", lambda t: GEN + ["--set", "Omega_s=1e9"], "'Omega_s'", "in [0.0002, 100]"),
    ("modes-zero", lambda t: GEN + ["--modes", "0"], "'modes'", "integer from 1 to 10"),
    ("modes-many", lambda t: GEN + ["--modes", "11"], "'modes'", "integer from 1 to 10"),
    ("modes-text", lambda t: GEN + ["--modes", "two"], "--modes", "invalid int value"),
    ("pade-zero", lambda t: GEN + ["--set", "pade_order=0"], "'pade_order'", "from 1 to 20"),
    ("pade-25", lambda t: GEN + ["--set", "pade_order=25"], "'pade_order'", "from 1 to 20"),
    ("pade-fraction", lambda t: GEN + ["--set", "pade_order=2.5"], "'pade_order'", "from 1 to 20"),
    ("set-without-value", lambda t: GEN + ["--set", "Ks"], "'Ks' has no value",
     "--set Ks=VALUE"),
    ("R1", lambda t: GEN + ["--set", "lqg.R1=0"], "'lqg.R1'", "in [1e-16, 1] (N^-2)"),
    ("Q-negative", lambda t: GEN + ["--set", "lqg.Q.az_center=-1"], "'lqg.Q.az_center'",
     "in [0, 1e+12]"),
    ("Q-unknown", lambda t: GEN + ["--set", "lqg.Q.speed=1"], "'lqg.Q.speed'", "unknown output"),
    ("sensor-unknown", lambda t: GEN + ["--set", "lqg.sensors=az_front,speedometer"],
     "'lqg.sensors'", "unknown sensor"),
    ("lqg-unknown", lambda t: GEN + ["--set", "lqg.foo=1"], "'lqg.foo'", "unknown LQG setting"),
    ("params-missing", lambda t: GEN + ["--params", "nope.toml"], "'--params'", "not found"),
    ("params-folder", lambda t: GEN + ["--params", folder(t)], "'--params' = 'd'",
     "is a folder"),
    ("params-not-utf8", lambda t: GEN + ["--params", latin1(t, "x.toml")],
     "'--params' = 'x.toml'", "not UTF-8"),
    ("params-bad-toml", lambda t: GEN + ["--params", toml(t, "[vehicle\nMb = 1\n")],
     "'--params' = 'p.toml'", "not valid TOML"),
    ("toml-vehicle-5", lambda t: GEN + ["--params", toml(t, "vehicle = 5\n")], "'vehicle' = 5",
     "must be a table"),
    ("toml-spectrum-list", lambda t: GEN + ["--params", toml(
        t, base('[track]\nspectrum = ["FRA6"]\n'))], "'spectrum' = ['FRA6']", "one of FRA1"),
    ("toml-speed-text", lambda t: GEN + ["--params", toml(
        t, base('[operation]\nspeed_kmh = "fast"\n'))], "'speed_kmh' = 'fast'", "in [1, 600]"),
    ("toml-base", lambda t: GEN + ["--params", toml(t, 'base = "ice3"\n')], "'base'",
     "e6_shinkansen"),
    ("toml-table", lambda t: GEN + ["--params", toml(t, base("[foo]\nx = 1\n"))], "'foo'",
     "unknown table"),
    ("toml-modes-text", lambda t: GEN + ["--params", toml(t, base('[model]\nmodes = "two"\n'))],
     "'modes' = 'two'", "integer from 1 to 10"),
    ("toml-R-scalar", lambda t: GEN + ["--params", toml(t, base("[lqg]\nR = 5\n"))],
     "'lqg.R' = 5", "list of 2 weights"),
    ("toml-track-string", lambda t: GEN + ["--params", toml(t, base('track = "FRA6"\n'))],
     "'track' = 'FRA6'", "must be a table"),
    ("toml-name-number", lambda t: GEN + ["--params", toml(t, base("name = 5\n"))],
     "'name' = 5", "must be a string"),
    ("toml-missing-Ks", lambda t: GEN + ["--params", toml(t, PRESET.replace(
        "Ks = 355900.0", ""))], "'Ks' is missing", "in [1000, 1e+10]"),
    ("toml-Q-table", lambda t: GEN + ["--params", toml(t, base("[lqg]\nQ = 3\n"))],
     "'lqg.Q' = 3", "table of output name"),
    ("out-is-a-file", lambda t: ["generate", "--out", toml(t, "x", "afile")], "afile",
     "exists and is not a folder"),
    ("out-below-a-file", lambda t: ["generate", "--out", toml(t, "x", "afile") + "/sub"],
     "afile", "exists and is not a folder"),
    ("json-is-a-folder", lambda t: RUN + ["--json", folder(t)], "d: is a folder",
     "a file name was expected"),
    ("figures-out-is-a-file", lambda t: ["run", "--out", toml(t, "x", "afile")], "afile",
     "exists and is not a folder"),
    ("model-missing", lambda t: RUN + ["--model", "nowhere"], "'--model' = 'nowhere'",
     "no such folder"),
    ("model-no-manifest", lambda t: RUN + ["--model", model_copy(
        t, lambda f: (f / manifest.NAME).unlink())], "m: flexrail-manifest.json not found",
     "flexrail generate"),
    ("model-json-empty-list", lambda t: RUN + ["--model", model_copy(
        t, lambda f: (f / "model.json").write_text("[]\n"))], "m/model.json",
     "does not match flexrail-manifest.json"),
    ("model-json-list-consistent", lambda t: RUN + ["--model", model_copy(
        t, wrong_shape_consistent)], "m/model.json", "must be a JSON object, not list"),
    ("model-json-missing-key", lambda t: RUN + ["--model", model_copy(
        t, missing_key_consistent)], "m/model.json", "'structure'"),
    ("model-W-times-100", lambda t: RUN + ["--model", model_copy(t, edit_w)],
     "m/flexrail_model.py", "does not match flexrail-manifest.json"),
    ("model-file-deleted", lambda t: RUN + ["--model", model_copy(
        t, lambda f: (f / "c" / "flexrail_model.c").unlink())], "m/c/flexrail_model.c",
     "missing"),
    ("model-manifest-garbage", lambda t: RUN + ["--model", model_copy(
        t, lambda f: (f / manifest.NAME).write_text("{"))], "m/flexrail-manifest.json",
     "not valid JSON"),
    ("front", lambda t: RUN + ["--front", "99"], "'--front'", "from 0"),
    ("dt-zero", lambda t: ["export-controller", "--dt", "0"], "'--dt'", "sample time"),
    ("dt-text", lambda t: ["export-controller", "--dt", "fast"], "'--dt'", "sample time"),
]


@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_bad_input_is_one_line_exit_2_and_changes_nothing(tmp_path, monkeypatch, capsys, case):
    _, args, named, says = case
    monkeypatch.chdir(tmp_path)
    shutil.copytree(GENERATED, tmp_path / "out", ignore=shutil.ignore_patterns("__pycache__"))
    argv = args(tmp_path)
    before = tree(tmp_path)
    assert main(argv) == 2
    err = [line for line in capsys.readouterr().err.splitlines() if not line.startswith("...")]
    assert len(err) == 1, err
    assert "Traceback" not in err[0] and err[0].startswith("flexrail")
    assert named in err[0] and says in err[0], err[0]
    assert tree(tmp_path) == before


def test_the_table_is_large_and_names_distinct_cases():
    assert len(CASES) >= 40 and len({c[0] for c in CASES}) == len(CASES)


def test_an_unreadable_params_file_is_one_line(tmp_path, monkeypatch, capsys):
    """chmod 000 does not stop root, so the read is made to fail as it would (EACCES)."""
    import errno
    p = tmp_path / "p.toml"
    p.write_text(PRESET)
    if os.geteuid() != 0:
        os.chmod(p, 0)
    else:
        real = Path.read_bytes

        def denied(self):
            if self == p:
                raise PermissionError(errno.EACCES, os.strerror(errno.EACCES), str(self))
            return real(self)

        monkeypatch.setattr(Path, "read_bytes", denied)
    assert main(["generate", "--out", str(tmp_path / "g"), "--params", str(p)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"flexrail: error: --params {p}: Permission denied"]
    assert not (tmp_path / "g").exists()


def test_a_full_disk_and_a_read_only_disk_are_one_line_each(tmp_path, monkeypatch, capsys):
    """OS faults of the writer through the command line: ENOSPC from os.write, EROFS when
    the temporary file is made; the old files stay, no temporary is left."""
    import errno
    import tempfile
    out = tmp_path / "ctl"
    out.mkdir()
    (out / "flexrail_lqg.c").write_text("old\n")
    monkeypatch.chdir(tmp_path)

    def full(fd, data):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    def read_only(*a, dir=None, **k):
        raise OSError(errno.EROFS, os.strerror(errno.EROFS), dir)

    for target, fake, says in ((os, ("write", full), "No space left on device"),
                               (tempfile, ("mkstemp", read_only), "Read-only file system")):
        monkeypatch.setattr(target, *fake)
        status = main(["export-controller", "--out", "ctl"])
        monkeypatch.undo()
        monkeypatch.chdir(tmp_path)
        err = [line for line in capsys.readouterr().err.splitlines()
               if not line.startswith("...")]
        assert status == 2 and len(err) == 1
        assert re.fullmatch(rf"flexrail: error: ctl/flexrail_lqg\.[ch]: {says}", err[0]), err
        assert sorted(os.listdir(out)) == ["flexrail_lqg.c"]
        assert (out / "flexrail_lqg.c").read_text() == "old\n"
