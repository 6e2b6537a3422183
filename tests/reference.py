"""Hand-coded numpy reference model of the flexible-bodied railway vehicle.

This module is the independent check on the SymPy derivation: it never imports SymPy
nor anything from ``flexrail``.  Everything is written from Newton's laws, following
the conventions of ``DESIGN.md`` ("Physical conventions", "Track excitation"), and
the structure of Khadanga & Lee, "Active LQG secondary suspension control of a
flexible bodied railway vehicle" (``paper.txt``).  The paper's equations (8)-(10) carry
sign misprints; they are *not* transcribed here, the forces are derived afresh.

Conventions (summary; DESIGN.md is the authority)
-------------------------------------------------
* x runs along the car body from the leading end (x = 0) to the rear end (x = L);
  displacements are positive upward.
* Car body displacement, eq (2):
  ``z(x, t) = zb + (x - L/2) thb + sum_m Y_m(x) q_m``.
* Bending modes, eq (3) with the corrected characteristic equation
  ``cosh(lambda) cos(lambda) = 1``; ``Y_m(0) = +2`` and ``int_0^L Y_m^2 dx = L``, so the
  modal mass is Mb, the modal stiffness Mb omega_m^2 with
  ``omega_m^2 = EI beta_m^4 / rho`` and the modal damping ``muI beta_m^4 L``
  (``2 xi_m omega_m = muI beta_m^4 / rho``), eqs (6)-(7).
* Secondary suspension j (1 front, 2 rear) at ``l_j = L/2 -/+ Lb`` between the body
  point z(l_j) (bending included) and the centre of bogie j.  Actuator force U_j acts
  -U_j on the body, +U_j on the bogie.
* Bogie j: centre z_tj, pitch th_tj (a bogie point a distance s *behind* its centre
  moves ``z_tj + s th_tj``); frame above the front wheelset ``z_j1 = z_tj - Lw th_tj``,
  above the rear one ``z_j2 = z_tj + Lw th_tj``.  Wheels 1, 2 under bogie 1 (front,
  rear), wheels 3, 4 under bogie 2.
* State variables of Table III (eq 16):
  ``z1 z2 z111 z112 z121 z122 z1_dot ... z122_dot q1 q1_dot q2 q2_dot ...`` with
  ``z1 = zb - Lb thb``, ``z2 = zb + Lb thb`` (rigid body only, *no* bending).
* ``xdot = A x + B1 zw_dot + B2 zw + B3 u``; ``y = C1 x + D1 u``; ``z = C2 x + D u``.

Track (eqs 17-19): a second-order shaping filter driven by scalar white noise gamma
(``E[gamma(t) gamma(t+tau)] = W delta(tau)``) gives zw1; wheels 2-4 see zw1 delayed by
``tau_k`` through [n/n] Pade approximants in controllable canonical form.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
from scipy.linalg import expm, solve_continuous_lyapunov
from scipy.optimize import brentq

__all__ = [
    "E6_PARAMETERS",
    "G",
    "SIGNALS",
    "PERFORMANCE_OUTPUTS",
    "DEFAULT_MEASUREMENTS",
    "free_free_roots",
    "mode_shape",
    "bending_modes",
    "state_names",
    "track_state_names",
    "physical_to_table3",
    "equations_of_motion",
    "vehicle_state_space",
    "pade_coefficients",
    "pade_realisation",
    "track_state_space",
    "track_psd",
    "complete_system",
    "wheel_delays",
    "exact_delay_rms",
]

#: Standard gravity (m/s^2); only used by the self-check of the static deflection.
G = 9.80665

#: The paper's E6 Shinkansen parameters (Table II) in SI units, plus the default
#: operating point of DESIGN.md: V = 300 km/h, FRA class 6 track
#: (Av = 0.0339 cm^2 rad/m = 0.0339e-4 m^2 rad/m, Omega_c = 0.8245, Omega_s = 0.4380 rad/m).
E6_PARAMETERS: dict[str, float] = {
    "Mb": 26000.0,
    "Mt": 7000.0,
    "Ib": 2345778.0,
    "It": 7865.0,
    "Cs": 113000.0,
    "Cp": 78400.0,
    "Ks": 355900.0,
    "Kp": 2370000.0,
    "L": 24.5,
    "Lw": 1.25,
    "Lb": 8.75,
    "EI": 2.18e9,
    "muI": 7.4e5,
    "V": 300.0 / 3.6,
    "Av": 0.0339e-4,
    "Omega_c": 0.8245,
    "Omega_s": 0.4380,
}

#: Output signal catalogue; rows of C2/D in this order.
PERFORMANCE_OUTPUTS = (
    "az_center",
    "pitch_acc",
    "travel_front",
    "travel_rear",
    "az_front",
    "az_rear",
)
SIGNALS = PERFORMANCE_OUTPUTS
DEFAULT_MEASUREMENTS = ("az_front", "az_rear", "travel_front", "travel_rear")

# Number of rigid generalised coordinates: zb, thb, z_t1, th_t1, z_t2, th_t2.
_NRIGID = 6


# ---------------------------------------------------------------------------
# Bending modes of the free-free Euler-Bernoulli beam, eqs (1)-(3), (6)-(7)
# ---------------------------------------------------------------------------


@lru_cache(maxsize=None)
def _root(m: int) -> float:
    """m-th positive root (m >= 1) of cosh(l) cos(l) = 1, excluding l = 0.

    Written as ``cos(l) - 1/cosh(l) = 0`` (no overflow for large l).  The root lies
    within ~2 exp(-l) of (2m+1) pi / 2, where cos changes sign, so a bracket of +-0.5
    around that point contains exactly it.
    """
    centre = (2 * m + 1) * math.pi / 2.0

    def f(lam: float) -> float:
        return math.cos(lam) - 1.0 / math.cosh(lam)

    return brentq(f, centre - 0.5, centre + 0.5, xtol=1e-15, rtol=4 * np.finfo(float).eps, maxiter=200)


def free_free_roots(n: int) -> np.ndarray:
    """First n positive roots lambda_m of the free-free characteristic equation
    cosh(lambda) cos(lambda) = 1 (the paper's "cosh + cos = 1" under eq (3) is a misprint).

    4.730040744862704, 7.853204624095838, 10.99560783800167, ...
    """
    if n < 0:
        raise ValueError(f"n must be >= 0, got {n!r}")
    return np.array([_root(m) for m in range(1, n + 1)], dtype=float)


def _sigma_terms(lam: float) -> tuple[float, float]:
    """Return (sigma, 1 - sigma), sigma = (cosh l - cos l)/(sinh l - sin l).

    1 - sigma = (cos l - sin l - exp(-l)) / (sinh l - sin l) is computed directly so
    that the mode shape stays accurate for high modes (no cosh - sigma sinh
    cancellation).
    """
    den = math.sinh(lam) - math.sin(lam)
    one_minus = (math.cos(lam) - math.sin(lam) - math.exp(-lam)) / den
    return 1.0 - one_minus, one_minus


def mode_shape(m: int, x, L):
    """Bending mode shape Y_m(x) of eq (3), m = 1, 2, ... (the paper's m = 3, 4, ...).

    ``Y_m(x) = cosh(b x) + cos(b x) - sigma_m (sinh(b x) + sin(b x))``, b = lambda_m / L,
    sigma_m = (cosh l - cos l)/(sinh l - sin l).  Normalised so that
    ``int_0^L Y_m^2 dx = L`` and ``Y_m(0) = +2`` (positive at the leading end).

    Evaluated in the algebraically identical, cancellation-free form
    ``exp(-b x) + (1 - sigma) sinh(b x) + cos(b x) - sigma sin(b x)``.
    """
    if int(m) != m or m < 1:
        raise ValueError(f"mode index m must be an integer >= 1, got {m!r}")
    lam = _root(int(m))
    sigma, one_minus = _sigma_terms(lam)
    bx = (lam / float(L)) * np.asarray(x, dtype=float)
    return np.exp(-bx) + one_minus * np.sinh(bx) + np.cos(bx) - sigma * np.sin(bx)


def bending_modes(p: dict, modes: int = 1) -> dict:
    """Modal data of the first ``modes`` bending modes, eqs (6)-(7).

    Returns arrays (length ``modes``): ``lambda``, ``beta`` = lambda/L, ``omega``
    (rad/s, omega^2 = EI beta^4 / rho), ``zeta`` (2 zeta omega = muI beta^4 / rho),
    ``mass`` (= Mb, from int Y^2 = L and rho = Mb/L), ``stiffness`` (= Mb omega^2 =
    EI beta^4 L) and ``damping`` (= muI beta^4 L).
    """
    Mb, L, EI, muI = (float(p[k]) for k in ("Mb", "L", "EI", "muI"))
    rho = Mb / L
    lam = free_free_roots(modes)
    beta = lam / L
    omega = np.sqrt(EI * beta**4 / rho)
    zeta = (muI * beta**4 / rho) / (2.0 * omega)
    return {
        "lambda": lam,
        "beta": beta,
        "omega": omega,
        "zeta": zeta,
        "mass": np.full(modes, Mb),
        "stiffness": EI * beta**4 * L,
        "damping": muI * beta**4 * L,
    }


# ---------------------------------------------------------------------------
# Names
# ---------------------------------------------------------------------------


def state_names(modes: int = 1) -> list[str]:
    """Vehicle state names in Table III order (eq 16)."""
    pos = ["z1", "z2", "z111", "z112", "z121", "z122"]
    names = pos + [n + "_dot" for n in pos]
    for m in range(1, modes + 1):
        names += [f"q{m}", f"q{m}_dot"]
    return names


def track_state_names(pade_order: int = 2) -> list[str]:
    """Track state names: ``zw1 zw1_dot d2_1..d2_n d3_1..d3_n d4_1..d4_n`` (eq 18)."""
    names = ["zw1", "zw1_dot"]
    for k in (2, 3, 4):
        names += [f"d{k}_{i}" for i in range(1, pade_order + 1)]
    return names


# ---------------------------------------------------------------------------
# Vehicle: Newton's equations in physical coordinates, eqs (4)-(7), (10)-(15)
# ---------------------------------------------------------------------------


def _check_modes(modes) -> int:
    if isinstance(modes, bool) or int(modes) != modes or modes < 1:
        raise ValueError(f"modes must be an integer >= 1, got {modes!r}")
    return int(modes)


def _geometry(p: dict, modes: int):
    """Shape values needed by the connection vectors and the outputs."""
    L, Lb = float(p["L"]), float(p["Lb"])
    l1, l2 = L / 2.0 - Lb, L / 2.0 + Lb
    Y_l1 = np.array([float(mode_shape(m, l1, L)) for m in range(1, modes + 1)])
    Y_l2 = np.array([float(mode_shape(m, l2, L)) for m in range(1, modes + 1)])
    Y_c = np.array([float(mode_shape(m, L / 2.0, L)) for m in range(1, modes + 1)])
    return l1, l2, Y_l1, Y_l2, Y_c


def _body_point(x_minus_centre: float, Y: np.ndarray, n: int) -> np.ndarray:
    """Row vector r -> z(x) of the body point at x (x - L/2 given), bending included."""
    v = np.zeros(n)
    v[0] = 1.0  # zb
    v[1] = x_minus_centre  # (x - L/2) thb
    v[_NRIGID:] = Y  # sum Y_m(x) q_m
    return v


def equations_of_motion(p: dict, modes: int = 1) -> dict:
    """Second-order equations of motion in the physical coordinates

        r = [zb, thb, z_t1, th_t1, z_t2, th_t2, q_1, ..., q_N],

        M r'' + C r' + K r = F1 zw_dot + F2 zw + F3 u.

    Derivation (Newton / d'Alembert, one element at a time).  Each linear
    spring-damper element e has a deflection ``delta_e = g_e . r - h_e . zw`` (g_e, h_e
    constant vectors).  It exerts the force ``-(k_e delta_e + c_e delta_e_dot)`` at its
    upper end, and the generalised force on coordinate r_i is that force times
    d delta_e / d r_i = g_e[i] (the virtual-work weight: 1 for a translation, the lever
    arm for a pitch, Y_m(x) for a bending mode).  Summing gives
    ``K = sum k_e g_e g_e^T``, ``C = sum c_e g_e g_e^T``, ``F2 = sum k_e g_e h_e^T``,
    ``F1 = sum c_e g_e h_e^T``.

    Elements:

    * secondary suspension j (Ks, Cs): ``delta_j = z(l_j) - z_tj``, with
      ``z(l_j) = zb + (l_j - L/2) thb + sum Y_m(l_j) q_m`` and l1 - L/2 = -Lb,
      l2 - L/2 = +Lb.  Force on the body ``f_j = -Ks delta_j - Cs delta_j_dot - U_j``,
      bogie j gets -f_j.  Hence (eqs 4, 5, 7 and the secondary part of 12, 14)

          Mb zb''  = f1 + f2
          Ib thb'' = -Lb f1 + Lb f2
          Mb (q_m'' + 2 xi_m w_m q_m' + w_m^2 q_m) = Y_m(l1) f1 + Y_m(l2) f2
          Mt z_tj'' = -f_j + (primary forces)

    * actuator j: -U_j on the body at l_j, +U_j on bogie j, i.e. the generalised
      force ``-U_j g_j`` with g_j the secondary connection vector (F3 column j).
    * primary suspension under bogie j (Kp, Cp): front frame point
      ``z_j1 = z_tj - Lw th_tj`` over wheel (2j-1), rear ``z_j2 = z_tj + Lw th_tj`` over
      wheel 2j (eqs 12-15):

          Mt z_tj''  = -f_j - Kp(z_j1 - zw_f) - Cp(..') - Kp(z_j2 - zw_r) - Cp(..')
          It th_tj'' = Lw [Kp(z_j1 - zw_f) + Cp(..')] - Lw [Kp(z_j2 - zw_r) + Cp(..')]

    * beam: modal stiffness EI beta^4 L and Kelvin-Voigt damping muI beta^4 L on q_m
      (the rigid modes are orthogonal to the bending modes, so M is diagonal).

    Returns a dict with M, C, K (n x n), F1, F2 (n x 4), F3 (n x 2), and the
    connection vectors ``g_sec`` (2 x n) for the suspension travels.
    """
    modes = _check_modes(modes)
    n = _NRIGID + modes
    Mb, Mt, Ib, It = (float(p[k]) for k in ("Mb", "Mt", "Ib", "It"))
    Cs, Cp, Ks, Kp = (float(p[k]) for k in ("Cs", "Cp", "Ks", "Kp"))
    Lb, Lw = float(p["Lb"]), float(p["Lw"])
    _, _, Y_l1, Y_l2, _ = _geometry(p, modes)
    bm = bending_modes(p, modes)

    # Mass matrix: rigid bounce/pitch of body and bogies, modal mass Mb per bending mode.
    M = np.diag([Mb, Ib, Mt, It, Mt, It] + [Mb] * modes).astype(float)
    K = np.zeros((n, n))
    C = np.zeros((n, n))
    F1 = np.zeros((n, 4))  # multiplies zw_dot
    F2 = np.zeros((n, 4))  # multiplies zw
    F3 = np.zeros((n, 2))  # multiplies u = [U1, U2]

    # Beam's own stiffness and internal damping on the bending coordinates.
    for m in range(modes):
        K[_NRIGID + m, _NRIGID + m] += bm["stiffness"][m]
        C[_NRIGID + m, _NRIGID + m] += bm["damping"][m]

    # Secondary suspensions (no wheel input: h = 0).
    g_sec = np.zeros((2, n))
    for j, (arm, Y) in enumerate(((-Lb, Y_l1), (+Lb, Y_l2))):
        g = _body_point(arm, Y, n)
        g[2 + 2 * j] = -1.0  # minus the bogie centre z_tj
        g_sec[j] = g
        K += Ks * np.outer(g, g)
        C += Cs * np.outer(g, g)
        F3[:, j] = -g  # -U_j on the body (at l_j), +U_j on bogie j

    # Primary suspensions: bogie j, front (s = -Lw, wheel 2j-1) and rear (s = +Lw, wheel 2j).
    for j in range(2):
        for side, s in enumerate((-Lw, +Lw)):
            wheel = 2 * j + side
            g = np.zeros(n)
            g[2 + 2 * j] = 1.0  # z_tj
            g[3 + 2 * j] = s  # s th_tj
            h = np.zeros(4)
            h[wheel] = 1.0  # minus zw_wheel
            K += Kp * np.outer(g, g)
            C += Cp * np.outer(g, g)
            F2 += Kp * np.outer(g, h)
            F1 += Cp * np.outer(g, h)

    return {"M": M, "C": C, "K": K, "F1": F1, "F2": F2, "F3": F3, "g_sec": g_sec}


def _position_map(p: dict, modes: int, inverse: bool = False) -> np.ndarray:
    """T with s = T r (positions of Table III from physical coordinates), or its
    inverse written out explicitly (no numerical inversion):
    zb = (z1 + z2)/2, thb = (z2 - z1)/(2 Lb), z_tj = (z_j1 + z_j2)/2,
    th_tj = (z_j2 - z_j1)/(2 Lw), q_m = q_m."""
    n = _NRIGID + modes
    Lb, Lw = float(p["Lb"]), float(p["Lw"])
    T = np.zeros((n, n))
    if not inverse:
        T[0, 0], T[0, 1] = 1.0, -Lb  # z1 = zb - Lb thb
        T[1, 0], T[1, 1] = 1.0, +Lb  # z2 = zb + Lb thb
        for j in range(2):
            T[2 + 2 * j, 2 + 2 * j], T[2 + 2 * j, 3 + 2 * j] = 1.0, -Lw  # z_j1 = z_tj - Lw th_tj
            T[3 + 2 * j, 2 + 2 * j], T[3 + 2 * j, 3 + 2 * j] = 1.0, +Lw  # z_j2 = z_tj + Lw th_tj
    else:
        T[0, 0], T[0, 1] = 0.5, 0.5
        T[1, 0], T[1, 1] = -0.5 / Lb, 0.5 / Lb
        for j in range(2):
            T[2 + 2 * j, 2 + 2 * j], T[2 + 2 * j, 3 + 2 * j] = 0.5, 0.5
            T[3 + 2 * j, 2 + 2 * j], T[3 + 2 * j, 3 + 2 * j] = -0.5 / Lw, 0.5 / Lw
    for m in range(modes):
        T[_NRIGID + m, _NRIGID + m] = 1.0
    return T


def _table3_order(modes: int) -> list[int]:
    """Row order of Table III as indices into [s; s_dot]: six positions, six
    velocities, then (q_m, q_m_dot) pairs."""
    n = _NRIGID + modes
    order = list(range(_NRIGID)) + [n + i for i in range(_NRIGID)]
    for m in range(modes):
        order += [_NRIGID + m, n + _NRIGID + m]
    return order


def physical_to_table3(p: dict, modes: int = 1, inverse: bool = False) -> np.ndarray:
    """Matrix P with x_TableIII = P [r; r_dot] (r physical coordinates, see
    :func:`equations_of_motion`); with ``inverse=True`` the explicit P^-1.

    Positions s = T r: z1 = zb - Lb thb, z2 = zb + Lb thb (rigid only),
    z111 = z_t1 - Lw th_t1, z112 = z_t1 + Lw th_t1, z121 = z_t2 - Lw th_t2,
    z122 = z_t2 + Lw th_t2, q_m = q_m.  Velocities transform with the same T.
    The rows are then ordered as in Table III.
    """
    modes = _check_modes(modes)
    n = _NRIGID + modes
    T = _position_map(p, modes, inverse)
    TT = np.zeros((2 * n, 2 * n))
    TT[:n, :n] = T
    TT[n:, n:] = T
    order = _table3_order(modes)
    # P = Perm @ blockdiag(T, T); P^-1 = blockdiag(T^-1, T^-1) @ Perm^T.
    return TT[:, order] if inverse else TT[order, :]


def _output_rows(p: dict, modes: int, eom: dict):
    """Each catalogue signal as (kind, row vector over r): kind 'pos' means the signal is
    row . r, kind 'acc' means row . r''."""
    n = _NRIGID + modes
    Lb = float(p["Lb"])
    _, _, Y_l1, Y_l2, Y_c = _geometry(p, modes)
    pitch = np.zeros(n)
    pitch[1] = 1.0
    return {
        "az_center": ("acc", _body_point(0.0, Y_c, n)),  # zb'' + sum Y_m(L/2) q_m''
        "pitch_acc": ("acc", pitch),  # thb''
        "travel_front": ("pos", eom["g_sec"][0]),  # z(l1) - z_t1
        "travel_rear": ("pos", eom["g_sec"][1]),  # z(l2) - z_t2
        "az_front": ("acc", _body_point(-Lb, Y_l1, n)),  # z''(l1)
        "az_rear": ("acc", _body_point(+Lb, Y_l2, n)),  # z''(l2)
    }


def vehicle_state_space(p: dict, modes: int = 1, measurements=DEFAULT_MEASUREMENTS) -> dict:
    """Vehicle state space of eq (16) in the Table III states.

        xdot = A x + B1 zw_dot + B2 zw + B3 u,   y = C1 x + D1 u,   z = C2 x + D u,

    zw = [zw1..zw4], u = [U1, U2]; C2/D rows are :data:`PERFORMANCE_OUTPUTS`, C1/D1 rows
    the names in ``measurements``.

    Built from :func:`equations_of_motion` (M, C, K in the physical coordinates r) by
    the explicit change of coordinates s = T r to the Table III positions
    (``r = T^-1 s`` written out, no numerical inversion):
    ``s'' = T M^-1 (-K T^-1 s - C T^-1 s' + F1 zw' + F2 zw + F3 u)``; the first-order
    form in [s; s'] is ``[[0, I], [-T M^-1 K T^-1, -T M^-1 C T^-1]]``, whose rows and
    columns are then put in Table III order (this is ``P Ap P^-1`` with P from
    :func:`physical_to_table3`, but keeps the kinematic rows exact).  Outputs: a
    position signal w . r gives ``w T^-1 s``; an acceleration signal w . r'' gives
    ``w M^-1 (-K T^-1 s - C T^-1 s' + F3 u)`` (the body is not attached to the wheels,
    so its accelerations carry no zw / zw_dot term, and the corresponding rows of B1,
    B2 are zero).
    """
    modes = _check_modes(modes)
    measurements = tuple(measurements)
    eom = equations_of_motion(p, modes)
    catalogue = _output_rows(p, modes, eom)
    for name in measurements:
        if name not in catalogue:
            raise ValueError(f"unknown measurement {name!r}; allowed: {', '.join(PERFORMANCE_OUTPUTS)}")

    n = _NRIGID + modes
    Minv = np.diag(1.0 / np.diag(eom["M"]))  # M is diagonal (orthogonal modes)
    T = _position_map(p, modes)
    Tinv = _position_map(p, modes, inverse=True)
    # Newton in the Table III positions s = T r (velocities s' = T r'):
    #   s'' = T r'' = T M^-1 (-K T^-1 s - C T^-1 s' + F1 zw' + F2 zw + F3 u).
    Ks_ = T @ Minv @ eom["K"] @ Tinv
    Cs_ = T @ Minv @ eom["C"] @ Tinv
    Z, I = np.zeros((n, n)), np.eye(n)
    As = np.block([[Z, I], [-Ks_, -Cs_]])  # first-order form in [s; s']
    Bs1 = np.vstack([np.zeros((n, 4)), T @ Minv @ eom["F1"]])
    Bs2 = np.vstack([np.zeros((n, 4)), T @ Minv @ eom["F2"]])
    Bs3 = np.vstack([np.zeros((n, 2)), T @ Minv @ eom["F3"]])
    # Reorder [s; s'] into Table III (positions, velocities, then (q_m, q_m') pairs).
    order = _table3_order(modes)
    A = As[np.ix_(order, order)]
    B1, B2, B3 = Bs1[order], Bs2[order], Bs3[order]

    # Physical coordinates from the [s; s'] state, used for the outputs.
    r_of_s = np.hstack([Tinv, Z])  # r  = T^-1 s
    rdd_of_s = Minv @ np.hstack([-eom["K"] @ Tinv, -eom["C"] @ Tinv])  # r'' (u part apart)
    rdd_of_u = Minv @ eom["F3"]

    def signal(name):
        kind, w = catalogue[name]
        if kind == "pos":
            row_s = w @ r_of_s
            D_row = np.zeros(2)
        else:
            # w . r''; the zw, zw' terms vanish for body points (no body-wheel element).
            if np.any(w @ Minv @ eom["F1"] != 0.0) or np.any(w @ Minv @ eom["F2"] != 0.0):
                raise RuntimeError(f"{name}: body acceleration unexpectedly depends on the wheels")
            row_s = w @ rdd_of_s
            D_row = w @ rdd_of_u
        return row_s[order], D_row

    def stack(names):
        rows = [signal(nm) for nm in names]
        nx = 2 * n
        Cm = np.array([r[0] for r in rows], dtype=float).reshape(len(rows), nx)
        Dm = np.array([r[1] for r in rows], dtype=float).reshape(len(rows), 2)
        return Cm, Dm

    C2, D = stack(PERFORMANCE_OUTPUTS)
    C1, D1 = stack(measurements)
    return {"A": A, "B1": B1, "B2": B2, "B3": B3, "C1": C1, "D1": D1, "C2": C2, "D": D}


# ---------------------------------------------------------------------------
# Track: shaping filter and Pade delays, eqs (17)-(18)
# ---------------------------------------------------------------------------


def _check_order(n) -> int:
    if isinstance(n, bool) or int(n) != n or n < 1:
        raise ValueError(f"pade_order must be an integer >= 1, got {n!r}")
    return int(n)


def pade_coefficients(n: int) -> np.ndarray:
    """c_i = (2n-i)! n! / ((2n)! i! (n-i)!), i = 0..n: D(p) = sum c_i p^i and
    N(p) = sum c_i (-p)^i give exp(-p) ~ N(p)/D(p)."""
    n = _check_order(n)
    f = math.factorial
    return np.array([f(2 * n - i) * f(n) / (f(2 * n) * f(i) * f(n - i)) for i in range(n + 1)], dtype=float)


def pade_realisation(tau: float, n: int):
    """[n/n] Pade approximant of exp(-s tau) as a cascade of lossless-balanced all-pass sections.

    The denominator D(p) = sum c_i p^i (p = s tau) has its roots in the left half plane and
    N(p) = D(-p), so N/D is the product over real roots -q of (q - p)/(q + p) and over
    conjugate pairs r of (p^2 - a p + w^2)/(p^2 + a p + w^2), a = -2 Re r, w = |r|.
    Sections, real ones first (q ascending), then pairs (w ascending), are realised in p as
    (A, B, C, D) = (-q, sqrt(2q), sqrt(2q), -1) and
    ([[-a, -w], [w, 0]], [sqrt(2a), 0]^T, [-sqrt(2a), 0], 1), connected in series
    (input -> first section -> ... -> output).  Scaling to s: A/tau, B/sqrt(tau),
    C/sqrt(tau), D.  Returns (A, B, C, D) with shapes (n, n), (n, 1), (1, n), (1, 1).
    """
    n = _check_order(n)
    tau = float(tau)
    if not tau > 0.0:
        raise ValueError(f"tau must be > 0, got {tau!r}")
    c = pade_coefficients(n)
    roots = np.roots(c[::-1])                      # numpy wants descending powers
    real = np.sort([-r.real for r in roots if abs(r.imag) <= 1e-9 * abs(r)])
    upper = sorted((r for r in roots if r.imag > 1e-9 * abs(r)), key=abs)
    blocks = []
    for q in real:
        g = np.sqrt(2.0 * q)
        blocks.append((np.array([[-q]]), np.array([[g]]), np.array([[g]]), -1.0))
    for r in upper:
        a, w = -2.0 * r.real, abs(r)
        g = np.sqrt(2.0 * a)
        blocks.append((np.array([[-a, -w], [w, 0.0]]), np.array([[g], [0.0]]),
                       np.array([[-g, 0.0]]), 1.0))
    A = np.zeros((n, n))
    B = np.zeros((n, 1))
    C = np.zeros((1, n))
    # series connection written out: section k's input is the output of sections < k,
    # y_k = C_k x_k + D_k y_{k-1}, y_0 = u
    offsets = np.cumsum([0] + [blk[0].shape[0] for blk in blocks])
    for k, (Ak, Bk, _, _) in enumerate(blocks):
        i = slice(offsets[k], offsets[k + 1])
        A[i, i] = Ak
        # input of section k = (prod of D of sections < k) u + sum_j<k (prod D between) C_j x_j
        gain_u = np.prod([blk[3] for blk in blocks[:k]]) if k else 1.0
        B[i, :] = Bk * gain_u
        for j in range(k):
            jj = slice(offsets[j], offsets[j + 1])
            between = np.prod([blk[3] for blk in blocks[j + 1:k]]) if k > j + 1 else 1.0
            A[i, jj] = Bk @ blocks[j][2] * between
    for j, blk in enumerate(blocks):
        jj = slice(offsets[j], offsets[j + 1])
        after = np.prod([b_[3] for b_ in blocks[j + 1:]]) if j + 1 < len(blocks) else 1.0
        C[:, jj] = blk[2] * after
    D0 = np.prod([blk[3] for blk in blocks])
    root = np.sqrt(tau)
    return A / tau, B / root, C / root, np.array([[D0]])


def track_state_space(p: dict, pade_order: int = 2) -> dict:
    """Track model of eqs (17)-(18): ``xw' = Aw xw + Bw gamma``, ``zw = Cw xw``.

    Shaping filter for the leading wheel: a = V Omega_s, b = V Omega_c,
    H(s) = a b / ((s + a)(s + b)); states [zw1, zw1_dot]:
    ``xf1' = xf2``, ``xf2' = -a b xf1 - (a + b) xf2 + a b gamma``.
    With gamma white, E[gamma(t) gamma(t+tau)] = W delta(tau) and
    ``W = pi Av / (V Omega_s^2)``, the one-sided temporal PSD of zw1
    (variance = int_0^inf S_t(w) dw) is ``W |H(jw)|^2 / pi = S(w/V)/V`` with
    S(Omega) = Av Omega_c^2 / ((Omega^2 + Omega_s^2)(Omega^2 + Omega_c^2)).

    Wheels k = 2, 3, 4 see zw1 delayed by tau_2 = 2Lw/V, tau_3 = 2Lb/V,
    tau_4 = (2Lw + 2Lb)/V (eq 17): ``xi_k' = A_k xi_k + B_k zw1``,
    ``zw_k = C_k xi_k + D0 zw1`` (:func:`pade_realisation`).

    xw = [zw1, zw1_dot, xi_2, xi_3, xi_4]. Returns Aw (nw x nw), Bw (nw x 1),
    Cw (4 x nw) and the noise intensity W.
    """
    n = _check_order(pade_order)
    V, Av = float(p["V"]), float(p["Av"])
    Om_s, Om_c = float(p["Omega_s"]), float(p["Omega_c"])
    Lw, Lb = float(p["Lw"]), float(p["Lb"])
    a, b = V * Om_s, V * Om_c
    nw = 2 + 3 * n
    Aw = np.zeros((nw, nw))
    Bw = np.zeros((nw, 1))
    Cw = np.zeros((4, nw))
    Aw[0, 1] = 1.0
    Aw[1, 0] = -a * b
    Aw[1, 1] = -(a + b)
    Bw[1, 0] = a * b
    Cw[0, 0] = 1.0
    taus = (2 * Lw / V, 2 * Lb / V, (2 * Lw + 2 * Lb) / V)
    for k, tau in enumerate(taus):
        Ak, Bk, Ck, Dk = pade_realisation(tau, n)
        sl = slice(2 + k * n, 2 + (k + 1) * n)
        Aw[sl, sl] = Ak
        Aw[sl, 0] = Bk[:, 0]  # driven by zw1 = xf1
        Cw[k + 1, sl] = Ck[0]
        Cw[k + 1, 0] = Dk[0, 0]
    W = math.pi * Av / (V * Om_s**2)
    return {"Aw": Aw, "Bw": Bw, "Cw": Cw, "W": W}


def track_psd(p: dict, omega):
    """Target one-sided temporal PSD of zw1: S_t(w) = S(w/V)/V (m^2 s / rad)."""
    V, Av = float(p["V"]), float(p["Av"])
    Om_s, Om_c = float(p["Omega_s"]), float(p["Omega_c"])
    Om = np.asarray(omega, dtype=float) / V
    return Av * Om_c**2 / ((Om**2 + Om_s**2) * (Om**2 + Om_c**2)) / V


# ---------------------------------------------------------------------------
# Complete system, eq (19)
# ---------------------------------------------------------------------------


def complete_system(p: dict, modes: int = 1, pade_order: int = 2, measurements=DEFAULT_MEASUREMENTS) -> dict:
    """Vehicle and track combined, eq (19): state [x; xw],

        Atilde  = [[A, B1 Cw Aw + B2 Cw], [0, Aw]]
        B1tilde = [[B1 Cw Bw], [Bw]]      (gamma, intensity W)
        B2tilde = [[B3], [0]]             (u)
        C1tilde = [C1, 0], D1tilde = D1, C2tilde = [C2, 0], Dtilde = D.

    (zw = Cw xw, zw_dot = Cw Aw xw + Cw Bw gamma.)  Returns keys A B1 B2 C1 D1 C2 D W.
    """
    veh = vehicle_state_space(p, modes, measurements)
    trk = track_state_space(p, pade_order)
    A, B1, B2, B3 = veh["A"], veh["B1"], veh["B2"], veh["B3"]
    Aw, Bw, Cw = trk["Aw"], trk["Bw"], trk["Cw"]
    nx, nw = A.shape[0], Aw.shape[0]
    At = np.block([[A, B1 @ Cw @ Aw + B2 @ Cw], [np.zeros((nw, nx)), Aw]])
    B1t = np.vstack([B1 @ Cw @ Bw, Bw])
    B2t = np.vstack([B3, np.zeros((nw, B3.shape[1]))])
    C1t = np.hstack([veh["C1"], np.zeros((veh["C1"].shape[0], nw))])
    C2t = np.hstack([veh["C2"], np.zeros((veh["C2"].shape[0], nw))])
    return {
        "A": At,
        "B1": B1t,
        "B2": B2t,
        "C1": C1t,
        "D1": veh["D1"].copy(),
        "C2": C2t,
        "D": veh["D"].copy(),
        "W": trk["W"],
    }


# ---------------------------------------------------------------------------
# Exact wheel delays: stationary RMS from lagged covariances (no Pade, no quadrature)
# ---------------------------------------------------------------------------


def wheel_delays(p: dict) -> np.ndarray:
    """zeta_1..zeta_4 of eq (17), s: wheel k meets the profile of wheel 1 that late."""
    V, Lw, Lb = float(p["V"]), float(p["Lw"]), float(p["Lb"])
    return np.array([0.0, 2 * Lw, 2 * Lb, 2 * Lw + 2 * Lb]) / V


def exact_delay_rms(p: dict, modes: int = 1) -> dict:
    """Stationary RMS of the passive vehicle's outputs with the wheel delays kept exact.

    By linearity z(t) = sum_k z_k(t - zeta_k), z_k the response to z_w1 applied at wheel k
    alone.  Stack the shaping filter and four copies of the vehicle (copy k driven by the
    filter at wheel k): s' = F s + G gamma, with stationary covariance P
    (F P + P F^T + W G G^T = 0).  Then E[z_k(t + d) z_l(t)] = C_k e^{F d} P C_l^T for
    d >= 0, and E[z^2] = sum_kl E[z_k(t - zeta_k) z_l(t - zeta_l)] = sum_kl R_kl(zeta_l -
    zeta_k).  A time-domain closed form: one Lyapunov solve and a matrix exponential per
    pair of wheels.  Returns {output: RMS} over :data:`PERFORMANCE_OUTPUTS`.
    """
    veh = vehicle_state_space(p, modes)
    V, Av = float(p["V"]), float(p["Av"])
    a, b = V * float(p["Omega_s"]), V * float(p["Omega_c"])
    W = math.pi * Av / (V * float(p["Omega_s"]) ** 2)
    zeta = wheel_delays(p)
    A, B1, B2, C2 = veh["A"], veh["B1"], veh["B2"], veh["C2"]
    n = A.shape[0]
    N = 2 + 4 * n
    F = np.zeros((N, N))
    F[:2, :2] = [[0.0, 1.0], [-a * b, -(a + b)]]
    G = np.zeros((N, 1))
    G[1, 0] = a * b
    C = []
    for k in range(4):
        blk = slice(2 + k * n, 2 + (k + 1) * n)
        F[blk, blk] = A
        F[blk, 0] = B2[:, k]      # z_w = filter state 1
        F[blk, 1] = B1[:, k]      # z_w' = filter state 2 (gamma does not reach it directly)
        Ck = np.zeros((C2.shape[0], N))
        Ck[:, blk] = C2
        C.append(Ck)
    P = solve_continuous_lyapunov(F, -W * (G @ G.T))
    var = np.zeros(C2.shape[0])
    for k in range(4):
        for l in range(4):
            lag = zeta[l] - zeta[k]
            if lag >= 0:
                R = C[k] @ expm(F * lag) @ P @ C[l].T
            else:
                R = (C[l] @ expm(-F * lag) @ P @ C[k].T).T
            var += np.diag(R)
    return dict(zip(PERFORMANCE_OUTPUTS, np.sqrt(var)))


def closed_loop_exact_delay_rms(p: dict, controller, sensors, noise: dict,
                                modes: int = 1) -> dict:
    """Stationary RMS of the outputs and forces of this file's vehicle closed by a strictly
    proper linear controller, with the wheel delays exact and white sensor noise.

    ``controller`` has matrices A, B, C (and D = 0): xc' = A xc + B y, u = C xc, with
    y = C1 x + D1 u + theta over ``sensors`` (rows built here from the physics), theta
    white with E[theta theta^T] = diag(noise) delta.  The loop state is [x; xc]:

        [x; xc]' = [[A_v, B3 C], [B C1, A + B D1 C]] [x; xc] + wheels + [0; B] theta,

    z = C2 x + D C xc, u = C xc.  The track part is :func:`exact_delay_rms`'s lagged
    covariance of four copies of the loop; the sensor noise is undelayed and independent
    of the track, so its variance (one Lyapunov solve) adds.  Returns {name: RMS} over
    :data:`PERFORMANCE_OUTPUTS` then u1, u2.
    """
    Ac, Bc, Cc = (np.asarray(getattr(controller, k), dtype=float) for k in ("A", "B", "C"))
    assert not np.any(np.asarray(controller.D)), "a strictly proper controller (D = 0)"
    veh = vehicle_state_space(p, modes, measurements=tuple(sensors))
    A, B1, B2, B3, C1, D1, C2, D = (veh[k] for k in ("A", "B1", "B2", "B3", "C1", "D1",
                                                     "C2", "D"))
    n, nc = A.shape[0], Ac.shape[0]
    Acl = np.block([[A, B3 @ Cc], [Bc @ C1, Ac + Bc @ D1 @ Cc]])
    Cout = np.block([[C2, D @ Cc], [np.zeros((Cc.shape[0], n)), Cc]])
    nl, no = n + nc, Cout.shape[0]
    V, Av = float(p["V"]), float(p["Av"])
    a, b = V * float(p["Omega_s"]), V * float(p["Omega_c"])
    W = math.pi * Av / (V * float(p["Omega_s"]) ** 2)
    zeta = wheel_delays(p)
    N = 2 + 4 * nl
    F = np.zeros((N, N))
    F[:2, :2] = [[0.0, 1.0], [-a * b, -(a + b)]]
    G = np.zeros((N, 1))
    G[1, 0] = a * b
    C = []
    for k in range(4):
        blk = slice(2 + k * nl, 2 + (k + 1) * nl)
        F[blk, blk] = Acl
        F[2 + k * nl:2 + k * nl + n, 0] = B2[:, k]
        F[2 + k * nl:2 + k * nl + n, 1] = B1[:, k]
        Ck = np.zeros((no, N))
        Ck[:, blk] = Cout
        C.append(Ck)
    P = solve_continuous_lyapunov(F, -W * (G @ G.T))
    var = np.zeros(no)
    for k in range(4):
        for l in range(4):
            lag = zeta[l] - zeta[k]
            if lag >= 0:
                R = C[k] @ expm(F * lag) @ P @ C[l].T
            else:
                R = (C[l] @ expm(-F * lag) @ P @ C[k].T).T
            var += np.diag(R)
    Bn = np.vstack([np.zeros((n, len(sensors))), Bc])
    Pn = solve_continuous_lyapunov(Acl, -Bn @ np.diag([noise[s] for s in sensors]) @ Bn.T)
    var += np.diag(Cout @ Pn @ Cout.T)
    return dict(zip(PERFORMANCE_OUTPUTS + ("u1", "u2"), np.sqrt(var)))


def lagged(ctrl, bw):
    """``ctrl`` followed by w/(s + w) on each force, w = 2 pi bw (Hz), written out by hand:
    states [xc; f], f' = w (C xc + D y - f), u = f.  inf: ``ctrl`` itself."""
    import math

    import numpy as np

    from flexrail.runtime.plant.blocks import LinearController
    if bw == math.inf:
        return ctrl
    w, nc, m = 2.0 * math.pi * bw, ctrl.A.shape[0], ctrl.C.shape[0]
    A = np.block([[ctrl.A, np.zeros((nc, m))], [w * ctrl.C, -w * np.eye(m)]])
    return LinearController(A, np.vstack([ctrl.B, w * ctrl.D]),
                            np.hstack([np.zeros((m, nc)), np.eye(m)]), np.zeros_like(ctrl.D),
                            ctrl.sensors, ctrl.actuators)


def actuated(v, bw):
    """The vehicle driven through w/(s + w) lags, w = 2 pi bw (Hz), written out by hand:
    states [x; f], the commands in, the forces f as the outputs ``u1``, ``u2`` after the
    vehicle's own performance outputs (whose ``u`` columns become state columns)."""
    import math

    import numpy as np

    from flexrail.runtime.plant.blocks import Vehicle
    w, n, m = 2.0 * math.pi * bw, v.A.shape[0], v.B3.shape[1]
    pad = np.zeros((m, v.B1.shape[1]))
    C2 = np.vstack([np.hstack([v.C2, v.D]), np.hstack([np.zeros((m, n)), np.eye(m)])])
    return Vehicle(np.block([[v.A, v.B3], [np.zeros((m, n)), -w * np.eye(m)]]),
                   np.vstack([v.B1, pad]), np.vstack([v.B2, pad]),
                   np.vstack([np.zeros((n, m)), w * np.eye(m)]), np.hstack([v.C1, v.D1]),
                   np.zeros_like(v.D1), C2, np.zeros((C2.shape[0], m)),
                   v.states + tuple(f"f_{u}" for u in v.actuators), v.sensors,
                   v.performance + tuple(f"force_{u}" for u in v.actuators), v.actuators)


def loaded_point(base, speed_kmh, payload):
    """The parameter set at (speed, payload), written out by hand (not the runtime's
    operating_point): a full car is 60 passengers of 80 kg spread along the body, so the
    payload adds dM to Mb and the inertia of a uniform rod, dM L^2 / 12, to Ib."""
    from dataclasses import replace
    dM = payload * 60 * 80.0
    v = dict(base.vehicle)
    v["Mb"] = base.vehicle["Mb"] + dM
    v["Ib"] = base.vehicle["Ib"] + dM * v["L"] ** 2 / 12.0
    return replace(base, V=speed_kmh / 3.6, vehicle=v)
