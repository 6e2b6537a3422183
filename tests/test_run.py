"""`flexrail run`: the default design's figures, the results file, and bad input."""

from __future__ import annotations

import json
import math
import re
import shutil
from functools import lru_cache
from pathlib import Path

import pytest
from reference import actuated, lagged   # the 20 Hz lags, written by hand

from flexrail.cli import main
from flexrail.params import default_parameters
from flexrail.runtime.report.comparison import PAPER_TABLE_IV, compare
from flexrail.runtime.plant.simulate import simulate

ROOT = Path(__file__).resolve().parents[1]


@lru_cache(maxsize=None)
def default_comparison():
    from flexrail.runtime.report.comparison import Settings
    return compare(default_parameters(), settings=Settings(front_points=2))


@lru_cache(maxsize=None)
def direct_figures():
    """Each controller of `run` evaluated directly, without the comparison: a fresh
    design, the exact-delay evaluator called on each controller (sampled_exact_rms on the
    1 ms one, the skyhook on its own three-accelerometer vehicle)."""
    from flexrail.runtime.control.design import design_default
    from flexrail.runtime.control.skyhook import (skyhook_controller, skyhook_noise,
                                                  skyhook_vehicle)
    from flexrail.runtime.model import load_model, systems
    from flexrail.runtime.plant.exact import exact_rms
    from flexrail.runtime.plant.sampled import sampled_exact_rms
    params = default_parameters()
    sys = systems(load_model(), params)
    d = design_default(params, sys, 1e-3)
    veh, trk = sys.exact_vehicle(), sys.track
    bw = params.actuator_bandwidth_hz                 # the judge has the actuators (DESIGN)
    sampled = sampled_exact_rms(actuated(veh, bw), trk, d.discrete, d.sensor_noise).rms
    for u in veh.actuators:                           # Table IV limits the forces
        sampled[u] = sampled.pop(f"force_{u}")
    return {"passive": exact_rms(veh, trk).rms,
            "LQG": exact_rms(veh, trk, lagged(d.continuous, bw), d.sensor_noise).rms,
            "LQG 1 ms": sampled,
            "skyhook": exact_rms(skyhook_vehicle(sys), trk,
                                 lagged(skyhook_controller(sys), bw),
                                 skyhook_noise(params)).rms}


def _printed(text: str, value: float) -> None:
    """``text`` is ``value`` printed with 4 significant digits ('%.4g')."""
    x = float(text)
    half = 0.5 * 10.0 ** (math.floor(math.log10(abs(value))) - 3)
    assert abs(x - value) <= half * (1 + 1e-9), (text, value)


def _percent(text: str, passive: float, active: float) -> None:
    """``text`` is the reduction 100 (1 - active / passive), worked by hand, as '%.1f%%'."""
    assert text.endswith("%")
    assert abs(float(text[:-1]) - 100.0 * (1.0 - active / passive)) <= 0.05 + 1e-9, text


def test_default_design_beats_the_paper_with_realistic_sensors():
    c = default_comparison()
    p = c.params.lqg
    # realistic sensors: car body accelerometers and travel sensors, all with noise
    assert set(p.sensors) <= {"az_front", "az_rear", "az_center", "travel_front", "travel_rear"}
    assert all(v > 0 for v in p.sensor_noise.values())
    assert min(p.sensor_noise[s] for s in p.sensors if s.startswith("az")) >= 1e-7
    imp = c.improvement_percent
    assert imp["az_center"] >= 60.0          # paper: 16 %
    assert imp["pitch_acc"] >= 50.0          # paper: 28.6 %
    assert imp["travel_front"] >= -10.0 and imp["travel_rear"] >= -10.0
    assert imp["az_front"] >= 0.0 and imp["az_rear"] >= 0.0
    assert c.rms["active"]["u1"] <= PAPER_TABLE_IV["u1"][0]
    assert c.rms["active"]["u2"] <= PAPER_TABLE_IV["u2"][0]


def test_exact_rms_agrees_with_the_run_s_own_shifted_wheel_simulation():
    """The 60 s record of `run` against the exact RMS: within 15 % (one record, no batches;
    test_exact.py does the statistics properly)."""
    c = default_comparison()
    for name in ("az_center", "pitch_acc", "travel_front", "travel_rear", "u1", "u2"):
        assert c.sim_rms["active"][name] == pytest.approx(c.rms["active"][name], rel=0.15), name


