"""The controller family scheduled on speed and payload (control/schedule.py), on a tiny
grid (280, 320 km/h × empty, full; the rule's weights, no tune), against independent
sources: the local controller designed apart by the LQG/LTR route at the node, the
hand-computed bilinear average of the nodes' matrices, and the frozen loop's poles from
python-control's ``feedback`` of the plant and the controller."""

from __future__ import annotations

from reference import loaded_point

import math
from dataclasses import replace

import numpy as np
import pytest

from flexrail.errors import ParameterError
from flexrail.params import FULL_PAYLOAD_KG, load_parameters, preset_path
from flexrail.runtime.control.robust import design_robust, weights_of
from flexrail.runtime.control.envelope import (AIM, MUST, PointResult, judge_point,
                                               operating_point)
from flexrail.runtime.control.schedule import RULE
from flexrail.runtime.model import systems
from flexrail.runtime.plant.actuator import actuated_vehicle, with_actuator_lag
from flexrail.runtime.plant.exact import exact_rms

SPEEDS, PAYLOADS = (280.0, 320.0), (0.0, 1.0)
KEYS = ("A", "Bu", "C1", "K", "L")


@pytest.fixture(scope="module")
def tiny(small_family):
    """conftest's session family (the same grid, the rule's weights, no tune)."""
    base, model, fam = small_family
    assert (fam.speeds_kmh, fam.payloads) == (SPEEDS, PAYLOADS)
    return base, model, fam


_point = loaded_point         # tests/reference.py, by hand


def _close(a, b, tol=1e-12):
    a, b = np.asarray(a), np.asarray(b)
    assert a.shape == b.shape
    assert np.max(np.abs(a - b)) <= tol * max(np.max(np.abs(b)), 1e-300)


def test_the_payload_is_a_full_car_of_4800_kg_as_written_here():
    base = load_parameters(preset_path("ltr_20hz"))
    assert FULL_PAYLOAD_KG == 4800.0
    p, q = operating_point(base, 250.0, 0.5), _point(base, 250.0, 0.5)
    assert p.V == q.V and dict(p.vehicle) == dict(q.vehicle)
    with pytest.raises(ParameterError, match="speed_kmh"):
        operating_point(base, 0.0, 0.0)
    with pytest.raises(ParameterError, match="payload"):
        operating_point(base, 300.0, -0.1)


def test_node_weights_follow_the_passive_normalised_rule(tiny):
    base, model, fam = tiny
    ref_sys = systems(model, _point(base, 300.0, 0.0))
    ref = exact_rms(ref_sys.exact_vehicle(), ref_sys.track).rms
    w0 = weights_of(base)
    for i, s in enumerate(SPEEDS):
        for j, p in enumerate(PAYLOADS):
            sy = systems(model, _point(base, s, p))
            pas = exact_rms(sy.exact_vehicle(), sy.track).rms
            node = fam.node(i, j)
            assert node.adjust == (0.0,) * 7
            for (k, q), (k0, q0) in zip(node.weights.Q, w0.Q):
                assert k == k0 and q == pytest.approx(q0 * (ref[k] / pas[k]) ** 2, rel=1e-12)
            assert node.weights.R == w0.R and node.weights.ltr_q == w0.ltr_q


def test_at_each_node_the_schedule_is_the_local_design(tiny):
    """The local design made apart by design_robust with the node's weights, put in the
    schedule's coordinates here (Padé states of wheel k over sqrt(tau_k)): equal to 1e-12;
    its transfer function (no change of coordinates) equal too."""
    base, model, fam = tiny
    for i, s in enumerate(SPEEDS):
        for j, p in enumerate(PAYLOADS):
            pt = _point(base, s, p)
            sy = systems(model, pt)
            local = design_robust(pt, sy, fam.node(i, j).weights, dt=None).continuous
            T = np.ones(local.n_states)
            for n, name in enumerate(local.states):          # xhat_d<k>_<i>
                if name.startswith("xhat_d") and name[6].isdigit():
                    T[n] = math.sqrt(sy.track.delays[int(name[6]) - 1])
            got = fam.controller(s, p)
            _close(got.A, local.A * T[None, :] / T[:, None])
            _close(got.B, local.B / T[:, None])
            _close(got.C, local.C * T[None, :])
            assert not got.D.any()
            for w in (0.5, 6.0, 60.0):
                H = [c.C @ np.linalg.solve(1j * w * np.eye(c.n_states) - c.A, c.B)
                     for c in (got, local)]
                _close(H[0], H[1], 1e-9)


