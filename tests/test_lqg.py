"""Tests of flexrail.runtime.control.lqg against python-control and the separation principle.

The plant is a synthetic half car written here from the physics (no generated
model): rigid body bounce and pitch on two secondary suspensions with one
actuator each, two bogie masses on primary springs, a second-order track
shaping filter under the front bogie and a first-order Pade delay to the rear.
"""

from __future__ import annotations

import control
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import linear_sum_assignment

from flexrail.errors import DesignError, ParameterError
from flexrail.runtime.control.lqg import LQGDesign, closed_loop, design_lqg, kalman_gain, lqr_gain
from flexrail.runtime.plant.system import Plant

STATES = ("zb", "th", "zt1", "zt2", "zb_dot", "th_dot", "zt1_dot", "zt2_dot",
          "zr", "zr_dot", "q")
PERFORMANCE = ("az_center", "pitch_acc", "travel_front", "travel_rear")
SENSORS = ("az_front", "az_rear", "travel_front", "travel_rear")
Q_DEFAULT = np.diag([1 / 0.1 ** 2, 1 / 0.01 ** 2, 1 / 0.005 ** 2, 1 / 0.005 ** 2])
R_DEFAULT = np.diag([1 / 5e3 ** 2, 1 / 5e3 ** 2])


def half_car_plant(Ks: float = 5e5, sensors: tuple[str, ...] = SENSORS,
                   track_damping: float = 0.7) -> Plant:
    """Half car of mass Mb on suspensions at -Lb / +Lb, excited by a shaped track."""
    Mb, Jb, Lb, mt = 26000.0, 26000.0 * 25.0 ** 2 / 12, 8.75, 3000.0
    Cs, Kp = 8e4, 2e6
    V, w0 = 50.0, 2 * np.pi * 3.0
    tau = 2 * Lb / V
    n = len(STATES)
    ix = {s: i for i, s in enumerate(STATES)}
    A = np.zeros((n, n))
    Bu = np.zeros((n, 2))
    Bw = np.zeros((n, 1))
    for i in range(4):
        A[i, i + 4] = 1.0
    # body point at each suspension: z_i = zb -+ Lb th; secondary force on the body
    # F_i = Ks (zt_i - z_i) + Cs (zt_i' - z_i') - u_i
    sign = (-1.0, 1.0)
    zr_rows = (np.eye(n)[ix["zr"]], np.eye(n)[ix["q"]] - np.eye(n)[ix["zr"]])
    for i, (zt, s) in enumerate((("zt1", sign[0]), ("zt2", sign[1]))):
        pos = np.zeros(n)
        pos[ix[zt]] += 1.0
        pos[ix["zb"]] -= 1.0
        pos[ix["th"]] -= s * Lb
        vel = np.roll(pos, 4)                      # same combination of the velocities
        force = Ks * pos + Cs * vel                # on the body, without the actuator
        A[ix["zb_dot"]] += force / Mb
        A[ix["th_dot"]] += s * Lb * force / Jb
        Bu[ix["zb_dot"], i] = -1.0 / Mb
        Bu[ix["th_dot"], i] = -s * Lb / Jb
        A[ix[zt + "_dot"]] += (-force - Kp * (np.eye(n)[ix[zt]] - zr_rows[i])) / mt
        Bu[ix[zt + "_dot"], i] = 1.0 / mt
    A[ix["zr"], ix["zr_dot"]] = 1.0
    A[ix["zr_dot"], ix["zr"]] = -w0 ** 2
    A[ix["zr_dot"], ix["zr_dot"]] = -2 * track_damping * w0
    Bw[ix["zr_dot"], 0] = w0 ** 2
    A[ix["q"], ix["q"]] = -2 / tau                  # e^{-s tau} ~ (1 - s tau/2)/(1 + s tau/2)
    A[ix["q"], ix["zr"]] = 4 / tau
    catalogue_C, catalogue_D = {}, {}
    for name, row in (("az_center", ix["zb_dot"]), ("pitch_acc", ix["th_dot"])):
        catalogue_C[name], catalogue_D[name] = A[row], Bu[row]
    for name, s in (("az_front", -Lb), ("az_rear", Lb)):
        catalogue_C[name] = A[ix["zb_dot"]] + s * A[ix["th_dot"]]
        catalogue_D[name] = Bu[ix["zb_dot"]] + s * Bu[ix["th_dot"]]
    for name, zt, s in (("travel_front", "zt1", -Lb), ("travel_rear", "zt2", Lb)):
        row = np.zeros(n)
        row[ix["zb"]], row[ix["th"]], row[ix[zt]] = 1.0, s, -1.0
        catalogue_C[name], catalogue_D[name] = row, np.zeros(2)
    row = np.zeros(n)
    row[ix["zr"]] = 1.0
    catalogue_C["track_sensor"], catalogue_D["track_sensor"] = row, np.zeros(2)
    catalogue_C["delay_sensor"], catalogue_D["delay_sensor"] = np.eye(n)[ix["q"]], np.zeros(2)
    return Plant(A=A, Bw=Bw, Bu=Bu,
                 C1=np.array([catalogue_C[s] for s in sensors]),
                 D1=np.array([catalogue_D[s] for s in sensors]),
                 C2=np.array([catalogue_C[s] for s in PERFORMANCE]),
                 D=np.array([catalogue_D[s] for s in PERFORMANCE]),
                 W=2.5e-7, states=STATES, noise_inputs=("gamma",),
                 control_inputs=("u1", "u2"), measurements=sensors, performance=PERFORMANCE)