def test_tables_say_which_plant_each_figure_is_on():
    from flexrail.runtime.report.tables import format_tables
    text = format_tables(default_comparison())
    assert "EXACT-DELAY plant" in text and "Pade order 2 (NOT the vehicle)" in text
    assert "method error" in text


def test_every_column_of_tables_iii_and_iv_is_the_direct_evaluation():
    """Each number of Table III (passive, LQG, LQG 1 ms, skyhook and their % reductions)
    and each RMS force of Table IV, read from the text, against :func:`direct_figures`."""
    from flexrail.params import PERFORMANCE_OUTPUTS
    from flexrail.runtime.report.tables import format_tables
    lines = format_tables(default_comparison()).splitlines()
    direct = direct_figures()
    cases = ["passive", "LQG", "LQG 1 ms", "skyhook"]
    start = next(i for i, ln in enumerate(lines) if ln.startswith("Table III"))
    head = lines[start + 1]
    at = [head.index(f"{label:>11}") for label in cases]
    assert at == sorted(at), head                     # the columns, in this order
    for offset, name in enumerate(PERFORMANCE_OUTPUTS, start=2):
        row = lines[start + offset].split("|")[0].split()
        assert row[0] == name and len(row) == 2 + 4 + 3, row
        for label, cell in zip(cases, row[2:6]):
            _printed(cell, direct[label][name])
        for label, cell in zip(cases[1:], row[6:9]):
            _percent(cell, direct["passive"][name], direct[label][name])
    start = next(i for i, ln in enumerate(lines) if ln.startswith("Table IV"))
    for offset, u in enumerate(("u1", "u2"), start=2):
        row = lines[start + offset]
        assert row.startswith(u)
        forces = [float(x) for x in re.findall(r"(\d+) N", row.split("|")[0])]
        assert len(forces) == 3 + 1, row               # three controllers, then the max
        for label, f in zip(cases[1:], forces):
            assert abs(f - direct[label][u]) <= 0.5 + 1e-9, (u, label, f)


def test_plotted_curves_are_the_computed_responses():
    """Fig. 5's line data equals |exact response| in dB; Fig. 7 marks the default design."""
    import numpy as np
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from flexrail.runtime.report import figures
    c = default_comparison()
    drawn = {}
    real_close = plt.close

    def keep(fig=None):
        if fig is not None and hasattr(fig, "axes"):
            drawn[len(drawn)] = [[(ln.get_xdata(), ln.get_ydata()) for ln in ax.get_lines()]
                                 for ax in fig.axes]
        return real_close(fig)
    plt.close = keep
    try:
        figures.render_figures(c)
    finally:
        plt.close = real_close
    fig5 = drawn[3][0]
    for k, (x, y) in zip(("passive", "active"), fig5):
        np.testing.assert_allclose(x, c.f_hz)
        np.testing.assert_allclose(y, 20 * np.log10(np.abs(c.response[k]["az_center"])))
    star = [ln for ln in drawn[5][0] if len(ln[0]) == 1]
    imp = c.improvement("active")
    assert any(abs(x[0] - imp["pitch_acc"]) < 1e-9 and abs(y[0] - imp["az_center"]) < 1e-9
               for x, y in star)


