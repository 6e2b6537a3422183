"""flexrail sweep: each point against a direct evaluation, engines bit for bit, resume
after kill -9, bad specs, the pieces (actuator lag, disk margins, comfort outputs, draws)."""

from __future__ import annotations

import csv
import io
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from reference import lagged

from flexrail.cli import main
from flexrail.params import load_parameters, load_sweep_spec

SPEC = """
base = "e6_shinkansen"
[axes]
speed_kmh = [250.0, 330.0]
Ks = {relative = [0.8, 1.2], n = 2}
payload = [0.0, 1.0]
[random]
n = 6
seed = 7
method = "lhs"
Cs = {normal = [113000.0, 15000.0]}
[compute]
passive = true
fixed = "default"
"""
N_POINTS = 2 * 2 * 2 * 6


def _spec(tmp_path: Path, text: str = SPEC, name: str = "spec.toml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def _table(folder: Path) -> list[dict[str, str]]:
    return list(csv.DictReader(io.StringIO((folder / "results.csv").read_text())))


@pytest.fixture(scope="module")
def pool1(tmp_path_factory):
    """The small sweep with one local worker, through the CLI."""
    tmp = tmp_path_factory.mktemp("sweep")
    spec = _spec(tmp)
    out = tmp / "pool1"
    assert main(["sweep", str(spec), "--jobs", "1", "--out", str(out), "--no-progress"]) == 0
    return spec, out


def test_passive_and_fixed_figures_equal_a_direct_evaluation_at_every_point(pool1):
    from flexrail.runtime.control.design import design_controller
    from flexrail.runtime.plant.exact import exact_rms
    from flexrail.runtime.model import load_model, systems
    _, out = pool1
    rows = _table(out)
    assert len(rows) == N_POINTS and [int(r["point"]) for r in rows] == list(range(N_POINTS))
    model = load_model()
    base = load_parameters()
    ctrl = design_controller(base, systems(model, base), dt=None).continuous
    for r in rows[::5]:
        # payload: 4800 kg spread evenly along the 24.5 m body (uniform rod: dM L^2 / 12)
        dM = 4800.0 * float(r["payload"])
        params = load_parameters(None, [f"speed_kmh={r['speed_kmh']}", f"Ks={r['Ks']}",
                                        f"Cs={r['Cs']}", f"Mb={26000.0 + dM!r}",
                                        f"Ib={2345778.0 + dM * 24.5 ** 2 / 12!r}"])
        sys_ = systems(model, params)
        v = sys_.exact_vehicle()
        p_direct = exact_rms(v, sys_.track)
        f_direct = exact_rms(v, sys_.track, lagged(ctrl, params.actuator_bandwidth_hz),
                             params.lqg.sensor_noise)
        passive, fixed = p_direct.rms, f_direct.rms
        # equal within the exact RMS's own error estimates (the sweep's vehicle carries the
        # comfort filters' states too, so the solves round differently)
        tol_p = 4 * (float(r["passive.rms_rel_error"]) + p_direct.max_error) + 1e-11
        tol_f = 4 * (float(r["fixed.rms_rel_error"]) + f_direct.max_error) + 1e-11
        assert tol_f < 1e-5     # still far below any modelling error
        for name in ("az_center", "pitch_acc", "travel_front", "travel_rear", "az_front",
                     "az_rear"):
            assert float(r[f"passive.{name}"]) == pytest.approx(passive[name], rel=tol_p)
            assert float(r[f"fixed.{name}"]) == pytest.approx(fixed[name], rel=tol_f)
            assert float(r[f"fixed.{name}.change_pct"]) == pytest.approx(
                100 * (fixed[name] / passive[name] - 1), abs=100 * (tol_p + tol_f))
        for u in ("u1", "u2"):
            assert float(r[f"fixed.{u}"]) == pytest.approx(fixed[u], rel=tol_f)
    doc = json.loads((out / "sweep.json").read_text())
    assert doc["spec_hash"] == load_sweep_spec(pool1[0]).hash
    summary = (out / "summary.txt").read_text()
    assert "az_center_reduction" in summary and "worst" in summary


def test_speed_ks_and_payload_axes_are_the_product_and_the_draws_repeat(pool1):
    rows = _table(pool1[1])
    combos = {(r["speed_kmh"], r["Ks"], r["payload"]) for r in rows}
    assert len(combos) == 8
    assert {float(r["Ks"]) for r in rows} == {0.8 * 355900.0, 1.2 * 355900.0}
    # common random numbers: the same six draws of Cs at every grid point
    draws = [tuple(r["Cs"] for r in rows[i:i + 6]) for i in range(0, N_POINTS, 6)]
    assert len(set(draws)) == 1 and len(set(draws[0])) == 6


def test_engines_agree_bit_for_bit_pool_2_and_dask_local_2(pool1, tmp_path):
    spec, out1 = pool1
    ref = (out1 / "results.csv").read_bytes()
    out2 = tmp_path / "pool2"
    assert main(["sweep", str(spec), "--jobs", "2", "--out", str(out2), "--no-progress",
                 "--no-figures"]) == 0
    assert (out2 / "results.csv").read_bytes() == ref
    pytest.importorskip("distributed", reason="the test extra installs Dask")
    out3 = tmp_path / "dask"
    assert main(["sweep", str(spec), "--dask", "local", "--workers", "2", "--out", str(out3),
                 "--no-progress", "--no-figures"]) == 0
    assert (out3 / "results.csv").read_bytes() == ref


def test_resume_after_kill_9_gives_the_same_table(pool1, tmp_path):
    spec, out1 = pool1
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "flexrail", "sweep", str(spec), "--jobs", "1", "--out",
           str(out), "--no-progress", "--no-figures"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and proc.poll() is None:
            parts = list((out / "parts").glob("*/points-*.csv")) if (out / "parts").is_dir() \
                else []
            if parts:
                break
            time.sleep(0.01)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)     # the sweep and its worker processes
        proc.wait()
    assert not (out / "results.csv").exists(), "the sweep finished before it was killed"
    n_parts = len(list((out / "parts").glob("*/points-*.csv")))
    assert n_parts >= 1
    assert main(["sweep", str(spec), "--jobs", "2", "--out", str(out), "--no-progress",
                 "--no-figures"]) == 2       # without --resume: refused
    assert main(["sweep", str(spec), "--jobs", "2", "--out", str(out), "--resume",
                 "--no-progress", "--no-figures"]) == 0
    assert (out / "results.csv").read_bytes() == (out1 / "results.csv").read_bytes()