def test_between_nodes_the_blend_is_the_hand_average(tiny):
    _, _, fam = tiny
    n = {(i, j): fam.node(i, j) for i in range(2) for j in range(2)}
    mid = fam.matrices(300.0, 0.5)
    for k in KEYS:
        _close(mid[k], sum(getattr(v, k) for v in n.values()) / 4.0, 1e-14)
    edge = fam.matrices(300.0, 0.0)
    for k in KEYS:
        _close(edge[k], (getattr(n[0, 0], k) + getattr(n[1, 0], k)) / 2.0, 1e-14)
    # (290, 0.25): speed weight 0.25 on 320, payload weight 0.25 on full
    hand = {k: 0.75 * 0.75 * getattr(n[0, 0], k) + 0.75 * 0.25 * getattr(n[0, 1], k)
            + 0.25 * 0.75 * getattr(n[1, 0], k) + 0.25 * 0.25 * getattr(n[1, 1], k)
            for k in KEYS}
    c = fam.controller(290.0, 0.25)
    _close(c.A, hand["A"] - hand["Bu"] @ hand["K"] - hand["L"] @ hand["C1"], 1e-13)
    _close(c.B, hand["L"], 1e-14)
    _close(c.C, -hand["K"], 1e-14)


def test_outside_the_grid_the_schedule_holds_its_edge(tiny):
    _, _, fam = tiny
    for (s, p), (i, j) in (((250.0, 0.0), (0, 0)), ((400.0, 2.0), (1, 1)),
                           ((320.0, 1.0), (1, 1)), ((280.0, 0.0), (0, 0))):
        got = fam.matrices(s, p)
        for k in KEYS:
            assert np.array_equal(got[k], getattr(fam.node(i, j), k))
    with pytest.raises(ParameterError):
        fam.controller(math.nan, 0.0)


def test_family_arrays_hold_everything_the_controller_is_built_from(tiny):
    _, _, fam = tiny
    a = fam.arrays()
    assert a["rule"] == RULE == "observer-bilinear"
    assert tuple(a["speed_kmh"]) == SPEEDS and tuple(a["payload"]) == PAYLOADS
    n = len(a["states"])
    assert a["A"].shape == (2, 2, n, n) and a["L"].shape == (2, 2, n, 4)
    assert a["K"].shape == (2, 2, 2, n) and a["C1"].shape == (2, 2, 4, n)
    assert a["Q"].shape == (2, 2, len(a["Q_outputs"])) and a["R"].shape == (2, 2, 2)
    assert a["sensors"] == fam.sensors and a["actuators"] == ("u1", "u2")
    assert a["actuator_bandwidth_hz"] == 20.0
    # rebuilt from the arrays alone at a point: the family's controller
    t, u = (310.0 - 280.0) / 40.0, 0.6
    m = {k: (1 - t) * (1 - u) * a[k][0, 0] + (1 - t) * u * a[k][0, 1]
         + t * (1 - u) * a[k][1, 0] + t * u * a[k][1, 1] for k in KEYS}
    c = fam.controller(310.0, 0.6)
    _close(c.A, m["A"] - m["Bu"] @ m["K"] - m["L"] @ m["C1"], 1e-13)
    _close(c.B, m["L"], 1e-14)


