"""``flexrail-controller/2`` (control/schedule_file.py): the small family of conftest
written, turned into JSON text and read back; the numbers checked against the family
they came from, bit for bit; a controller rebuilt from the JSON alone with numpy (a hand
bilinear blend and the current estimator written out here) equal to the family's; the
strict reader's one-line refusals; and ``flexrail export-controller --schedule --json``
in-process: the file it writes, its exit status 2 on bad options."""

from __future__ import annotations

import copy
import json
import math

import numpy as np
import pytest

from flexrail.cli import main
from flexrail.errors import ModelError
from flexrail.runtime.control.schedule_file import (FORMAT, family_document,
                                                    read_family_document)


@pytest.fixture(scope="module")
def doc(small_family):
    return json.loads(json.dumps(family_document(small_family[2], {"note": "test"})))


def test_round_trip_is_bit_for_bit(small_family, doc):
    fam = small_family[2]
    assert doc["format"] == FORMAT == "flexrail-controller/2"
    back = read_family_document(doc)
    assert back.speeds_kmh == fam.speeds_kmh and back.payloads == fam.payloads
    assert (back.states, back.sensors, back.actuators) == (fam.states, fam.sensors,
                                                           fam.actuators)
    assert back.dt == fam.dt == 1e-3 and back.rule == fam.rule
    assert back.actuator_bandwidth_hz == fam.actuator_bandwidth_hz
    for a, b in zip(back.nodes, fam.nodes):
        for k in ("A", "Bu", "C1", "K", "L", "scale"):
            assert np.array_equal(getattr(a, k), getattr(b, k)), k
        for k in ("Phi", "Gu", "C1", "K", "M"):
            assert np.array_equal(getattr(a.discrete, k), getattr(b.discrete, k)), k
        assert a.weights == b.weights and a.adjust == b.adjust
        assert a.delays == b.delays and a.passive == b.passive
    for s, p in ((281.3, 0.37), (300.0, 1.0), (400.0, -1.0)):
        for f in ("controller", "discrete_controller"):
            c1, c2 = getattr(back, f)(s, p), getattr(fam, f)(s, p)
            for k in ("A", "B", "C", "D"):
                assert np.array_equal(getattr(c1, k), getattr(c2, k))
    assert json.dumps(family_document(back, {"note": "test"})) == json.dumps(doc)


def test_a_user_rebuilds_the_1ms_controller_from_the_json_alone(small_family, doc):
    """Only json and numpy: the node order and the rule as the document states them."""
    fam = small_family[2]
    sp, pl = doc["schedule"]["speed_kmh"], doc["schedule"]["payload"]
    v, p = 305.0, 0.8
    a, b = (v - sp[0]) / (sp[1] - sp[0]), (p - pl[0]) / (pl[1] - pl[0])
    w = {(0, 0): (1 - a) * (1 - b), (0, 1): (1 - a) * b, (1, 0): a * (1 - b), (1, 1): a * b}
    m = {k: sum(wt * np.array(doc["nodes"][i * len(pl) + j]["discrete"][k])
                for (i, j), wt in w.items()) for k in ("Phi", "Gu", "C1", "K", "M")}
    n = len(doc["states"])
    F = m["Phi"] - m["Gu"] @ m["K"]
    E = np.eye(n) - m["M"] @ m["C1"]
    A, B, C, D = F @ E, F @ m["M"], -m["K"] @ E, -m["K"] @ m["M"]
    # then each command's first-order roll-off, u = r u[k-1] + (1 - r) v
    r = math.exp(-2.0 * math.pi * doc["discrete_rolloff_hz"] * doc["dt"])
    I2 = np.eye(len(doc["actuators"]))
    A = np.block([[A, np.zeros((n, 2))], [(1 - r) * C, r * I2]])
    B, C, D = np.vstack([B, (1 - r) * D]), np.hstack([(1 - r) * C, r * I2]), (1 - r) * D
    c = fam.discrete_controller(v, p)
    assert doc["discrete_rolloff_hz"] == 80.0
    for got, want in ((c.A, A), (c.B, B), (c.C, C), (c.D, D)):
        assert np.max(np.abs(got - want)) <= 1e-13 * np.max(np.abs(want))
    assert doc["dt"] == 1e-3 and doc["rule"]["discrete"] == "current-estimator-bilinear"


def _edit(doc, path, value):
    d = copy.deepcopy(doc)
    t = d
    for k in path[:-1]:
        t = t[k]
    if value is KeyError:
        del t[path[-1]]
    else:
        t[path[-1]] = value
    return d