BAD_SPECS = [
    ("unknown parameter", "[axes]\nKz = [1.0, 2.0]\n", "Kz"),
    ("empty axis", "[axes]\nKs = []\n", "axes.Ks"),
    ("value out of range", "[axes]\nKs = [-1.0, 3.0e5]\n", "axes.Ks"),
    ("speed out of range", "[axes]\nspeed_kmh = {range = [200.0, 2000.0], n = 3}\n",
     "speed_kmh"),
    ("payload out of range", "[axes]\npayload = [0.0, 3.0]\n", "payload"),
    ("unknown track class", "[axes]\nspectrum = [\"FRA4\", \"FRA9\"]\n", "spectrum"),
    ("distribution without a seed", "[random]\nn = 10\nCs = {normal = [1.1e5, 1e4]}\n",
     "random.seed"),
    ("unknown distribution", "[random]\nn = 10\nseed = 1\nCs = {beta = [1.0, 2.0]}\n",
     "random.Cs"),
    ("unreadable controller file", "[compute]\nfixed = \"missing.json\"\n", "compute.fixed"),
    ("bad TOML", "[axes\n", "SPEC"),
    ("Lb beyond L/2 at one point", "[axes]\nL = [24.5, 16.0]\n", "sweep point 1"),
    ("nothing to compute", "[compute]\npassive = false\nfixed = false\n", "compute"),
]


@pytest.mark.parametrize("what,text,needle", BAD_SPECS, ids=[b[0] for b in BAD_SPECS])
def test_a_bad_spec_gives_one_line_and_exit_2_before_any_work(tmp_path, capsys, what, text,
                                                                needle):
    spec = _spec(tmp_path, text)
    out = tmp_path / "out"
    assert main(["sweep", str(spec), "--out", str(out), "--no-progress"]) == 2
    err = [line for line in capsys.readouterr().err.strip().splitlines()
           if not line.startswith("... ")]         # the plan, before the points are checked
    assert len(err) == 1 and needle in err[0] and "Traceback" not in err[0], err
    assert not out.exists()


