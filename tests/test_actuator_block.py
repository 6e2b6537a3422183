"""The actuator block, derived in derive/actuator.py and generated with the other blocks,
against hand solutions of tau f' + f = u_c (tau = 1/(2 pi f_a)): the block's numbers, its
step response, its -3 dB corner, and the generated C beside the generated Python."""

from __future__ import annotations

import ctypes
import json
import math

import numpy as np
import pytest
import scipy.linalg

from cbuild import COMMITTED, GCC, run
from conftest import ROOT

from flexrail.generated import flexrail_model


def _block(bw):
    return {k: np.asarray(v) for k, v in
            flexrail_model.actuator_blocks({"actuator_bandwidth_hz": bw}).items()}


@pytest.mark.parametrize("bw", [0.1, 10.0, 20.0, 37.5, 1e5])
def test_generated_python_block_is_the_first_order_lag(bw):
    b = _block(bw)
    w = 2.0 * math.pi * bw                      # by hand: the corner in rad/s
    np.testing.assert_allclose(b["Aa"], -w * np.eye(2), rtol=1e-15)
    np.testing.assert_allclose(b["Ba"], w * np.eye(2), rtol=1e-15)
    np.testing.assert_array_equal(b["Ca"], np.eye(2))


@pytest.mark.parametrize("bw", [10.0, 20.0])
def test_generated_block_steps_as_one_minus_exp_and_has_its_corner_at_f_a(bw):
    b = _block(bw)
    w = 2.0 * math.pi * bw
    for t in (0.2 / w, 1.0 / w, 3.0 / w):
        f = b["Ca"] @ np.linalg.solve(b["Aa"], (scipy.linalg.expm(b["Aa"] * t) - np.eye(2))
                                      @ b["Ba"]) @ np.ones(2)
        np.testing.assert_allclose(f, 1.0 - math.exp(-w * t), rtol=1e-12)
    s = 2j * math.pi * bw
    H = b["Ca"] @ np.linalg.solve(s * np.eye(2) - b["Aa"], b["Ba"])
    np.testing.assert_allclose(np.abs(np.diag(H)) ** 2, 0.5, rtol=1e-13)
    np.testing.assert_allclose(np.angle(np.diag(H)), -math.pi / 4, rtol=1e-13)


def test_derivation_gives_the_block_transfer_function_and_step():
    import sympy as sp
    from flexrail.derive.actuator import actuator_model, fa
    m = actuator_model(2)
    s, t = sp.symbols("s t")
    w = 2 * sp.pi * fa
    assert sp.simplify(m.transfer.subs(sp.Symbol("s"), s) - w / (s + w)) == 0
    assert sp.simplify(m.step - (1 - sp.exp(-w * sp.Symbol("t", real=True)))) == 0
    assert m.Aa == -w * sp.eye(2) and m.Ba == w * sp.eye(2) and m.Ca == sp.eye(2)


def test_model_json_holds_the_block_of_the_preset():
    doc = json.loads((ROOT / "generated" / "model.json").read_text())
    act = doc["actuator"]
    assert act["states"] == ["force_u1", "force_u2"]
    assert act["inputs"] == {"Ba": ["u1", "u2"]}
    bw = act["bandwidth_hz"]
    if bw == "inf":
        assert act["matrices"] == {}
    else:
        b = _block(float(bw))
        for k in ("Aa", "Ba", "Ca"):
            np.testing.assert_array_equal(np.asarray(act["matrices"][k]), b[k])


@pytest.fixture(scope="module")
def clib(tmp_path_factory):
    if not GCC:
        pytest.skip("no gcc")
    folder = tmp_path_factory.mktemp("actuator_c")
    so = folder / "libmodel.so"
    run([GCC, "-std=c99", "-O1", "-shared", "-fPIC", "-o", so,
         COMMITTED / "flexrail_model.c", "-I", COMMITTED, "-lm"], cwd=folder)
    lib = ctypes.CDLL(str(so))
    dp = ctypes.POINTER(ctypes.c_double)
    lib.flexrail_actuator_state_space.argtypes = [ctypes.c_double, dp, dp, dp]
    lib.flexrail_actuator_derivatives.argtypes = [ctypes.c_double, dp, dp, dp]
    lib.flexrail_strerror.restype = ctypes.c_char_p
    return lib


def _arr(a):
    return a.ctypes.data_as(ctypes.POINTER(ctypes.c_double))


@pytest.mark.parametrize("bw", [0.1, 12.5, 20.0, 1e5])
def test_c_block_equals_the_generated_python(clib, bw):
    got = {k: np.full((2, 2), np.nan) for k in ("Aa", "Ba", "Ca")}
    assert clib.flexrail_actuator_state_space(bw, *(_arr(got[k]) for k in ("Aa", "Ba", "Ca"))) == 0
    want = _block(bw)
    for k in got:
        np.testing.assert_array_equal(got[k], want[k])


def test_c_derivatives_integrate_to_the_hand_step(clib):
    bw, dt = 20.0, 1e-4
    w = 2.0 * math.pi * bw
    f, uc, k = np.zeros(2), np.array([1.0, -2.0]), np.zeros(2)

    def rate(x):
        out = np.empty(2)
        assert clib.flexrail_actuator_derivatives(bw, _arr(np.ascontiguousarray(x)), _arr(uc),
                                                  _arr(out)) == 0
        return out
    for _ in range(200):                                          # RK4 to t = 20 ms
        k1 = rate(f)
        k2 = rate(f + 0.5 * dt * k1)
        k3 = rate(f + 0.5 * dt * k2)
        k4 = rate(f + dt * k3)
        f = f + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    np.testing.assert_allclose(f, uc * (1.0 - math.exp(-w * 0.02)), rtol=1e-9)
    del k


@pytest.mark.parametrize("bw", [0.05, 2e5, math.inf, math.nan, -1.0])
def test_c_refuses_a_bandwidth_outside_the_schema(clib, bw):
    A = np.full((2, 2), 7.0)
    code = clib.flexrail_actuator_state_space(bw, _arr(A), None, None)
    assert code != 0
    assert np.all(A == 7.0)                                       # nothing written
    msg = clib.flexrail_strerror(code).decode()
    assert "actuator_bandwidth_hz" in msg and "[0.1, 100000]" in msg
