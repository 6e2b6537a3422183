"""Disk margins at the actuator inputs, and the actuator bandwidths a loop tolerates.

The loop is broken at the actuator commands u (negative-feedback convention): the plant
P from u to the sensors y has no delay (the wheel delays act on the track input only), so
the return ratio :math:`L = -KP` is rational, and for a discrete controller the plant is
sampled with a zero-order hold (exact for a static perturbation of the held command).
With the input sensitivity :math:`S = (I + L)^{-1}` and :math:`M = S - I/2`, a symmetric
(skew σ = 0) complex perturbation of the inputs

.. math::

    u \\to F u, \\qquad F = (I + \\Delta/2)(I - \\Delta/2)^{-1}, \\qquad
    \\det(I + LF) = 0 \\iff \\det(I - M\\Delta) = 0,

leaves the loop stable for every :math:`|\\delta_i| < \\alpha` where [1]_

.. math::

    \\alpha_i = \\frac{1}{\\max_\\omega |M_{ii}(j\\omega)|}\\ \\text{(loop at a time, the
    others closed)}, \\qquad
    \\alpha = \\frac{1}{\\max_\\omega \\mu_\\Delta(M)}\\ \\text{(all inputs at once)},

Δ complex diagonal.  For two complex scalar blocks μ equals its D-scaled upper bound,
:math:`\\mu^2 = \\tfrac12(t + \\sqrt{t^2 - 4|\\det M|^2})`,
:math:`t = |M_{11}|^2 + |M_{22}|^2 + 2|M_{12}||M_{21}|` (what python-control's MIMO
``disk_margins`` computes with slycot's ab13md); the unstructured
:math:`1/\\max\\bar\\sigma(M)` is a stricter bound, reported beside it.  A margin α
guarantees the simultaneous gain and phase variations

.. math::

    g \\in \\left[\\frac{1 - \\alpha/2}{1 + \\alpha/2}, \\frac{1 + \\alpha/2}{1 - \\alpha/2}
    \\right], \\qquad |\\varphi| \\le 2\\arctan(\\alpha/2).

Peaks are found on a frequency grid (ω = 0 included), each refined between its grid
neighbours by a bounded scalar search.

.. [1] P. Seiler, A. Packard, P. Gahinet, "An introduction to disk margins", IEEE Control
   Systems Magazine 40(5), 2020.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np
import scipy.linalg
import scipy.optimize

from flexrail.errors import ParameterError
from flexrail.runtime.plant.actuator import actuated_vehicle, is_ideal
from flexrail.runtime.plant.blocks import LinearController, Vehicle

__all__ = ["CONTINUOUS_OMEGA", "InputLoop", "DiskMargins", "BandwidthRange", "input_loop",
           "disk_margins", "disk_gain_phase", "perturbed_stable", "destabilising_perturbation",
           "bandwidth_range"]

CONTINUOUS_OMEGA = 2.0 * math.pi * np.geomspace(1e-2, 2e3, 700)     # rad/s


class _Response:
    """:math:`C(pI - A)^{-1}B + D` as a function of the complex points: the pole-residue
    form where the eigenvectors are well conditioned, else one LU solve per point.  The
    eigen-decomposition is made once, so the many single-point evaluations of a margin's
    refinement cost a product each (the same numbers as decomposing anew every time).

    Not the Schur form for the second case: the controllers hold entries from 1e-3 to
    1e11 (physical units, Padé-12 blocks), and a unitary similarity mixes them; measured
    on the shipped LQG/LTR, its responses were off by 5e-3 where the pivoted LU solve of
    pI - A is within 3e-13 of a 40-digit solve."""

    def __init__(self, A, B, C, D) -> None:
        self.A, self.B, self.C, self.D = A, B, C, D
        self.modal = None
        if A.shape[0]:
            lam, V = np.linalg.eig(A)
            if np.linalg.cond(V) < 1e8:
                self.modal = (lam, C @ V, np.linalg.solve(V, B))

    def __call__(self, points: np.ndarray) -> np.ndarray:
        """(N, p, m) at ``points``."""
        A, B, C, D = self.A, self.B, self.C, self.D
        n = A.shape[0]
        if n == 0:
            return np.broadcast_to(D, (points.size,) + D.shape).astype(complex)
        if self.modal is not None:
            lam, CV, VB = self.modal
            H = np.einsum("pi,ni,im->npm", CV, 1.0 / (points[:, None] - lam[None, :]), VB)
        else:       # stacked solves, 128 points at a time (each the LU solve of its own)
            eye = np.eye(n)
            chunks = np.array_split(points, max(1, -(-points.size // 128)))
            H = np.concatenate([C @ np.linalg.solve(chunk[:, None, None] * eye - A, B)
                                for chunk in chunks])
        return H + D


def _response(A, B, C, D, points: np.ndarray) -> np.ndarray:
    """(N, p, m): :math:`C(pI - A)^{-1}B + D` at the complex ``points``."""
    return _Response(A, B, C, D)(points)


@dataclass(frozen=True, eq=False)
class InputLoop:
    """A loop broken at the actuator commands: the plant :math:`x' = Ax + Bu` (discrete:
    :math:`x[k+1] = Ax[k] + Bu[k]` at the controller's dt), :math:`y = Cx + Du`, and the
    controller from y to u."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    controller: LinearController

    @property
    def dt(self) -> float | None:
        return self.controller.dt

    @property
    def inputs(self) -> tuple[str, ...]:
        return self.controller.actuators

    def closed_loop_matrix(self, input_gain: np.ndarray | None = None) -> np.ndarray:
        """The closed loop's state matrix, with u → ``input_gain`` u at the plant inputs
        (a static, possibly complex, perturbation; None: the nominal loop)."""
        c = self.controller
        B, D = self.B, self.D
        if input_gain is not None:
            B, D = B @ input_gain, D @ input_gain
        E = np.linalg.inv(np.eye(B.shape[1]) - c.D @ D)        # u = E (Cc xc + Dc C x)
        return np.block([[self.A + B @ E @ c.D @ self.C, B @ E @ c.C],
                         [c.B @ (self.C + D @ E @ c.D @ self.C), c.A + c.B @ D @ E @ c.C]])

    def is_stable(self, input_gain: np.ndarray | None = None) -> bool:
        ev = np.linalg.eigvals(self.closed_loop_matrix(input_gain))
        return bool(np.max(np.abs(ev)) < 1.0) if self.dt else bool(np.max(ev.real) < 0.0)

    def return_ratio(self, omega: np.ndarray) -> np.ndarray:
        """(N, m, m): :math:`L = -K(\\cdot)P(\\cdot)` at s = jω (discrete: z = e^{jωdt})."""
        omega = np.atleast_1d(np.asarray(omega, dtype=float))
        pts = np.exp(1j * omega * self.dt) if self.dt else 1j * omega
        return -self._controller_response(pts) @ self._plant_response(pts)

    @cached_property
    def _plant_response(self) -> _Response:
        return _Response(self.A, self.B, self.C, self.D)

    @cached_property
    def _controller_response(self) -> _Response:
        c = self.controller
        return _Response(c.A, c.B, c.C, c.D)

    def balanced_sensitivity(self, omega: np.ndarray) -> np.ndarray:
        """(N, m, m): :math:`M = (I + L)^{-1} - I/2`."""
        Lw = self.return_ratio(omega)
        m = Lw.shape[1]
        return np.linalg.inv(np.eye(m) + Lw) - 0.5 * np.eye(m)


def input_loop(vehicle: Vehicle, controller: LinearController,
               bandwidth_hz: float | None = None) -> InputLoop:
    """The loop of ``controller`` on ``vehicle`` broken at the commands, the first-order
    actuator of ``bandwidth_hz`` (None or inf: ideal) in the plant; ZOH-sampled at the
    controller's dt if it is discrete."""
    if controller.sensors != vehicle.sensors or controller.actuators != vehicle.actuators:
        raise ParameterError("controller", controller.name,
                             f"sensors {list(controller.sensors)} and actuators "
                             f"{list(controller.actuators)} must be the vehicle's "
                             f"{list(vehicle.sensors)}, {list(vehicle.actuators)}")
    v = vehicle if is_ideal(bandwidth_hz) else actuated_vehicle(vehicle, bandwidth_hz)
    A, B = v.A, v.B3
    if controller.dt:
        n, m = B.shape
        Mx = np.zeros((n + m, n + m))
        Mx[:n, :n], Mx[:n, n:] = A, B
        E = scipy.linalg.expm(Mx * controller.dt)
        A, B = E[:n, :n], E[:n, n:]
    return InputLoop(A, B, v.C1, v.D1, controller)


def disk_gain_phase(alpha: float) -> tuple[float, float]:
    """(gain ± dB, phase ± deg) that a symmetric disk margin ``alpha`` guarantees
    (module docstring); α ≥ 2 guarantees any gain increase (inf dB)."""
    if not math.isfinite(alpha):
        return math.nan, math.nan
    gain = 20.0 * math.log10((1 + alpha / 2) / (1 - alpha / 2)) if alpha < 2.0 else math.inf
    return gain, math.degrees(2.0 * math.atan(alpha / 2.0))


@dataclass(frozen=True)
class DiskMargins:
    """Symmetric disk margins of one loop (NaN when the nominal loop is not stable);
    ``*_hz`` the frequency of each peak."""

    inputs: tuple[str, ...]
    loop_at_a_time: tuple[float, ...]
    loop_at_a_time_hz: tuple[float, ...]
    simultaneous: float
    simultaneous_hz: float
    unstructured: float
    unstructured_hz: float
    stable: bool
    dt: float | None = None

    @property
    def smallest_loop_at_a_time(self) -> float:
        return min(self.loop_at_a_time)

    def of(self, name: str) -> float:
        """The margin called ``name``: an input, ``simultaneous`` or ``unstructured``."""
        if name in self.inputs:
            return self.loop_at_a_time[self.inputs.index(name)]
        return {"simultaneous": self.simultaneous, "unstructured": self.unstructured}[name]

    def peak_hz(self, name: str) -> float:
        if name in self.inputs:
            return self.loop_at_a_time_hz[self.inputs.index(name)]
        return {"simultaneous": self.simultaneous_hz, "unstructured": self.unstructured_hz}[name]

    def as_dict(self) -> dict[str, float]:
        """Flat figures: ``disk_margin.<name>``, ``disk_gm_db.<name>``, ``disk_pm_deg.<name>``
        and ``disk_peak_hz.<name>`` for each input, ``simultaneous`` and ``unstructured``."""
        out: dict[str, float] = {}
        for name in self.inputs + ("simultaneous", "unstructured"):
            a = self.of(name)
            g, p = disk_gain_phase(a)
            out.update({f"disk_margin.{name}": a, f"disk_gm_db.{name}": g,
                        f"disk_pm_deg.{name}": p, f"disk_peak_hz.{name}": self.peak_hz(name)})
        return out


def _peaks(M: np.ndarray) -> list[np.ndarray]:
    """Per frequency: |M_ii| for each i, μ (complex diagonal Δ) and σ̄ of M (N, m, m)."""
    m = M.shape[1]
    a = np.abs(M)
    diag = [a[:, i, i] for i in range(m)]
    if m == 1:
        return diag + [a[:, 0, 0], a[:, 0, 0]]
    det = np.abs(M[:, 0, 0] * M[:, 1, 1] - M[:, 0, 1] * M[:, 1, 0])

    def sigma_max(t):
        return np.sqrt(0.5 * (t + np.sqrt(np.maximum(t * t - 4.0 * det * det, 0.0))))
    t_mu = a[:, 0, 0] ** 2 + a[:, 1, 1] ** 2 + 2.0 * a[:, 0, 1] * a[:, 1, 0]
    return diag + [sigma_max(t_mu), sigma_max(np.sum(a * a, axis=(1, 2)))]


def disk_margins(loop: InputLoop, omega: np.ndarray | None = None) -> DiskMargins:
    """Symmetric disk margins of ``loop`` at its inputs (module docstring).

    Parameters
    ----------
    loop : InputLoop (at most two inputs: the closed form of μ is for two blocks)
    omega : rad/s, optional
        The grid the peaks are sought on; default :data:`CONTINUOUS_OMEGA`, or for a
        discrete loop 700 log-spaced points from 0.01 Hz to the Nyquist frequency.
    """
    m = loop.B.shape[1]
    if m > 2:
        raise ParameterError("loop inputs", m, "one or two actuator inputs")
    nan = (math.nan,) * m
    if not loop.is_stable():
        return DiskMargins(loop.inputs, nan, nan, math.nan, math.nan, math.nan, math.nan,
                           False, loop.dt)
    if omega is None:
        omega = CONTINUOUS_OMEGA if not loop.dt else 2.0 * math.pi * np.geomspace(
            1e-2, 0.5 / loop.dt, 700)
    omega = np.concatenate([[0.0], np.asarray(omega, dtype=float)])
    grid = _peaks(loop.balanced_sensitivity(omega))
    alphas, hz = [], []
    for j, values in enumerate(grid):
        k = int(np.argmax(values))
        lo, hi = omega[max(k - 1, 0)], omega[min(k + 1, omega.size - 1)]
        res = scipy.optimize.minimize_scalar(
            lambda w: -_peaks(loop.balanced_sensitivity(np.array([w])))[j][0],
            bounds=(lo, hi), method="bounded", options={"xatol": 1e-9 * max(hi, 1.0)})
        refined = -float(res.fun) > values[k]
        alphas.append(1.0 / max(float(values[k]), -float(res.fun)))
        hz.append(float(res.x if refined else omega[k]) / (2.0 * math.pi))
    return DiskMargins(loop.inputs, tuple(alphas[:m]), tuple(hz[:m]), alphas[m], hz[m],
                       alphas[m + 1], hz[m + 1], True, loop.dt)


def perturbed_stable(loop: InputLoop, deltas) -> bool:
    """Stability with the complex gains :math:`F_i = (1 + \\delta_i/2)/(1 - \\delta_i/2)`
    at the inputs: an eigenvalue test of the perturbed loop, independent of any
    frequency grid (a check of :func:`disk_margins`)."""
    d = np.asarray(deltas, dtype=complex)
    return loop.is_stable(np.diag((1 + d / 2) / (1 - d / 2)))


def destabilising_perturbation(loop: InputLoop, margins: DiskMargins, which: str
                               ) -> np.ndarray:
    """The smallest δ (one per input) that puts a closed-loop pole at the peak of the
    margin ``which`` (an input or ``simultaneous``): det(I - MΔ) = 0 there.  One loop:
    δ_i = 1/M_ii; both: from the top singular vectors of the optimally D-scaled M."""
    M = loop.balanced_sensitivity(np.array([2.0 * math.pi * margins.peak_hz(which)]))[0]
    m = M.shape[0]
    if which in loop.inputs:
        d = np.zeros(m, dtype=complex)
        i = loop.inputs.index(which)
        d[i] = 1.0 / M[i, i]
        return d
    if which != "simultaneous":
        raise ParameterError("which", which, f"one of {list(loop.inputs)} or 'simultaneous'")
    if m == 1:
        return np.array([1.0 / M[0, 0]])
    s = math.sqrt(abs(M[1, 0]) / abs(M[0, 1])) if abs(M[0, 1]) > 0 and abs(M[1, 0]) > 0 \
        else 1.0
    Dm = np.diag([s, 1.0])
    U, sv, Vh = np.linalg.svd(Dm @ M @ np.linalg.inv(Dm))
    # Δ u = v/σ makes D M D^-1 Δ u = u; at the optimal scaling |u_i| = |v_i|
    return np.array([Vh[0].conj()[i] / U[i, 0] for i in range(m)]) / sv[0]


@dataclass(frozen=True)
class BandwidthRange:
    """The interval of first-order actuator bandwidths (Hz) around ``around_hz`` for which
    the loop is stable: ``min_hz`` (``floor_hz`` when stable down to the grid's floor),
    ``max_hz`` (inf: stable up to the grid's top and with the ideal actuator); NaN when
    unstable at ``around_hz``.  ``unstable_hz``: the grid points outside it."""

    min_hz: float
    max_hz: float
    ideal_stable: bool
    around_hz: float
    floor_hz: float
    top_hz: float
    unstable_hz: tuple[float, ...]

    def covers(self, lo_hz: float, hi_hz: float) -> bool:
        """Whether every bandwidth from ``lo_hz`` to ``hi_hz`` (inf: ideal) is stable."""
        return self.min_hz <= lo_hz and (self.max_hz >= hi_hz)


def bandwidth_range(vehicle: Vehicle, controller: LinearController, around_hz: float = 20.0,
                    floor_hz: float = 1.0, top_hz: float = 1e4, points: int = 41,
                    rtol: float = 0.01) -> BandwidthRange:
    """Stability against the true actuator bandwidth: a log grid from ``floor_hz`` to
    ``top_hz`` plus the ideal actuator, each edge of the stable interval around
    ``around_hz`` bisected (geometrically) to ``rtol``."""
    def stable(bw: float) -> bool:
        return input_loop(vehicle, controller, bw).is_stable()
    grid = np.geomspace(floor_hz, top_hz, points)
    ok = [stable(float(b)) for b in grid]
    ideal = stable(math.inf)
    bad = tuple(float(b) for b, s in zip(grid, ok) if not s)
    k0 = int(np.argmin(np.abs(np.log(grid / around_hz))))
    if not stable(float(around_hz)):
        return BandwidthRange(math.nan, math.nan, ideal, around_hz, floor_hz, top_hz, bad)

    def edge(good: float, poor: float) -> float:
        while abs(math.log(poor / good)) > math.log1p(rtol):
            mid = math.sqrt(good * poor)
            good, poor = (mid, poor) if stable(mid) else (good, mid)
        return good
    lo = k0
    while lo > 0 and ok[lo - 1]:
        lo -= 1
    hi = k0
    while hi < points - 1 and ok[hi + 1]:
        hi += 1
    start_lo = float(grid[lo]) if ok[lo] else float(around_hz)
    start_hi = float(grid[hi]) if ok[hi] else float(around_hz)
    mn = floor_hz if lo == 0 and ok[0] else edge(start_lo, float(grid[lo - 1] if ok[lo]
                                                                   else grid[lo]))
    if hi == points - 1 and ok[hi]:
        mx = math.inf if ideal else float(top_hz)
    else:
        mx = edge(start_hi, float(grid[hi + 1] if ok[hi] else grid[hi]))
    return BandwidthRange(float(mn), float(mx), ideal, around_hz, floor_hz, top_hz, bad)