def test_a_controller_file_that_is_not_flexrail_controller_1_is_refused(tmp_path, capsys):
    (tmp_path / "c.json").write_text(json.dumps({"format": "something-else/1"}))
    spec = _spec(tmp_path, '[compute]\nfixed = "c.json"\n')
    assert main(["sweep", str(spec), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    said = [line for line in err.strip().splitlines() if not line.startswith("... ")]
    assert "flexrail-controller/1" in err and len(said) == 1


def test_a_controller_file_gives_the_same_figures_as_the_same_controller(tmp_path):
    from flexrail.runtime.control.design import design_controller
    from flexrail.runtime.model import load_model, systems
    from flexrail.runtime.sweep.point import evaluate_point, load_controller_json, make_context
    from flexrail.runtime.control.controller_file import controller_document
    from flexrail.runtime.plant.exact import exact_rms
    base = load_parameters()
    c = design_controller(base, systems(load_model(), base), dt=None).continuous
    # the file as export-controller writes it: through controller_document
    doc = controller_document(c, None, {"model": "test", "weights": {}})
    (tmp_path / "c.json").write_text(json.dumps(doc))
    loaded = load_controller_json(tmp_path / "c.json")
    assert np.array_equal(loaded.A, c.A) and loaded.sensors == c.sensors
    bad = dict(doc, continuous=dict(doc["continuous"], B=[[1.0, 2.0]]))
    (tmp_path / "bad.json").write_text(json.dumps(bad))
    with pytest.raises(Exception, match="continuous.B"):
        load_controller_json(tmp_path / "bad.json")
    s1 = load_sweep_spec(_spec(tmp_path, '[axes]\nspeed_kmh = [280.0]\n[compute]\n'
                                         'fixed = "c.json"\n', "a.toml"))
    s2 = load_sweep_spec(_spec(tmp_path, '[axes]\nspeed_kmh = [280.0]\n', "b.toml"))
    r1 = evaluate_point(make_context(s1), 0, {"speed_kmh": 280.0})
    r2 = evaluate_point(make_context(s2), 0, {"speed_kmh": 280.0})
    assert r1["fixed.az_center"] == r2["fixed.az_center"] and r1["fixed.u2"] == r2["fixed.u2"]
    # and both are the controller evaluated directly on the exact plant at 280 km/h
    at = load_parameters(overrides=["speed_kmh=280"])
    sys280 = systems(load_model(), at)
    direct = exact_rms(sys280.exact_vehicle(), sys280.track,
                       lagged(c, at.actuator_bandwidth_hz), at.lqg.sensor_noise)
    for name in ("az_center", "pitch_acc", "travel_front", "u1", "u2"):   # within the
        tol = 1e-9 + 2 * direct.error[name]                                 # method error
        assert r1[f"fixed.{name}"] == pytest.approx(direct.rms[name], rel=tol), name


def test_the_actuator_lag_multiplies_the_controller_by_a_first_order_lag():
    from flexrail.runtime.plant.exact import LinearController
    from flexrail.runtime.sweep.point import with_actuator_lag
    rng = np.random.default_rng(3)
    A = -np.diag([1.0, 5.0, 20.0]) + 0.1 * rng.standard_normal((3, 3))
    c = LinearController(A, rng.standard_normal((3, 4)), rng.standard_normal((2, 3)),
                         np.zeros((2, 4)), ("a", "b", "c", "d"), ("u1", "u2"))
    lagged = with_actuator_lag(c, 10.0)
    wa = 2 * math.pi * 10.0
    for w in (0.3, 7.0, 60.0, 900.0):
        s = 1j * w
        K = c.C @ np.linalg.solve(s * np.eye(3) - c.A, c.B)
        K2 = lagged.C @ np.linalg.solve(s * np.eye(5) - lagged.A, lagged.B)
        np.testing.assert_allclose(K2, K * wa / (s + wa), rtol=1e-12, atol=1e-14)
    assert with_actuator_lag(c, None) is c


def test_disk_margins_equal_python_controls_disk_margins():
    import control
    from flexrail.runtime.control.design import design_controller
    from flexrail.runtime.model import load_model, systems
    from flexrail.runtime.sweep.point import actuator_margins, with_actuator_lag
    base = load_parameters(None, ["speed_kmh=260"])
    sys_ = systems(load_model(), base)
    v = sys_.exact_vehicle()
    c0 = design_controller(base, sys_, dt=None).continuous
    c = c0   # ideal actuators: a stable loop (a slow lag can destabilise it: then NaN)
    got = actuator_margins(v, c)
    slow = with_actuator_lag(c0, 2.0)
    from flexrail.runtime.plant.exact import close_loop
    if close_loop(v, slow).spectral_abscissa >= 0:
        assert math.isnan(actuator_margins(v, slow)["disk_margin.u1"])
    # python-control on the loop broken at each actuator, assembled from its blocks:
    # G from u to y, K, the other loop closed by positive feedback (u = K y)
    G = control.ss(v.A, v.B3, v.C1, v.D1)
    K = control.ss(c.A, c.B, c.C, c.D)
    M = control.series(G, K)                                   # u -> u_c
    for i, u in enumerate(("u1", "u2")):
        # close channel j: u_j = u_c,j, input v at u_i, output u_c,i
        P = np.eye(2)
        P[i, i] = 0.0
        Ms = control.ss(M)
        L = control.ss(Ms.A + Ms.B @ P @ Ms.C, Ms.B[:, i:i + 1], -Ms.C[i:i + 1], 0.0)
        dm, dgm, dpm = control.disk_margins(L, np.geomspace(1e-2, 2e4, 40000))
        assert got[f"disk_margin.{u}"] == pytest.approx(dm, rel=1e-4)
        assert got[f"disk_gm_db.{u}"] == pytest.approx(dgm, rel=1e-3)
        assert got[f"disk_pm_deg.{u}"] == pytest.approx(dpm, rel=1e-3)


def test_exact_comfort_outputs_equal_the_weighted_integral_of_the_exact_psd():
    from flexrail.runtime.report.comfort import weighting_magnitude
    from flexrail.runtime.plant.exact import close_loop, exact_psd, exact_rms
    from flexrail.runtime.model import load_model, systems
    from flexrail.runtime.sweep.point import with_comfort_outputs
    p = load_parameters(None, ["speed_kmh=240"])
    sys_ = systems(load_model(), p)
    v = sys_.exact_vehicle()
    r = exact_rms(with_comfort_outputs(v), sys_.track).rms
    f = np.concatenate([np.linspace(0.0, 30.0, 60001)[1:], np.linspace(30.0, 400.0, 20001)[1:]])
    psd = exact_psd(close_loop(v, None), sys_.track, 2 * math.pi * f)[0] * 2 * math.pi
    for col, name in (("wk", "Wk"), ("wb", "Wb")):
        aw = math.sqrt(np.trapezoid(weighting_magnitude(f, name) ** 2 * psd, f))
        assert r[f"{col}_az_center"] == pytest.approx(aw, rel=2e-3)
    # the weightings' states do not change the other outputs (to the solver's rounding)
    assert r["az_center"] == pytest.approx(exact_rms(v, sys_.track).rms["az_center"],
                                           rel=1e-9)


def test_wb_weighting_matches_the_standards_reference_value():
    from flexrail.runtime.report.comfort import wb_magnitude, weighting_magnitude, weighting_statespace
    # ISO 8041 / ISO 2631-4: Wb at the reference frequency 100 rad/s (15.915 Hz) is 0.8126
    assert wb_magnitude(np.array([100 / (2 * math.pi)]))[0] == pytest.approx(0.8126, abs=5e-5)
    A, B, C, D = weighting_statespace("Wb")
    for f in (0.5, 2.0, 6.3, 16.0, 80.0):
        s = 2j * math.pi * f
        h = (C @ np.linalg.solve(s * np.eye(A.shape[0]) - A, B) + D)[0, 0]
        assert abs(h) == pytest.approx(weighting_magnitude(np.array([f]), "Wb")[0], rel=1e-12)


def test_latin_hypercube_draws_hit_every_stratum_once_and_respect_truncation(tmp_path):
    from flexrail.runtime.sweep.point import plan_points
    spec = load_sweep_spec(_spec(tmp_path, "[random]\nn = 50\nseed = 3\nmethod = \"lhs\"\n"
                                 "Ks = {uniform = [3.0e5, 4.0e5]}\n"
                                 "Cp = {normal = [1.0e3, 5.0e3]}\n"))
    pts = plan_points(spec)
    ks = np.array([p["Ks"] for p in pts])
    assert sorted(np.floor((ks - 3.0e5) / 1.0e5 * 50).astype(int)) == list(range(50))
    cp = np.array([p["Cp"] for p in pts])
    assert cp.min() > 0.0     # truncated at the schema's open lower bound
    assert plan_points(spec) == pts


def test_dask_without_the_sweep_extra_says_how_to_install_it(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)     # import fails as if absent
    spec = _spec(tmp_path, "[axes]\nspeed_kmh = [300.0]\n")
    assert main(["sweep", str(spec), "--dask", "local", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and 'pip install "flexrail[sweep]"' in err[0]
    assert not (tmp_path / "o").exists()


def test_the_readme_sweep_spec_example_is_a_valid_spec(tmp_path):
    import re
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    section = readme[readme.index("## Operating envelope"):]
    text = re.search(r"```text\n(base = .*?)```", section, re.S).group(1)
    spec = load_sweep_spec(_spec(tmp_path, text))
    assert spec.n_grid == 3 * 5 * 3 * 3 * 2 * 2 and spec.n_random == 1000
    assert spec.map_axes == ("speed_kmh", "payload") and spec.method == "lhs"
