"""The scheduled family at 1 ms (control/schedule_discrete.py) on the small family of
conftest (280, 320 km/h x empty, full), against independent sources: the local 1 ms
LQG/LTR designed apart by design_robust at each node (put in the schedule's coordinates
here), scipy's matrix exponential and python-control's c2d of the node's continuous model,
a bilinear blend and current-estimator controller written out by hand, and the frozen
sampled-data loop's poles from python-control (c2d of the actuated vehicle, feedback)."""

from __future__ import annotations

from reference import loaded_point

import math
from dataclasses import replace

import control
import numpy as np
import pytest
import scipy.linalg

from flexrail.errors import ParameterError
from flexrail.runtime.control.margins import input_loop
from flexrail.runtime.control.robust import design_robust
from flexrail.runtime.control.schedule import DISCRETE_RULE
from flexrail.runtime.model import systems
from flexrail.runtime.plant.actuator import actuated_vehicle

DT = 1e-3
KEYS = ("Phi", "Gu", "C1", "K", "M")


_point = loaded_point         # tests/reference.py, by hand


def _close(a, b, tol=1e-12):
    a, b = np.asarray(a), np.asarray(b)
    assert a.shape == b.shape
    err = np.max(np.abs(a - b), initial=0.0) / max(np.max(np.abs(b), initial=0.0), 1e-300)
    assert err <= tol, err


def _scale(states, delays):
    """sqrt(tau_k) on the Padé states of wheel k (names xhat_d<k>_<i> or d<k>_<i>)."""
    T = np.ones(len(states))
    for n, name in enumerate(states):
        s = name.removeprefix("xhat_")
        if s[0] == "d" and s[1].isdigit():
            T[n] = math.sqrt(delays[int(s[1]) - 1])
    return T


def _by_hand(m):
    """The current estimator of (Phi, Gu, C1, K, M) and its 80 Hz first-order roll-off on
    each command (u = p u[k-1] + (1 - p) v), written out."""
    n = m["Phi"].shape[0]
    F = m["Phi"] - m["Gu"] @ m["K"]
    E = np.eye(n) - m["M"] @ m["C1"]
    A, B, C, D = F @ E, F @ m["M"], -m["K"] @ E, -m["K"] @ m["M"]
    p = math.exp(-2.0 * math.pi * 80.0 * DT)
    nu = C.shape[0]
    return (np.block([[A, np.zeros((n, nu))], [(1 - p) * C, p * np.eye(nu)]]),
            np.vstack([B, (1 - p) * D]), np.hstack([(1 - p) * C, p * np.eye(nu)]),
            (1 - p) * D)


def test_at_each_node_the_1ms_schedule_is_the_local_1ms_design(small_family):
    """design_robust(dt=1 ms) at the node, with the node's weights, in the schedule's
    coordinates: equal to 1e-12 of each matrix's largest entry; and the same transfer
    function at a few frequencies (no change of coordinates)."""
    base, model, fam = small_family
    assert fam.dt == DT and fam.discrete_rule == DISCRETE_RULE
    for i, s in enumerate(fam.speeds_kmh):
        for j, p in enumerate(fam.payloads):
            pt = _point(base, s, p)
            sy = systems(model, pt)
            local = design_robust(pt, sy, fam.node(i, j).weights, dt=DT).discrete
            T = _scale(local.states, sy.track.delays)
            got = fam.discrete_controller(s, p)
            assert fam.rolloff_hz == 80.0          # the preset's 1 ms roll-off, two states
            assert got.dt == DT and got.n_states == local.n_states == 56
            _close(got.A, local.A * T[None, :] / T[:, None])
            _close(got.B, local.B / T[:, None])
            _close(got.C, local.C * T[None, :])
            _close(got.D, local.D)
            for w in (0.5, 6.0, 60.0):
                z = np.exp(1j * w * DT)
                H = [c.C @ np.linalg.solve(z * np.eye(c.n_states) - c.A, c.B) + c.D
                     for c in (got, local)]
                _close(H[0], H[1], 1e-9)


