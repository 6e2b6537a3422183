"""The LQG controller in discrete time, as it is embedded: exact zero-order hold, rounded.

The continuous controller of :func:`flexrail.runtime.control.lqg.design_lqg` (section IV of [1]_)

.. math::

    \\dot{\\hat x} = A_c \\hat x + B_c y, \\quad u = C_c \\hat x, \\qquad
    A_c = A - B_u K - L (C_1 - D_1 K), \\; B_c = L, \\; C_c = -K,

is sampled every :math:`\\Delta t` with the measurements held over each step (zero-order
hold of y):

.. math::

    \\hat x[k+1] = A_d \\hat x[k] + B_d y[k], \\qquad u[k] = C_d \\hat x[k] + D_d y[k],

    \\exp\\left(\\begin{bmatrix} A_c & B_c \\\\ 0 & 0 \\end{bmatrix} \\Delta t\\right)
    = \\begin{bmatrix} A_d & B_d \\\\ 0 & I \\end{bmatrix}, \\qquad C_d = -K, \\; D_d = 0.

:math:`u[k]` needs only :math:`\\hat x[k]`, so a controller computes the force first and
then updates its state with the measurement taken while that force acts.

For the generated C every coefficient is rounded to :data:`EMIT_DIGITS` significant
digits (:meth:`DiscreteLQG.rounded`), and the Python :class:`DiscreteLQG` the tests compare
the C with is built from those same rounded numbers, so the two controllers are the same
numbers.  The rounding absorbs last-bit noise in the discretisation; it cannot absorb the
design's sensitivity: for this model a relative change of 1e-15 in A moves the Kalman gain
by ~6e-10 of its largest entry, and 613 of the 616 printed coefficients change when the
plant's numbers differ in their last bits.  Byte-identical regeneration therefore rests on
designing from the same numbers with the same libraries -- ``flexrail generate`` and
``flexrail export-controller`` both use the generated module's numbers, and the result is
the same across processes, hash seeds and BLAS thread counts on one machine -- while
another platform's LAPACK may give coefficients that agree to ~1e-9 of each table's scale
but not in every printed digit.

.. [1] K. K. Khadanga, L. H. Hyol, "Active Linear Quadratic Gaussian Secondary
   Suspension Control of Flexible Bodied Railway Vehicle", eqs (19)-(22).
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace

import numpy as np
import scipy.linalg

from flexrail.errors import DesignError, ParameterError
from flexrail.params import parse_sample_time
from flexrail.runtime.control.lqg import LQGDesign
from flexrail.runtime.plant.system import Plant
from flexrail.runtime.plant.simulate import zoh_discretise

__all__ = ["EMIT_DIGITS", "METHOD", "DiscreteLQG", "SampledDataLoop",
           "discretise_controller", "sampled_data_loop"]

EMIT_DIGITS = 12          # significant digits of every emitted coefficient
METHOD = ("exact zero-order hold of the continuous LQG controller (measurements y held "
          "over each step): [[Ad, Bd], [0, I]] = expm([[Ac, Bc], [0, 0]] dt), Cd = -K, Dd = 0")


def _round(value: float, digits: int = EMIT_DIGITS) -> float:
    return float(f"{value:.{digits}g}")


def _rounded(M: np.ndarray, digits: int = EMIT_DIGITS) -> np.ndarray:
    return np.array([[_round(v, digits) for v in row] for row in np.asarray(M, float)],
                    dtype=float).reshape(np.shape(M))


def _readonly(M) -> np.ndarray:
    arr = np.array(M, dtype=float)
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class DiscreteLQG:
    """The discrete LQG controller, ``xhat[k+1] = Ad xhat[k] + Bd y[k]``,
    ``u[k] = Cd xhat[k] + Dd y[k]``.

    ``sensors`` name the columns of Bd and Dd (the inputs y), ``actuators`` the rows of Cd
    and Dd (the forces u), ``states`` the estimator states (``xhat_<state>``).
    ``weights`` records the design's ``Q`` (per performance output), ``R`` (per actuator)
    and ``V`` (sensor noise intensity per sensor), JSON-safe.

    ``design_hash`` (computed, not given) is the sha256 (16 hex digits) of the
    coefficients rounded to :data:`EMIT_DIGITS` digits, ``dt``, the sensor and actuator
    names and ``model_content_hash``: the same for a controller and its
    :meth:`rounded` copy.
    """

    Ad: np.ndarray
    Bd: np.ndarray
    Cd: np.ndarray
    Dd: np.ndarray
    dt: float
    sensors: tuple[str, ...]
    actuators: tuple[str, ...]
    states: tuple[str, ...]
    model_content_hash: str = ""
    weights: Mapping[str, Mapping[str, float]] = field(default_factory=dict)
    method: str = METHOD
    design_hash: str = field(init=False)

    def __post_init__(self) -> None:
        n, r, m = len(self.states), len(self.sensors), len(self.actuators)
        for name, (rows, cols) in {"Ad": (n, n), "Bd": (n, r), "Cd": (m, n),
                                   "Dd": (m, r)}.items():
            arr = np.asarray(getattr(self, name), dtype=float)
            if arr.shape != (rows, cols):
                raise ParameterError(name, f"array of shape {arr.shape}",
                                     f"expected shape ({rows}, {cols})")
            if not np.all(np.isfinite(arr)):
                raise ParameterError(name, "a matrix with NaN or inf entries",
                                     "all entries finite")
            object.__setattr__(self, name, _readonly(arr))
        object.__setattr__(self, "dt", parse_sample_time(self.dt))
        for name in ("sensors", "actuators", "states"):
            object.__setattr__(self, name, tuple(str(s) for s in getattr(self, name)))
        object.__setattr__(self, "weights", {k: {n: float(v) for n, v in w.items()}
                                             for k, w in self.weights.items()})
        object.__setattr__(self, "design_hash", self._hash())

    def _hash(self) -> str:
        data = {name: _rounded(getattr(self, name)).tolist()
                for name in ("Ad", "Bd", "Cd", "Dd")}
        data.update(dt=self.dt, sensors=list(self.sensors), actuators=list(self.actuators),
                    model_content_hash=self.model_content_hash)
        text = json.dumps(data, sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    # ------------------------------------------------------------ shapes and copies
    @property
    def n_states(self) -> int:
        return len(self.states)

    def rounded(self, digits: int = EMIT_DIGITS) -> "DiscreteLQG":
        """A copy with every coefficient rounded to ``digits`` significant digits.

        ``rounded(EMIT_DIGITS)`` holds exactly the numbers the generated C prints (it prints
        each with ``repr``, which reads back as the same double).
        """
        if not isinstance(digits, int) or not 1 <= digits <= 17:
            raise ParameterError("digits", digits, "must be an integer from 1 to 17")
        return replace(self, **{k: _rounded(getattr(self, k), digits)
                                for k in ("Ad", "Bd", "Cd", "Dd")})

    def initial_state(self) -> np.ndarray:
        """The state of ``flexrail_lqg_init``: zero."""
        return np.zeros(self.n_states)

    # ------------------------------------------------------------ running
    def output(self, state) -> np.ndarray:
        """u[k] from the state alone (valid because Dd = 0; else raises)."""
        if np.any(self.Dd):
            raise DesignError("this controller feeds y through directly (Dd != 0): "
                              "u[k] needs y[k], use step()")
        return self.Cd @ np.asarray(state, dtype=float)

    def step(self, state, y) -> tuple[np.ndarray, np.ndarray]:
        """One sample, as ``flexrail_lqg_step``: ``(u[k], xhat[k+1])`` from xhat[k], y[k]."""
        x = np.asarray(state, dtype=float)
        y = np.asarray(y, dtype=float)
        if x.shape != (self.n_states,) or y.shape != (len(self.sensors),):
            raise ParameterError("state/y", f"shapes {x.shape}, {y.shape}",
                                 f"expected ({self.n_states},) and ({len(self.sensors)},)")
        return self.Cd @ x + self.Dd @ y, self.Ad @ x + self.Bd @ y

    def run(self, Y, state=None) -> np.ndarray:
        """Forces U (N, nu) for measurements Y (N, ny), one row per sample, from ``state``.

        The same recurrence as :meth:`step`, from zero unless ``state`` is given.
        """
        Y = np.asarray(Y, dtype=float)
        if Y.ndim != 2 or Y.shape[1] != len(self.sensors):
            raise ParameterError("Y", f"array of shape {Y.shape}",
                                 f"expected shape (N, {len(self.sensors)})")
        x = self.initial_state() if state is None else np.array(state, dtype=float)
        U = np.empty((Y.shape[0], len(self.actuators)))
        Ad, Bd, Cd, Dd = self.Ad, self.Bd, self.Cd, self.Dd
        BY = Y @ Bd.T                       # all y-terms of the state update at once
        feed = np.any(Dd)
        for k in range(Y.shape[0]):
            U[k] = Cd @ x
            x = Ad @ x + BY[k]
        if feed:
            U += Y @ Dd.T
        return U


def discretise_controller(design: LQGDesign, dt: float, *, model_content_hash: str = "",
                          performance: Sequence[str] | None = None) -> DiscreteLQG:
    """Exact zero-order hold of ``design.controller`` at sample time ``dt`` (module docstring).

    The matrix exponential of the augmented matrix is taken with ``scipy.linalg.expm``
    (:func:`flexrail.runtime.plant.simulate.zoh_discretise`), not through ``control.c2d``: it is
    the same computation (python-control calls scipy's ``cont2discrete``, which takes this
    same exponential), without the round trip through a ``StateSpace``, and the result is
    checked against ``control.c2d(design.controller, dt, 'zoh')`` in the tests.

    Parameters
    ----------
    design : LQGDesign
    dt : float
        Sample time, s, in (0, 0.1].
    model_content_hash : str
        Content hash of the model the controller was designed for (in the design hash).
    performance : sequence of str, optional
        Names of the performance outputs (the rows of ``design.Q``), for ``weights``.
    """
    dt = parse_sample_time(dt)
    Ac, Bc = np.asarray(design.Ac, dtype=float), np.asarray(design.Bc, dtype=float)
    Cc, Dc = -np.asarray(design.K, dtype=float), np.zeros((design.K.shape[0], Bc.shape[1]))
    Ad, Bd = zoh_discretise(Ac, Bc, dt)
    sensors, actuators = tuple(design.measurements), tuple(design.control_inputs)
    p = design.Q.shape[0]
    perf = tuple(performance) if performance is not None else tuple(f"z{i}" for i in range(p))
    if len(perf) != p:
        raise ParameterError("performance", perf, f"expected {p} names (rows of Q)")
    weights = {"Q": dict(zip(perf, np.diag(design.Q))),
               "R": dict(zip(actuators, np.diag(design.R))),
               "V": dict(zip(sensors, np.diag(design.V)))}
    return DiscreteLQG(Ad, Bd, Cc, Dc, dt, sensors, actuators,
                       tuple(f"xhat_{s}" for s in design.states), model_content_hash, weights)


# ---------------------------------------------------------------- the sampled-data loop
@dataclass(frozen=True, eq=False)
class SampledDataLoop:
    """Plant (ZOH at the controller's dt) and discrete controller, closed: state [x; xhat].

    ``x[k+1] = Phi x + Gu u + Gw gamma``, ``y[k] = C1 x + D1 u + theta``,
    ``u[k] = Cd xhat + Dd y``, ``xhat[k+1] = Ad xhat + Bd y``; the noises are held over a
    step with covariances W / dt and V / dt.  Outputs [z; u] at the sample instants
    (``z[k] = C2 x[k] + D u[k]``, with the force that acts from t_k on); with Dd ≠ 0 the
    sensor noise reaches them directly (``D_noise``).
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    noise_covariance: np.ndarray
    outputs: tuple[str, ...]
    dt: float
    D_noise: np.ndarray | None = None      # outputs from [gamma; theta] at the same instant

    @property
    def spectral_radius(self) -> float:
        return float(np.max(np.abs(np.linalg.eigvals(self.A))))

    def stationary_rms(self) -> dict[str, float]:
        """Exact stationary RMS of [z; u] at the samples (discrete Lyapunov equation).

        .. math::

            P = A P A^T + B \\Sigma B^T, \\qquad
            \\mathrm{rms} = \\sqrt{\\mathrm{diag}(C P C^T)}
        """
        rho = self.spectral_radius
        if rho >= 1.0:
            raise DesignError(f"the sampled-data closed loop at dt = {self.dt:g} s is unstable "
                              f"(spectral radius {rho:.6g} >= 1): no stationary RMS")
        # in LAPACK's balanced coordinates (a power-of-two similarity, exact): unbalanced,
        # a loop of lightly damped modes and fast estimator states keeps a residual of
        # ~1e-6 and its force RMS is 1e-4 off
        _, (t, _) = scipy.linalg.matrix_balance(self.A, permute=False, separate=True)
        A, B, C = self.A / t[:, None] * t[None, :], self.B / t[:, None], self.C * t[None, :]
        P = scipy.linalg.solve_discrete_lyapunov(A, B @ self.noise_covariance @ B.T)
        Y = C @ (0.5 * (P + P.T)) @ C.T
        if self.D_noise is not None:
            Y = Y + self.D_noise @ self.noise_covariance @ self.D_noise.T
        return {n: float(np.sqrt(max(v, 0.0))) for n, v in zip(self.outputs, np.diag(Y))}


def sampled_data_loop(plant: Plant, dlqg: DiscreteLQG, V=None) -> SampledDataLoop:
    """The closed loop of ``plant`` and ``dlqg`` sampled at ``dlqg.dt`` (see the class).

    ``V`` is the sensor noise intensity (default: the design's, ``dlqg.weights['V']``).
    With Dd ≠ 0 (a current-estimator controller) y[k] and u[k] are solved together,
    :math:`u = (I - D_dD_1)^{-1}(C_d\\hat x + D_dC_1x + D_d\\theta)`.
    """
    if tuple(plant.measurements) != dlqg.sensors or tuple(plant.control_inputs) != \
            dlqg.actuators:
        raise ParameterError("controller", dlqg.design_hash,
                             f"sensors {list(dlqg.sensors)} and actuators "
                             f"{list(dlqg.actuators)} must match the plant's")
    dt = dlqg.dt
    q, r = plant.Bw.shape[1], plant.C1.shape[0]
    m, nc = plant.Bu.shape[1], dlqg.n_states
    Phi, G = zoh_discretise(plant.A, np.hstack([plant.Bw, plant.Bu]), dt)
    Gw, Gu = G[:, :q], G[:, q:]
    Ad, Bd, Cd, Dd = dlqg.Ad, dlqg.Bd, dlqg.Cd, dlqg.Dd
    try:
        M = np.linalg.inv(np.eye(m) - Dd @ plant.D1)
    except np.linalg.LinAlgError:
        raise DesignError("the controller's Dd and the sensors' D1 form an algebraic loop "
                          "without a solution (I - Dd D1 is singular)") from None
    # u = Ux x + Uc xhat + Ut theta;  y = C1 x + D1 u + theta
    Ux, Uc, Ut = M @ Dd @ plant.C1, M @ Cd, M @ Dd
    Yx, Yc, Yt = plant.C1 + plant.D1 @ Ux, plant.D1 @ Uc, np.eye(r) + plant.D1 @ Ut
    A = np.block([[Phi + Gu @ Ux, Gu @ Uc], [Bd @ Yx, Ad + Bd @ Yc]])
    B = np.block([[Gw, Gu @ Ut], [np.zeros((nc, q)), Bd @ Yt]])
    C = np.block([[plant.C2 + plant.D @ Ux, plant.D @ Uc], [Ux, Uc]])
    D_noise = np.block([[np.zeros((len(plant.performance), q)), plant.D @ Ut],
                        [np.zeros((m, q)), Ut]]) if np.any(Dd) else None
    if V is None:
        V = [dlqg.weights["V"][s] for s in dlqg.sensors]
    V = np.asarray(V, dtype=float)
    if V.ndim <= 1 and V.size in (1, r):
        V = np.diag(np.broadcast_to(V, (r,)))
    if V.shape != (r, r) or not np.all(np.isfinite(V)):
        raise ParameterError("V", f"array of shape {V.shape}",
                             f"a finite intensity per sensor, ({r},) or ({r}, {r})")
    cov = scipy.linalg.block_diag(np.asarray(plant.W, dtype=float), V) / dt
    return SampledDataLoop(A, B, C, cov, tuple(plant.performance + plant.control_inputs), dt,
                           D_noise)
