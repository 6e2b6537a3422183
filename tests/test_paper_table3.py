"""The paper's Table III under flexrail's reading of its track input (presets/paper_table3).

What is shown: ``flexrail run --preset paper_table3`` prints, in its labelled Padé-2
section, passive figures within 5 % of each of the four numbers the paper prints; the
reading is the stated one (the FRA corner over 2π, the printed double cut-off, Padé 2) and
the test can fail (the corner as DESIGN.md reads it misses Table III); the default preset
and its figures are unchanged; a bad preset name is one line and exit 2.
"""

from __future__ import annotations

import json
import math

import pytest

from flexrail.cli import main
from flexrail.params import load_parameters, preset_path
from flexrail.runtime.report.comparison import pade_loop_rms
from flexrail.runtime.control.design import design_plant
from flexrail.runtime.plant.exact import exact_rms
from flexrail.runtime.model import load_model, systems

OUTPUTS = ("az_center", "pitch_acc", "travel_front", "travel_rear")
# Khadanga & Lee, Table III, "Passive", as printed (SI units assumed)
PRINTED_PASSIVE = {"az_center": 2.4569, "pitch_acc": 0.2810, "travel_front": 0.0278,
                   "travel_rear": 0.0264}


def _pade_passive(params) -> dict[str, float]:
    """The passive column of `flexrail run`'s Padé section (comparison._compare's call)."""
    sys = systems(load_model(), params)
    return pade_loop_rms(design_plant(sys, params.pade_order), None, None)


def _off(rms) -> dict[str, float]:
    return {k: rms[k] / PRINTED_PASSIVE[k] - 1.0 for k in OUTPUTS}


def test_run_with_the_preset_gives_table_iii_passive_within_5_percent(tmp_path, capsys):
    out = tmp_path / "r.json"
    assert main(["run", "--preset", "paper_table3", "--no-figures", "--front", "0",
                 "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "paper_table3, 345 km/h" in text and "Pade order 2 (NOT the vehicle)" in text
    doc = json.loads(out.read_text())
    assert doc["pade_design_model"]["pade_order"] == 2
    off = _off(doc["pade_design_model"]["rms"]["passive"])
    assert all(abs(v) < 0.05 for v in off.values()), off
    # the judge (exact delays) differs from the paper's model mostly in pitch
    exact = _off(doc["rms"]["passive"])
    assert exact["pitch_acc"] < -0.10 and all(abs(exact[k]) < 0.05 for k in OUTPUTS
                                              if k != "pitch_acc"), exact


def test_the_reading_is_the_stated_one():
    p = load_parameters(preset_path("paper_table3"))
    assert p.spectrum.Omega_c == pytest.approx(0.8245 / (2 * math.pi), abs=1e-6)
    assert p.spectrum.Omega_s == p.spectrum.Omega_c       # the printed denominator
    assert p.pade_order == 2 and p.speed_kmh == pytest.approx(345.0)
    corner_hz = p.V * p.spectrum.Omega_c / (2 * math.pi)
    assert 1.9 < corner_hz < 2.1
    # only the track and the speed differ from the default
    d = load_parameters()
    assert p.vehicle == d.vehicle and p.modes == d.modes and p.lqg == d.lqg


@pytest.mark.parametrize("corner", [
    ["Omega_c=0.8245", "Omega_s=0.8245"],            # the FRA corner in rad/m, printed form
    ["Omega_c=0.131223", "Omega_s=0.069710"],        # both FRA corners over 2 pi
])
def test_another_reading_of_the_corner_misses_table_iii(corner):
    """The acceptance test can fail: with the corner planted elsewhere (amplitude refitted,
    so only the ratios count) at least one number is off by more than 5 %."""
    p = load_parameters(preset_path("paper_table3"), corner)
    off = _off(_pade_passive(p))
    logs = [math.log1p(v) for v in off.values()]
    mean = sum(logs) / len(logs)                       # the best amplitude for this shape
    assert max(abs(math.expm1(v - mean)) for v in logs) > 0.05, off


def test_default_preset_and_its_figures_are_unchanged(capsys):
    default = load_parameters()
    assert load_parameters(preset_path("e6_shinkansen")) == default
    assert (default.speed_kmh, default.spectrum.name, default.pade_order) == (300.0, "FRA6", 2)
    pade = _pade_passive(default)
    # measured before --preset existed (commit e4f5bff)
    want = {"az_center": 0.66504844, "pitch_acc": 0.03569772, "travel_front": 0.00211895,
            "travel_rear": 0.00212692}
    for k in OUTPUTS:
        assert pade[k] == pytest.approx(want[k], rel=1e-6), k
    # README, "What the paper's second-order Padé delays cost": order 2 against exact
    sys = systems(load_model(), default)
    exact = exact_rms(sys.exact_vehicle(), sys.track).rms
    readme = {"az_center": 3.1, "pitch_acc": 33.7, "travel_front": 0.8, "travel_rear": 4.5}
    for k in OUTPUTS:
        assert round(100 * (pade[k] / exact[k] - 1), 1) == readme[k], k


@pytest.mark.parametrize("name", ["nope", "track_spectra", "paper_table3.toml", ""])
def test_a_bad_preset_name_is_one_line_and_exit_2(name, capsys):
    assert main(["track-report", "--preset", name]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"'--preset' = '{name}'" in err
    assert "must be one of e6_shinkansen, ltr_20hz, paper_lqg, paper_table3" in err


def test_preset_and_params_together_are_refused(tmp_path, capsys):
    assert main(["run", "--preset", "paper_table3", "--params", str(tmp_path / "p.toml")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "not allowed with argument --preset" in err