def test_each_nodes_sampled_model_is_the_zoh_of_its_continuous_model(small_family):
    """Phi, Gu of a node (schedule coordinates) against scipy's expm of the node's
    continuous A, Bu in the same coordinates, and python-control's c2d; C1 unchanged."""
    _, _, fam = small_family
    for node in fam.nodes:
        n, m = node.Bu.shape
        X = np.zeros((n + m, n + m))
        X[:n, :n], X[:n, n:] = node.A, node.Bu
        E = scipy.linalg.expm(X * DT)
        _close(node.discrete.Phi, E[:n, :n], 1e-11)
        _close(node.discrete.Gu, E[:n, n:], 1e-11)
        d = control.c2d(control.ss(node.A, node.Bu, node.C1, 0.0), DT, "zoh")
        _close(node.discrete.Phi, d.A, 1e-10)
        _close(node.discrete.Gu, d.B, 1e-10)
        _close(node.discrete.C1, node.C1, 0.0)


def test_between_nodes_the_1ms_blend_is_the_hand_average(small_family):
    _, _, fam = small_family
    nd = {(i, j): fam.node(i, j).discrete for i in range(2) for j in range(2)}
    # (290, 0.25): weight 0.25 on 320 km/h, 0.25 on the full car
    a, b = (290.0 - 280.0) / 40.0, 0.25
    hand = {k: (1 - a) * (1 - b) * getattr(nd[0, 0], k) + (1 - a) * b * getattr(nd[0, 1], k)
            + a * (1 - b) * getattr(nd[1, 0], k) + a * b * getattr(nd[1, 1], k) for k in KEYS}
    got = fam.discrete_matrices(290.0, 0.25)
    for k in KEYS:
        _close(got[k], hand[k], 1e-14)
    c = fam.discrete_controller(290.0, 0.25)
    for g, h in zip((c.A, c.B, c.C, c.D), _by_hand(hand)):
        _close(g, h, 1e-13)
    # clamped outside the grid: the edge node itself
    for (s, p), (i, j) in (((250.0, -1.0), (0, 0)), ((400.0, 2.0), (1, 1))):
        got = fam.discrete_matrices(s, p)
        for k in KEYS:
            assert np.array_equal(got[k], getattr(nd[i, j], k))
    with pytest.raises(ParameterError):
        fam.discrete_controller(300.0, math.nan)


def test_frozen_sampled_data_loops_between_nodes_are_stable(small_family):
    """On a fine grid (every 2.5 km/h x 9 payloads): input_loop(...).is_stable() with the
    20 Hz actuators; and independently the poles of python-control's feedback of the
    actuated vehicle sampled by c2d (ZOH) and the scheduled controller, inside the unit
    circle, their largest modulus equal to input_loop's closed-loop matrix's."""
    base, model, fam = small_family
    worst = 0.0
    for s in np.arange(280.0, 320.01, 2.5):
        for p in np.linspace(0.0, 1.0, 9):
            c = fam.discrete_controller(s, p)
            v = systems(model, _point(base, s, p)).exact_vehicle()
            loop = input_loop(v, c, 20.0)
            assert loop.is_stable(), (s, p)
            if s % 10.0 == 0.0 and p in (0.0, 0.5, 1.0):
                va = actuated_vehicle(v, 20.0)
                P = control.c2d(control.ss(va.A, va.B3, va.C1, va.D1), DT, "zoh")
                K = control.ss(c.A, c.B, c.C, c.D, DT)
                rho = float(np.max(np.abs(control.feedback(P, K, sign=+1).poles())))
                mine = float(np.max(np.abs(np.linalg.eigvals(loop.closed_loop_matrix()))))
                assert rho < 1.0 and rho == pytest.approx(mine, abs=1e-9)
                worst = max(worst, rho)
    assert worst < 0.9995


def test_family_arrays_hold_the_1ms_nodes(small_family):
    _, _, fam = small_family
    a = fam.arrays()
    assert a["dt"] == DT and a["discrete_rule"] == "current-estimator-bilinear"
    n = len(fam.states)
    assert a["discrete"]["Phi"].shape == (2, 2, n, n)
    assert a["discrete"]["M"].shape == (2, 2, n, 4)
    assert np.array_equal(a["discrete"]["K"][1, 0], fam.node(1, 0).discrete.K)