@pytest.fixture(scope="module")
def plant() -> Plant:
    return half_car_plant()


@pytest.fixture(scope="module")
def design(plant) -> LQGDesign:
    return design_lqg(plant, Q_DEFAULT, R_DEFAULT, rho=[1e-4, 1e-4, 1e-9, 1e-9])


def _match_poles(a: np.ndarray, b: np.ndarray) -> float:
    """Largest relative distance between two pole sets after optimal pairing."""
    cost = np.abs(a[:, None] - b[None, :])
    r, c = linear_sum_assignment(cost)
    return float(np.max(cost[r, c] / np.maximum(1.0, np.abs(a[r]))))


def _care_residual(A, B, Q, R, N, X) -> float:
    """Relative residual of A'X + XA - (XB + N) R^-1 (B'X + N') + Q = 0."""
    F = X @ B + N
    res = A.T @ X + X @ A - F @ np.linalg.solve(R, F.T) + Q
    return float(np.abs(res).max() / max(np.abs(Q).max(), np.abs(A.T @ X).max()))


def test_test_plant_has_the_physics_it_claims(plant):
    poles = np.linalg.eigvals(plant.A)
    assert np.max(poles.real) < 0
    # Pade pole at -2/tau and the shaping filter at 3 Hz with damping 0.7
    assert np.min(np.abs(poles + 2 / 0.35)) < 1e-9
    assert np.min(np.abs(poles - 2 * np.pi * 3 * (-0.7 + 1j * np.sqrt(1 - 0.49)))) < 1e-9
    assert np.any(plant.D1 != 0)


def test_lqr_gain_equals_control_lqr_with_cross_term(plant):
    K, P = lqr_gain(plant.A, plant.Bu, plant.C2, plant.D, Q_DEFAULT, R_DEFAULT)
    Qx = plant.C2.T @ Q_DEFAULT @ plant.C2
    Qx = 0.5 * (Qx + Qx.T)                          # control.lqr insists on exact symmetry
    N = plant.C2.T @ Q_DEFAULT @ plant.D
    Rx = R_DEFAULT + plant.D.T @ Q_DEFAULT @ plant.D
    K_ref, P_ref, E_ref = control.lqr(plant.A, plant.Bu, Qx, Rx, N, method="scipy")
    np.testing.assert_allclose(K, K_ref, rtol=1e-7, atol=1e-9 * np.abs(K_ref).max())
    np.testing.assert_allclose(P, P_ref, rtol=1e-7, atol=1e-9 * np.abs(P_ref).max())
    assert _match_poles(np.linalg.eigvals(plant.A - plant.Bu @ K), E_ref) < 1e-8


def test_kalman_gain_equals_control_lqe(plant):
    V = np.diag([1e-4, 1e-4, 1e-9, 1e-9])
    L, S = kalman_gain(plant.A, plant.Bw, plant.C1, plant.W, V)
    L_ref, S_ref, E_ref = control.lqe(plant.A, plant.Bw, plant.C1, plant.W, V, method="scipy")
    np.testing.assert_allclose(L, L_ref, rtol=1e-7, atol=1e-9 * np.abs(L_ref).max())
    np.testing.assert_allclose(S, S_ref, rtol=1e-7, atol=1e-9 * np.abs(S_ref).max())
    assert _match_poles(np.linalg.eigvals(plant.A - L @ plant.C1), E_ref) < 1e-7
    # the dual equation itself, at rounding (control.lqe's residual here: ~1e-10)
    G = plant.Bw @ plant.W @ plant.Bw.T
    assert _care_residual(plant.A.T, plant.C1.T, G, V, np.zeros((11, 4)), S) < 1e-13