@pytest.mark.parametrize("path, value, words", [
    (("format",), "flexrail-controller/1", "format 'flexrail-controller/1', expected"),
    (("sensors",), [], "sensors"),
    (("states",), ["a", "a"], "states has repeated names"),
    (("schedule", "speed_kmh"), [320.0, 280.0], "strictly increasing"),
    (("schedule", "payload"), [0.0, 1.5], "schedule.payload[1] = 1.5"),
    (("dt",), 0.5, "dt = 0.5"),
    (("rule", "discrete"), "switching", "rule.discrete = 'switching'"),
    (("nodes",), [], "nodes must be a list of 4 nodes"),
    (("nodes", 1, "payload"), 0.0, "nodes[1].payload = 0.0, expected 1.0"),
    (("nodes", 2, "scale", 3), -1.0, "nodes[2].scale[3] = -1.0"),
    (("nodes", 2, "scale", 0), 0.0, "nodes[2].scale[0] = 0.0, expected a finite number > 0"),
    (("nodes", 2, "delays"), [0.0, 1.0], "nodes[2].delays must be a list of 4 numbers"),
    (("nodes", 0, "discrete", "Phi", 0, 0), math.nan, "non-finite"),
    (("nodes", 0, "discrete", "M", 2), [1.0], "ragged"),
    (("nodes", 3, "continuous", "K"), [[1.0]], "nodes[3].continuous.K has shape (1, 1)"),
    (("nodes", 3, "continuous", "L", 0, 1), "x", "nodes[3].continuous.L[0][1] = 'x'"),
    (("nodes", 1, "discrete"), KeyError, "nodes[1].discrete must be a table"),
    (("nodes", 0, "weights", "R", 0), -1.0, "nodes[0].weights"),
    (("nodes", 0, "adjust"), {}, "nodes[0].adjust must name the knobs"),
    (("discrete_rolloff_hz",), -1.0, "discrete_rolloff_hz = -1.0"),
    (("discrete_rolloff_hz",), 50.0, "every node's weights with the family's roll-off"),
    (("nodes", 0, "continuous", "A", 0, 0), 1.0, "does not match the numbers"),
])
def test_the_reader_refuses_a_bad_document_in_one_line(doc, path, value, words):
    with pytest.raises(ModelError) as e:
        read_family_document(_edit(doc, path, value))
    msg = str(e.value)
    assert words in msg and "\n" not in msg and msg.startswith("controller file: ")


def test_export_controller_schedule_writes_the_json(tmp_path, capsys):
    out = tmp_path / "family.json"
    assert main(["export-controller", "--preset", "ltr_20hz", "--schedule",
                 "--schedule-speeds", "280,320", "--schedule-payloads", "0,1",
                 "--schedule-evaluations", "0", "--json", str(out)]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["family.json"]
    fam = read_family_document(json.loads(out.read_text()))
    assert fam.speeds_kmh == (280.0, 320.0) and fam.dt == 1e-3
    assert "stable" in capsys.readouterr().out


@pytest.mark.parametrize("argv, words", [
    (["--schedule", "--schedule-speeds", "280,abc"], "--schedule-speeds"),
    (["--schedule", "--schedule-speeds", "320,280"], "strictly increasing"),
    (["--schedule", "--schedule-payloads", "0,2"], "--schedule-payloads"),
    (["--schedule", "--schedule-evaluations", "-1"], "--schedule-evaluations"),
    (["--schedule-speeds", "280,320"], "only with --schedule"),
])
def test_export_controller_schedule_bad_options_exit_2(tmp_path, capsys, argv, words):
    assert main(["export-controller", "--json", str(tmp_path / "x.json")] + argv) == 2
    err = capsys.readouterr().err
    assert words in err and err.count("\n") == 1
    assert not (tmp_path / "x.json").exists()


def test_a_sweep_evaluates_the_family_frozen_at_each_point(tmp_path, small_family):
    """issue 18: ``fixed = "<a flexrail-controller/2 file>"`` in a sweep spec evaluates the
    scheduled family at each point's speed and payload.  Against a direct evaluation: the
    family read back from the file, frozen at the point, behind the hand-written 20 Hz
    lags of tests/reference.py on the vehicle loaded by hand."""
    import csv

    from reference import lagged, loaded_point

    from flexrail.runtime.control.schedule_file import read_family_document
    from flexrail.runtime.model import systems
    from flexrail.runtime.plant.exact import exact_rms
    base, model, fam = small_family
    path = tmp_path / "family.json"
    path.write_text(json.dumps(family_document(fam, {"note": "test"})))
    spec = tmp_path / "spec.toml"
    spec.write_text('base = "e6_shinkansen"\n[axes]\nspeed_kmh = [290.0, 320.0]\n'
                    'payload = [0.5]\n[compute]\npassive = true\n'
                    f'fixed = "{path}"\nredesigned = false\n')
    assert main(["sweep", str(spec), "--out", str(tmp_path / "sw"), "--jobs", "1",
                 "--no-progress"]) == 0
    rows = list(csv.DictReader(open(tmp_path / "sw" / "results.csv")))
    assert len(rows) == 2
    back = read_family_document(json.loads(path.read_text()))
    for row in rows:
        speed, payload = float(row["speed_kmh"]), float(row["payload"])
        sys_ = systems(model, loaded_point(base, speed, payload))
        ctrl = back.controller(speed, payload)
        want = exact_rms(sys_.exact_vehicle(), sys_.track, lagged(ctrl, 20.0),
                         base.lqg.sensor_noise).rms
        for k in ("az_center", "pitch_acc", "travel_front", "u1"):
            assert float(row[f"fixed.{k}"]) == pytest.approx(want[k], rel=1e-9), (speed, k)
    # at 290 km/h the blend differs from either node's controller: not a node in disguise
    a, b = back.controller(290.0, 0.5), back.controller(320.0, 0.5)
    assert not np.allclose(a.A, b.A)