def test_frozen_loops_between_nodes_are_stable_by_python_controls_feedback(tiny):
    """Plant (vehicle behind the 20 Hz actuators, commands to sensors) and the scheduled
    controller joined by control.feedback (u = controller(y), positive feedback) on a fine
    grid; its poles' largest real part is negative and equals judge_point's."""
    import control
    base, model, fam = tiny
    worst = -math.inf
    for s in np.arange(280.0, 320.1, 5.0):
        for p in (0.0, 0.25, 0.5, 0.75, 1.0):
            va = actuated_vehicle(systems(model, _point(base, s, p)).exact_vehicle(), 20.0)
            c = fam.controller(s, p)
            P = control.ss(va.A, va.B3, va.C1, va.D1)
            loop = control.feedback(P, control.ss(c.A, c.B, c.C, c.D), sign=+1)
            poles = loop.poles()
            assert poles.size == va.A.shape[0] + c.n_states
            abscissa = float(np.max(poles.real))
            worst = max(worst, abscissa)
            assert abscissa < 0.0, (s, p, abscissa)
            if s in (290.0, 300.0) and p == 0.5:
                r = judge_point(c, base, model, s, p, margins=False)
                assert r.spectral_abscissa == pytest.approx(abscissa, rel=1e-7)
    assert worst < -0.1


def test_judge_point_against_the_exact_plant_written_out(tiny):
    base, model, fam = tiny
    c = fam.controller(300.0, 0.5)
    r = judge_point(c, base, model, 300.0, 0.5)
    sy = systems(model, _point(base, 300.0, 0.5))
    v = sy.exact_vehicle()
    pas = exact_rms(v, sy.track).rms
    act = exact_rms(v, sy.track, with_actuator_lag(c, 20.0), base.lqg.sensor_noise).rms
    for k in ("az_center", "pitch_acc", "travel_front", "az_rear"):
        assert r.improvement[k] == pytest.approx(100.0 * (1.0 - act[k] / pas[k]), abs=1e-8)
    assert r.forces["u2"] == pytest.approx(act["u2"], rel=1e-9)
    assert r.stable and r.margins.stable
    # between the nodes the blend keeps the reductions the issue requires
    assert r.improvement["az_center"] >= MUST["az_center"]
    assert r.improvement["pitch_acc"] >= MUST["pitch_acc"]
    assert r.margins.smallest_loop_at_a_time >= 1.0 and r.margins.simultaneous >= 0.8


def test_shortfall_names_the_worst_target_in_points():
    imp = {"az_center": 55.0, "pitch_acc": 52.0, "travel_front": -9.0, "travel_rear": -4.0,
           "az_front": 30.0, "az_rear": 40.0}
    r = PointResult(300.0, 0.0, -1.0, imp, {"u1": 3000.0, "u2": 5000.0}, None)
    assert r.meets(MUST) and not r.meets(AIM)
    assert r.shortfall(AIM) == pytest.approx(5.0)
    r2 = replace(r, improvement=dict(imp, travel_rear=-12.5))
    assert not r2.meets(MUST) and r2.shortfall(MUST) == pytest.approx(2.5)
    assert PointResult(300.0, 0.0, 0.1, None, None, None).shortfall() == math.inf


def test_in_the_schedules_coordinates_the_delay_blocks_blend_exactly(tiny):
    """The Padé states divided by sqrt(tau): their rows and columns of the design model are
    linear in the speed (A0/tau, B0/tau), so the blend at 300 km/h is the design model
    built there to rounding; in the model's own coordinates (B0/sqrt(tau)) it is not."""
    from flexrail.runtime.control.design_model import design_plant
    from flexrail.runtime.control.robust import actuator_design_model
    base, model, fam = tiny
    sy = systems(model, _point(base, 300.0, 0.0))
    plant = actuator_design_model(design_plant(sy, 12), len(sy.states), 20.0)
    d = [n for n, s in enumerate(plant.states) if s[0] == "d" and s[1].isdigit()]
    T = np.ones(len(plant.states))
    for n in d:
        T[n] = math.sqrt(sy.track.delays[int(plant.states[n][1]) - 1])
    want = plant.A * T[None, :] / T[:, None]
    got = fam.matrices(300.0, 0.0)["A"]
    _close(got[d, :], want[d, :], 1e-12)
    _close(got[:, d], want[:, d], 1e-12)
    own = [fam.node(i, 0) for i in (0, 1)]
    raw = sum(0.5 * n.A[np.ix_(d, range(len(T)))] * n.scale[d, None] / n.scale[None, :]
              for n in own)
    err = np.max(np.abs(raw - plant.A[d, :])) / np.max(np.abs(plant.A[d, :]))
    assert err > 1e-5