def test_design_lqg_uses_rho_times_identity_for_a_scalar_rho(plant):
    d = design_lqg(plant, Q_DEFAULT, R_DEFAULT, rho=0.5)
    np.testing.assert_array_equal(d.V, 0.5 * np.eye(4))
    L_ref, _, _ = control.lqe(plant.A, plant.Bw, plant.C1, plant.W, 0.5 * np.eye(4),
                             method="scipy")
    np.testing.assert_allclose(d.L, L_ref, rtol=1e-7, atol=1e-9 * np.abs(L_ref).max())


def test_closed_loop_poles_are_union_of_regulator_and_estimator_poles(plant, design):
    cl = closed_loop(plant, design)
    union = np.concatenate([design.regulator_poles, design.estimator_poles])
    assert _match_poles(np.linalg.eigvals(cl.A), union) < 1e-7
    assert np.max(union.real) < 0


def test_closed_loop_equals_interconnection_of_plant_and_controller(plant, design):
    # independent assembly: python-control connects the open-loop plant (with the
    # sensor noise added to y) and the controller by signal names
    r = len(plant.measurements)
    zeros = np.zeros
    noisy = control.StateSpace(
        plant.A, np.hstack([plant.Bw, zeros((11, r)), plant.Bu]),
        np.vstack([plant.C2, plant.C1]),
        np.block([[zeros((4, 1)), zeros((4, r)), plant.D],
                  [zeros((r, 1)), np.eye(r), plant.D1]]),
        inputs=["gamma"] + [f"theta_{s}" for s in plant.measurements] + ["u1", "u2"],
        outputs=[f"z_{s}" for s in plant.performance] + list(plant.measurements),
        name="noisy_plant")
    ref = control.interconnect(
        [noisy, design.controller],
        inplist=["gamma"] + [f"theta_{s}" for s in plant.measurements],
        outlist=[f"z_{s}" for s in plant.performance] + ["u1", "u2"])
    cl = closed_loop(plant, design)
    assert list(cl.input_labels) == ["gamma"] + [f"theta_{s}" for s in plant.measurements]
    assert list(cl.output_labels) == list(plant.performance) + ["u1", "u2"]
    for s in (0.3j, 2j * np.pi * 1.0, 2j * np.pi * 8.0, 1.0 + 20j):
        H, H_ref = cl(s), ref(s)
        np.testing.assert_allclose(H, H_ref, rtol=1e-8, atol=1e-10 * np.abs(H_ref).max())


def test_controller_maps_named_sensors_to_named_forces(plant, design):
    c = design.controller
    assert list(c.input_labels) == list(plant.measurements)
    assert list(c.output_labels) == ["u1", "u2"]
    assert list(c.state_labels) == [f"xhat_{s}" for s in plant.states]
    np.testing.assert_array_equal(c.C, -design.K)


def test_noise_intensity_is_blockdiag_of_W_and_V(design):
    np.testing.assert_array_equal(design.noise_intensity[:1, :1], design.W)
    np.testing.assert_array_equal(design.noise_intensity[1:, 1:], design.V)
    assert np.all(design.noise_intensity[:1, 1:] == 0)


def test_passive_system_has_closed_loop_outputs_with_zero_forces(plant, design):
    passive = plant.passive_system()
    assert list(passive.output_labels) == list(closed_loop(plant, design).output_labels)
    assert list(passive.input_labels) == ["gamma"]
    assert np.all(passive.C[-2:] == 0) and np.all(passive.D == 0)


def test_plant_arrays_are_read_only(plant):
    with pytest.raises(ValueError):
        plant.A[0, 0] = 1.0


@settings(max_examples=15, deadline=None)
@given(st.lists(st.floats(1e-3, 1e3), min_size=4, max_size=4), st.floats(1e-3, 1e3))
def test_any_positive_weights_give_control_lqr_gain_and_stable_loop(weights, r):
    pl = half_car_plant()
    Q = np.diag(weights) @ Q_DEFAULT
    R = r * R_DEFAULT
    d = design_lqg(pl, Q, R, rho=1e-6)
    Qx, N = pl.C2.T @ Q @ pl.C2, pl.C2.T @ Q @ pl.D
    Rx = R + pl.D.T @ Q @ pl.D
    K_ref, _, _ = control.lqr(pl.A, pl.Bu, 0.5 * (Qx + Qx.T), 0.5 * (Rx + Rx.T), N,
                              method="scipy")
    # python-control's solution is the less accurate of the two (its Riccati residual is
    # up to 1e-12 against ours at rounding, test_riccati): agreement within its accuracy
    np.testing.assert_allclose(d.K, K_ref, rtol=1e-5, atol=1e-7 * np.abs(K_ref).max())
    assert _care_residual(pl.A, pl.Bu, Qx, Rx, N, d.P) < 1e-13
    assert np.max(np.linalg.eigvals(closed_loop(pl, d).A).real) < 0