def test_results_file_has_every_key_and_figures_exist(tmp_path, capsys):
    out, js = tmp_path / "fig", tmp_path / "r.json"
    assert main(["run", "--out", str(out), "--json", str(js), "--front", "2"]) == 0
    text = capsys.readouterr().out
    assert "Table III" in text and "Table IV" in text and "Sperling" in text
    doc = json.loads(js.read_text())
    assert doc["format"] == "flexrail-results/1"
    for key in ("rms", "improvement_percent", "actuators", "comfort", "figures", "settings"):
        assert key in doc
    outputs = {"az_center", "pitch_acc", "travel_front", "travel_rear"}
    for k in ("passive", "active"):
        assert outputs <= set(doc["rms"][k])
    assert outputs <= set(doc["improvement_percent"])
    for u in ("u1", "u2"):
        assert set(doc["actuators"][u]) == {"rms", "max"}
        assert doc["actuators"][u]["max"] > doc["actuators"][u]["rms"] > 0
    assert len(doc["figures"]) == 7 and doc["plant"] == "exact wheel delays"
    for f in doc["figures"]:
        assert Path(f).stat().st_size > 10_000
    # against the controllers evaluated directly, percentages worked by hand from those
    direct = direct_figures()
    for k, label in (("passive", "passive"), ("active", "LQG"), ("discrete", "LQG 1 ms"),
                     ("skyhook", "skyhook")):
        for name, v in doc["rms"][k].items():
            assert v == pytest.approx(direct[label][name], rel=1e-9), (k, name)
    for name, v in doc["improvement_percent"].items():
        by_hand = 100 * (1 - direct["LQG"][name] / direct["passive"][name])
        assert v == pytest.approx(by_hand, rel=1e-9, abs=1e-9), name
    for k, label in (("discrete", "LQG 1 ms"), ("skyhook", "skyhook")):
        for name, v in doc["improvement_percent_by_controller"][k].items():
            by_hand = 100 * (1 - direct[label][name] / direct["passive"][name])
            assert v == pytest.approx(by_hand, rel=1e-9, abs=1e-9), (k, name)
    for u in ("u1", "u2"):
        assert doc["actuators"][u]["rms"] == pytest.approx(direct["LQG"][u], rel=1e-9)


def test_parameter_change_needs_no_regeneration():
    from flexrail.params import load_parameters
    base = default_comparison()
    stiff = compare(load_parameters(overrides=["Ks=711800"]))
    assert stiff.systems.vehicle["A"][6, 0] != base.systems.vehicle["A"][6, 0]
    assert stiff.rms["passive"]["az_center"] > base.rms["passive"]["az_center"]


BAD_RUN_INPUTS = [
    (["--set", "lqg.Q.az_center=-1"], "lqg.Q.az_center", "in [0, 1e+12]"),
    (["--set", "lqg.R1=0"], "lqg.R1", "in [1e-16, 1] (N^-2)"),
    (["--set", "lqg.R2=1e300"], "lqg.R2", "in [1e-16, 1] (N^-2)"),
    (["--set", "lqg.sensors=az_front,speedometer"], "lqg.sensors", "unknown sensor"),
    (["--set", "lqg.sensor_noise.az_front=0"], "lqg.sensor_noise.az_front", "in [1e-16, 1]"),
    (["--set", "lqg.sensor_noise.az_front=-1e-6"], "lqg.sensor_noise.az_front",
     "in [1e-16, 1]"),
    (["--model", "/nonexistent/model"], "--model", "made by `flexrail generate`"),
    (["--set", "modes=2"], "modes", "generated with modes = 1"),
]


@pytest.mark.parametrize("args,name,allowed", BAD_RUN_INPUTS)
def test_run_bad_input_one_line_exit_2(tmp_path, capsys, args, name, allowed):
    assert main(["run", "--no-figures", *args]) == 2
    err = [line for line in capsys.readouterr().err.splitlines() if not line.startswith("...")]
    assert len(err) == 1, err
    assert f"'{name}'" in err[0] and allowed in err[0]


def test_run_weight_of_wrong_shape(tmp_path, capsys):
    p = tmp_path / "p.toml"
    p.write_text('base = "e6_shinkansen"\n[lqg]\nR = [1e-9, 1e-9, 1e-9]\n')
    assert main(["run", "--no-figures", "--params", str(p)]) == 2
    assert "'lqg.R'" in capsys.readouterr().err


