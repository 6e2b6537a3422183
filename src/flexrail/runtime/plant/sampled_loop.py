"""A sampled-data loop on the exact-delay plant, one copy per wheel: its blocks and the
sample map, and the flows of the copies between samples.

The loop of :mod:`flexrail.runtime.plant.sampled` (whose docstring states the equations)
is a set of copies with state a = [x_f; x; u; x_c]: between samples
:math:`\\dot a_k = F_k a_k + [B_f; 0; 0]\\gamma`, at a sample :math:`a_k \\leftarrow J a_k`.
:class:`SampledLoop` holds the blocks and J (the algebraic loop through D D1 solved);
:class:`Flows` gives the transitions :math:`\\Phi_k(s)` and the noise integrals
:math:`Q_{kl}(s)` (Van Loan), each on a stack of durations in one matrix exponential.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from flexrail.errors import DesignError, ParameterError
from flexrail.runtime.plant.blocks import LinearController, TrackBlocks, Vehicle

__all__ = ["SampledLoop", "check_controller", "sampled_loop", "Flows"]


# ---------------------------------------------------------------- the sampled loop
@dataclass(frozen=True, eq=False)
class SampledLoop:
    """One copy of the loop, state a = [xf; x; u; xc] (sizes nf, n, m, nc)."""

    Af: np.ndarray
    Bf: np.ndarray
    W: float
    A: np.ndarray
    B3: np.ndarray
    G: tuple[np.ndarray, ...]    # (n, nf) per wheel
    J: np.ndarray                # (na, na): the sample, on a (identity on xf)
    J_noise: np.ndarray          # (na, r): θ into a at a sample
    C: np.ndarray                # (p + m, na): [z; u] from a
    h: float

    @property
    def sizes(self) -> tuple[int, int, int, int]:
        nf, n, m = self.Af.shape[0], self.A.shape[0], self.B3.shape[1]
        return nf, n, m, self.J.shape[0] - nf - n - m

    def scaled(self, scale: np.ndarray) -> SampledLoop:
        """The same loop in the coordinates a = diag(scale) ã.

        The states' variances span ~13 decades (m² to N²); in coordinates of unit
        variance the Stein equations and their residuals lose nothing to that spread.
        """
        nf, n, m, _ = self.sizes
        f, x, u = scale[:nf], scale[nf:nf + n], scale[nf + n:nf + n + m]
        return SampledLoop(self.Af * f[None, :] / f[:, None], self.Bf / f[:, None], self.W,
                     self.A * x[None, :] / x[:, None], self.B3 * u[None, :] / x[:, None],
                     tuple(G * f[None, :] / x[:, None] for G in self.G),
                     self.J * scale[None, :] / scale[:, None], self.J_noise / scale[:, None],
                     self.C * scale[None, :], self.h)


def check_controller(vehicle: Vehicle, controller: LinearController) -> None:
    if not isinstance(controller, LinearController) or not controller.is_discrete:
        raise ParameterError("controller", getattr(controller, "name", controller),
                             "a discrete LinearController (dt set); use exact_rms for a "
                             "continuous one")
    if controller.sensors != vehicle.sensors or controller.actuators != vehicle.actuators:
        raise ParameterError("controller", controller.name,
                             f"sensors {list(controller.sensors)} and actuators "
                             f"{list(controller.actuators)} must be the vehicle's "
                             f"{list(vehicle.sensors)}, {list(vehicle.actuators)}")


def sampled_loop(vehicle: Vehicle, track: TrackBlocks, c: LinearController) -> SampledLoop:
    """The sample map J (algebraic loop through D D1 solved) and the blocks of a copy."""
    v = vehicle
    n, m, r, nc, nf = v.A.shape[0], len(v.actuators), len(v.sensors), c.n_states, \
        track.Af.shape[0]
    loop_gain = np.eye(m) - c.D @ v.D1
    size = 1.0 + np.linalg.norm(c.D @ v.D1, 2)
    if np.linalg.svd(loop_gain, compute_uv=False)[-1] <= 1e-12 * size:
        raise DesignError(f"controller {c.name}: I - D D1 is singular (the algebraic loop "
                          f"through the sensors' feed-through has no unique force)")
    Mi = np.linalg.inv(loop_gain)
    ix, iu, ic = slice(nf, nf + n), slice(nf + n, nf + n + m), slice(nf + n + m, None)
    na = nf + n + m + nc
    J = np.zeros((na, na))
    J[:nf, :nf] = np.eye(nf)
    J[ix, ix] = np.eye(n)
    J[iu, ix] = Mi @ c.D @ v.C1                       # u = M (C xc + D C1 x + D θ)
    J[iu, ic] = Mi @ c.C
    y_x = v.C1 + v.D1 @ J[iu, ix]                     # y = C1 x + D1 u + θ
    J[ic, ix] = c.B @ y_x
    J[ic, ic] = c.A + c.B @ v.D1 @ J[iu, ic]
    J_noise = np.zeros((na, r))
    J_noise[iu] = Mi @ c.D
    J_noise[ic] = c.B @ (np.eye(r) + v.D1 @ Mi @ c.D)
    C = np.zeros((len(v.performance) + m, na))
    C[:len(v.performance), ix] = v.C2
    C[:len(v.performance), iu] = v.D
    C[len(v.performance):, iu] = np.eye(m)
    G = tuple(np.outer(v.B1[:, k], track.Cf[1]) + np.outer(v.B2[:, k], track.Cf[0])
              for k in range(4))
    return SampledLoop(track.Af, track.Bf, track.W, v.A, v.B3, G, J, J_noise, C, c.dt)


# ---------------------------------------------------------------- flows between samples
class Flows:
    """Transitions :math:`\\Phi_k(s)` of the copies and the noise integrals Q_kl(s).

    Every function takes an array of durations and calls ``scipy.linalg.expm`` once on
    the stack (one call per stack is far cheaper than one per matrix).
    """

    def __init__(self, loop: SampledLoop) -> None:
        self.loop = loop
        nf, n, m, _ = loop.sizes
        self.nf, self.nq, self.na = nf, n + m, loop.J.shape[0]
        self.ncont = nf + n + m     # [xf; x; u]: the part of a copy that moves between samples

    def _generator(self, ks, held: bool = True) -> np.ndarray:
        """Of [xf; x_k; u_k; ...] for the copies ks (u is held between samples), or of
        [xf; x_k; ...] without the forces (``held=False``: what the noise reaches)."""
        L, nf = self.loop, self.nf
        n = L.A.shape[0]
        width = self.nq if held else n
        size = nf + len(ks) * width
        F = np.zeros((size, size))
        F[:nf, :nf] = L.Af
        for i, k in enumerate(ks):
            o = nf + i * width
            F[o:o + n, :nf] = L.G[k]
            F[o:o + n, o:o + n] = L.A
            if held:
                F[o:o + n, o + n:o + self.nq] = L.B3
        return F

    def transitions(self, k: int, s) -> np.ndarray:
        """:math:`\\Phi_k(s)`, (N, na, na)."""
        s = np.atleast_1d(np.asarray(s, dtype=float))
        E = scipy.linalg.expm(self._generator((k,))[None] * s[:, None, None])
        out = np.zeros((s.size, self.na, self.na))
        out[:] = np.eye(self.na)
        out[:, :self.ncont, :self.ncont] = E
        return out

    def noisy(self, ks, s):
        """([Φ_k(s) for k in ks], {(k, l): Q_kl(s)}), each (N, na, na); Q by Van Loan [2]_
        on [xf; x_k; ...] alone (the noise does not reach the held forces)."""
        s = np.atleast_1d(np.asarray(s, dtype=float))
        F = self._generator(ks, held=False)
        size, nf, n = F.shape[0], self.nf, self.loop.A.shape[0]
        big = np.zeros((2 * size, 2 * size))
        big[:size, :size] = -F
        big[:nf, size:size + nf] = self.loop.W * (self.loop.Bf @ self.loop.Bf.T)
        big[size:, size:] = F.T
        E = scipy.linalg.expm(big[None] * s[:, None, None])
        Q = np.swapaxes(E[:, size:, size:], 1, 2) @ E[:, :size, size:]
        Q = 0.5 * (Q + np.swapaxes(Q, 1, 2))
        rows = [np.r_[0:nf, nf + i * n:nf + (i + 1) * n] for i in range(len(ks))]
        cont = np.r_[0:nf + n]                       # [xf; x] inside a copy's state
        Qs = {}
        for i, k in enumerate(ks):
            for j, l in enumerate(ks):
                Qa = np.zeros((s.size, self.na, self.na))
                Qa[:, cont[:, None], cont[None, :]] = Q[:, rows[i]][:, :, rows[j]]
                Qs[(k, l)] = Qa
        return [self.transitions(k, s) for k in ks], Qs