# ---- design failures ------------------------------------------------------------------

def test_unstabilisable_plant_raises_naming_the_pair():
    # an unstable track filter: no actuator can reach the track
    pl = half_car_plant(track_damping=-0.1)
    with pytest.raises(DesignError, match=r"\(A, Bu\) is not stabilisable.*'zr"):
        design_lqg(pl, Q_DEFAULT, R_DEFAULT, rho=1e-6)
    with pytest.raises(DesignError, match=r"not stabilisable"):
        lqr_gain(pl.A, pl.Bu, pl.C2, pl.D, Q_DEFAULT, R_DEFAULT)


def test_undetectable_sensors_raise_naming_the_pair():
    # negative secondary stiffness makes the body unstable; sensors that see only the
    # track cannot detect it
    pl = half_car_plant(Ks=-5e5, sensors=("track_sensor", "delay_sensor"))
    with pytest.raises(DesignError, match=r"\(A, C1\) is not detectable.*sensors"):
        design_lqg(pl, Q_DEFAULT, R_DEFAULT, rho=1e-6)
    with pytest.raises(DesignError, match=r"not detectable"):
        kalman_gain(pl.A, pl.Bw, pl.C1, pl.W, np.eye(2))


def test_marginal_mode_without_weight_has_no_stabilising_regulator_solution():
    # the integrator is controllable but costs nothing: P = 0, K = 0 leaves it marginal
    with pytest.raises(DesignError, match="no stabilising solution of the regulator Riccati"):
        lqr_gain([[0.0]], [[1.0]], [[0.0]], [[0.0]], [[1.0]], [[1.0]])


def test_marginal_mode_without_noise_has_no_stabilising_estimator_solution():
    with pytest.raises(DesignError, match="no stabilising solution of the estimator Riccati"):
        kalman_gain([[0.0]], [[0.0]], [[1.0]], [[1.0]], [[1.0]])


@pytest.mark.parametrize("Q, R, message", [
    (np.diag([1.0, -1.0, 1.0, 1.0]), R_DEFAULT, "Q is not positive semidefinite"),
    (Q_DEFAULT, np.diag([1.0, -1.0]), "R is not positive definite"),
    (Q_DEFAULT, np.zeros((2, 2)), "R is not positive definite"),
    (np.triu(np.ones((4, 4))), R_DEFAULT, "Q is not symmetric"),
])
def test_bad_weights_raise_naming_the_weight(plant, Q, R, message):
    with pytest.raises(DesignError, match=message):
        design_lqg(plant, Q, R, rho=1e-6)


@pytest.mark.parametrize("Q, R, name, shapes", [
    (np.eye(3), R_DEFAULT, "Q", r"\(3, 3\).*\(4, 4\)"),
    (Q_DEFAULT, np.eye(3), "R", r"\(3, 3\).*\(2, 2\)"),
    (Q_DEFAULT, np.ones(2), "R", r"\(2,\).*\(2, 2\)"),
])
def test_wrong_weight_shape_raises_naming_matrix_and_shapes(plant, Q, R, name, shapes):
    with pytest.raises(ParameterError, match=rf"'{name}' = array of shape {shapes}"):
        design_lqg(plant, Q, R, rho=1e-6)


def test_wrong_plant_shape_raises_naming_the_matrix(plant):
    with pytest.raises(ParameterError, match=r"'C1' = array of shape \(3, 11\).*\(4, 11\)"):
        Plant(A=plant.A, Bw=plant.Bw, Bu=plant.Bu, C1=plant.C1[:3], D1=plant.D1,
              C2=plant.C2, D=plant.D, W=plant.W, states=plant.states,
              noise_inputs=plant.noise_inputs, control_inputs=plant.control_inputs,
              measurements=plant.measurements, performance=plant.performance)


@pytest.mark.parametrize("rho", [0.0, -1e-3, float("nan"), [1e-3, 1e-3, 0.0, 1e-3]])
def test_non_positive_rho_raises_parameter_error(plant, rho):
    with pytest.raises(ParameterError, match="parameter 'rho'.*> 0"):
        design_lqg(plant, Q_DEFAULT, R_DEFAULT, rho=rho)


def test_rho_of_wrong_length_raises_parameter_error(plant):
    with pytest.raises(ParameterError, match="parameter 'rho'.*one positive intensity per sensor"):
        design_lqg(plant, Q_DEFAULT, R_DEFAULT, rho=[1e-3, 1e-3])
