"""Disk margins and the actuator-bandwidth range (control/margins.py) against sources that
do not share its code: closed forms of first-order loops (continuous and discrete), a
closed-form stability boundary in the actuator bandwidth, and python-control's
``disk_margins`` on the robust design's loop."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flexrail.runtime.control.margins import (BandwidthRange, InputLoop, bandwidth_range,
                                              disk_gain_phase, disk_margins, input_loop)
from flexrail.runtime.plant.blocks import LinearController, Vehicle


def _static_gain(k, dt=None) -> LinearController:
    """u = -diag(k) y, no states."""
    m = len(k)
    return LinearController(np.zeros((0, 0)), np.zeros((0, m)), np.zeros((m, 0)),
                            -np.diag(k), tuple(f"y{i}" for i in range(m)),
                            tuple(f"u{i + 1}" for i in range(m)), dt)


@pytest.mark.parametrize("loops", [((3.0, -1.0), (10.0, 2.0)), ((1.5, -0.5), (40.0, -4.0))])
def test_disk_margin_of_k_over_s_plus_a_is_its_closed_form(loops):
    # L_i = k_i/(s + a_i): M = S - 1/2 = (s + a - k) / (2 (s + a + k)), largest at
    # s = 0 or s -> inf: alpha = min(2, 2 (k + a) / |k - a|); diagonal: simultaneous = min
    k = [kk for kk, _ in loops]
    a = [aa for _, aa in loops]
    loop = InputLoop(-np.diag(a), np.eye(2), np.eye(2), np.zeros((2, 2)), _static_gain(k))
    dm = disk_margins(loop, 2 * np.pi * np.geomspace(1e-4, 1e5, 400))
    want = [min(2.0, 2.0 * (kk + aa) / abs(kk - aa)) for kk, aa in loops]
    np.testing.assert_allclose(dm.loop_at_a_time, want, rtol=1e-6)
    assert dm.simultaneous == pytest.approx(min(want), rel=1e-6)
    assert dm.unstructured == pytest.approx(min(want), rel=1e-6)   # diagonal: sigma = mu


def test_discrete_disk_margin_of_k_over_z_minus_p_is_its_closed_form():
    # L = k/(z - p): M = (z - p - k) / (2 (z - p + k)), a Moebius map whose modulus on the
    # unit circle is extreme at z = +-1 (both on the grid: omega = 0 and Nyquist)
    p, k, dt = np.array([0.9, -0.3]), np.array([0.5, 0.4]), 1e-3
    loop = InputLoop(np.diag(p), np.eye(2), np.eye(2), np.zeros((2, 2)), _static_gain(k, dt))
    dm = disk_margins(loop)
    peak = np.maximum(np.abs(1 - p - k) / np.abs(1 - p + k),
                      np.abs(1 + p + k) / np.abs(1 + p - k)) / 2
    np.testing.assert_allclose(dm.loop_at_a_time, 1.0 / peak, rtol=1e-12)
    assert dm.simultaneous == pytest.approx(float(np.min(1.0 / peak)), rel=1e-12)
    assert dm.dt == dt


def test_unstable_nominal_loop_has_no_margins():
    loop = InputLoop(np.diag([1.0]), np.eye(1), np.eye(1), np.zeros((1, 1)),
                     _static_gain([0.5]))
    dm = disk_margins(loop)
    assert not dm.stable and math.isnan(dm.loop_at_a_time[0]) and math.isnan(dm.simultaneous)


def test_guaranteed_gain_and_phase_of_alpha():
    # alpha = 1: gain (1.5/0.5) = 3 -> 9.54 dB, phase 2 atan(0.5) = 53.13 deg
    g, p = disk_gain_phase(1.0)
    assert g == pytest.approx(20 * math.log10(3.0), rel=1e-14)
    assert p == pytest.approx(53.130102354156, rel=1e-12)
    assert disk_gain_phase(2.5)[0] == math.inf
    assert all(math.isnan(x) for x in disk_gain_phase(math.nan))


def _scalar_vehicle(a: float) -> Vehicle:
    z = np.zeros((1, 4))
    return Vehicle(np.array([[a]]), z, z, np.eye(1), np.eye(1), np.zeros((1, 1)), np.eye(1),
                   np.zeros((1, 1)), ("x",), ("y0",), ("z",), ("u1",))


def test_bandwidth_range_finds_the_closed_form_boundary():
    # P = 1/(s - p), u = -k y, actuator w/(s + w):  s^2 + (w - p) s + w (k - p):
    # stable iff w > p (k > p): the smallest bandwidth is p / 2 pi, the largest ideal
    p, k = 30.0, 200.0
    r = bandwidth_range(_scalar_vehicle(p), _static_gain([k]), around_hz=20.0)
    assert isinstance(r, BandwidthRange)
    assert r.min_hz == pytest.approx(p / (2 * math.pi), rel=0.011)
    assert r.min_hz >= p / (2 * math.pi)          # the reported edge is a stable one
    assert r.max_hz == math.inf and r.ideal_stable and r.covers(10.0, math.inf)
    assert all(b < p / (2 * math.pi) for b in r.unstable_hz)


# ---------------------------------------------------------------- python-control
@pytest.fixture(scope="module")
def robust_loop():
    from flexrail.params import load_parameters
    from flexrail.runtime.control.robust import design_robust
    from flexrail.runtime.model import load_model, systems
    params = load_parameters()
    sys_ = systems(load_model(), params)
    v = sys_.exact_vehicle()
    c = design_robust(params, sys_, dt=None).continuous
    return v, c, input_loop(v, c, 20.0)


def _control_loop_at(loop: InputLoop, i: int):
    """python-control's SISO loop broken at input i, the other input's loop closed:
    plant and controller in series (u -> u_c), channel j closed by u_j = u_c,j."""
    import control
    c = loop.controller
    Ms = control.ss(control.series(control.ss(loop.A, loop.B, loop.C, loop.D),
                                   control.ss(c.A, c.B, c.C, c.D)))
    P = np.eye(2)
    P[i, i] = 0.0
    return control.ss(Ms.A + Ms.B @ P @ Ms.C, Ms.B[:, i:i + 1], -Ms.C[i:i + 1], 0.0)


def test_loop_at_a_time_margins_equal_python_controls(robust_loop):
    import control
    _, _, loop = robust_loop
    dm = disk_margins(loop)
    omega = 2 * np.pi * np.geomspace(1e-2, 2e3, 3000)
    for i in range(2):
        a, g, p = control.disk_margins(_control_loop_at(loop, i), omega)
        assert dm.loop_at_a_time[i] == pytest.approx(float(a), rel=1e-3)
        assert dm.loop_at_a_time[i] <= float(a) * (1 + 1e-9)    # refined: the larger peak
        gain, phase = disk_gain_phase(dm.loop_at_a_time[i])
        assert gain == pytest.approx(float(g), rel=2e-3)
        assert phase == pytest.approx(float(p), rel=2e-3)


def test_simultaneous_margin_equals_python_controls_mu(robust_loop):
    pytest.importorskip("slycot", reason="python-control's MIMO disk_margins needs slycot")
    import control
    _, _, loop = robust_loop
    c = loop.controller
    L = -control.ss(c.A, c.B, c.C, c.D) * control.ss(loop.A, loop.B, loop.C, loop.D)
    a = control.disk_margins(L, 2 * np.pi * np.geomspace(1e-2, 2e3, 3000))[0]
    assert disk_margins(loop).simultaneous == pytest.approx(float(np.min(a)), rel=1e-3)