def test_stale_model_folder_is_refused(tmp_path, capsys):
    folder = tmp_path / "model"
    shutil.copytree(ROOT / "generated", folder)
    doc = json.loads((folder / "model.json").read_text())
    doc["parameters"]["Ks"]["value"] = 400000.0     # edited by hand: matrices no longer match
    (folder / "model.json").write_text(json.dumps(doc))
    assert main(["run", "--no-figures", "--model", str(folder)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "model.json: does not match flexrail-manifest.json" in err[0]


def test_model_folder_from_generate_is_used(tmp_path, capsys):
    folder = tmp_path / "model"
    shutil.copytree(ROOT / "generated", folder)
    assert main(["run", "--no-figures", "--model", str(folder)]) == 0
    assert str(folder) in capsys.readouterr().out


def test_zoh_simulation_of_the_pade_loop_equals_control_forced_response():
    import control
    import numpy as np

    from flexrail.runtime.control.unreduced import design
    from flexrail.runtime.control.lqg import closed_loop
    c = default_comparison()
    plant, lqg = design(c.params, c.systems)
    loop = closed_loop(plant, lqg)
    res = simulate(loop, lqg.noise_intensity, 5.0, 1e-3, seed=3)
    ref = control.forced_response(control.c2d(loop, 1e-3, "zoh"), res.t, res.inputs.T)
    want = np.asarray(ref.outputs).T
    scale = np.abs(want).max(axis=0)
    assert (np.abs(res.outputs - want).max(axis=0) / scale).max() < 1e-9


def test_analytic_psd_of_the_real_loop_integrates_to_the_lyapunov_variance():
    import numpy as np
    import scipy.integrate

    from flexrail.runtime.plant.simulate import analytic_psd
    c = default_comparison()
    plant = c.systems.plant()
    passive = plant.passive_system()
    W = np.array([[c.systems.W]])
    for name in ("az_center", "pitch_acc", "travel_front"):
        f = lambda x: analytic_psd(passive, W, name, None, np.array([x]))[0]  # noqa: E731
        var = sum(scipy.integrate.quad(f, lo, hi, limit=400, epsabs=0)[0]
                  for lo, hi in ((0, 1), (1, 10), (10, 100), (100, 2000)))
        assert var == pytest.approx(c.pade2["passive"][name] ** 2, rel=2e-3), name


def test_loaded_model_as_named_python_control_systems():
    from flexrail.runtime.model import load_model, systems
    s = systems(load_model(), default_parameters())
    veh, comb = s.vehicle_statespace(), s.combined_statespace()
    assert list(veh.state_labels) == list(s.states)
    assert veh.input_labels[:4] == ["zw1_dot", "zw2_dot", "zw3_dot", "zw4_dot"]
    assert veh.input_labels[-2:] == ["u1", "u2"] and veh.output_labels[0] == "az_center"
    assert comb.input_labels == ["gamma", "u1", "u2"]
    assert list(comb.state_labels) == list(s.combined_states)
    import numpy as np
    assert np.array_equal(comb.A, s.combined["A"])
    # the named sub-system from u1 to az_center is the D entry plus the dynamics
    sub = comb["az_center", "u1"]
    assert sub.D[0, 0] == s.combined["D"][0, 0]


def test_speeds_report_the_fixed_controller_and_a_retuned_one_on_the_exact_plant():
    """`run --speeds`: the fixed figures equal a direct exact-plant evaluation of the shipped
    controller at that speed; the retuned design there meets every target."""
    from dataclasses import replace

    from flexrail.runtime.report.comparison import Settings
    from flexrail.runtime.plant.exact import exact_rms, improvement
    from flexrail.runtime.model import load_model, systems
    params = default_parameters()
    c = compare(params, settings=Settings(front_points=0, speeds=(250.0,),
                                          schedule_evaluations=0))
    [row_] = c.speeds
    sys = systems(load_model(), replace(params, V=250.0 / 3.6))
    veh, trk = sys.exact_vehicle(), sys.track
    want = improvement(exact_rms(veh, trk).rms,
                       exact_rms(veh, trk, lagged(c.design.continuous,
                                                   params.actuator_bandwidth_hz),
                                 c.design.sensor_noise).rms)
    for k, v in want.items():
        assert row_.fixed[k] == pytest.approx(v, abs=1e-9), k
    assert row_.retuned_meets and row_.retuned["az_center"] >= 60.0
    assert not row_.fixed_meets          # the shipped design is tuned for 300 km/h
    # the scheduled family frozen at 250 km/h: the blend of the 240 and 280 km/h nodes,
    # against the family designed here on the whole default grid, judged by hand
    from flexrail.runtime.control.schedule import DEFAULT_SPEEDS_KMH, design_family
    fam = design_family(params, None, DEFAULT_SPEEDS_KMH, (0.0,), evaluations=0, dt=None)
    want_s = improvement(exact_rms(veh, trk).rms,
                         exact_rms(veh, trk, lagged(fam.controller(250.0, 0.0),
                                                    params.actuator_bandwidth_hz),
                                   c.design.sensor_noise).rms)
    for k, v in want_s.items():
        assert row_.scheduled[k] == pytest.approx(v, abs=1e-9), k
