"""A time simulation at varying speed and payload with the wheels shifted exactly (issue 18,
point 3): the track a fixed profile in space, each wheel at its own position on it.

1. **The profile in space.**  The generated shaping filter (``track_blocks``) is the time
   form at speed V of the spatial spectrum S(Ω): ω = VΩ, S_t(ω) = S(ω/V)/V (DESIGN.md,
   "Track excitation").  At V = 1 m/s time and distance coincide (t ≡ x, ω ≡ Ω), so the
   same generated blocks evaluated at V = 1 m/s *are* the spatial filter:
   :math:`dX/dx = A_x X + B_x\\gamma_x`, :math:`[z; dz/dx] = C_x X`, γ_x white in x with
   intensity W_x per metre, and their "delays" are the distances d_k (m) of wheel k behind
   wheel 1 (:func:`spatial_track`; nothing restated: a change of the spectrum, of A_v, Ω_c,
   Ω_s or of the wheelbase in ``derive/`` shows here).
2. **A realisation** (:class:`TrackProfile`) on a grid x_i = x₀ + i h: γ_x held over each
   cell with variance W_x / h (band-limited white noise, as :func:`flexrail.runtime.plant.
   simulate.simulate` holds it in time), the filter state at the nodes by the exact
   zero-order hold.  Between nodes the profile is evaluated *exactly* for that held noise,
   :math:`X(x_i + s) = e^{A_x s}X_i + \\int_0^s e^{A_x\\sigma}d\\sigma\\,B_x\\gamma_i`
   (on the filter's eigenvectors, vectorised), so there is no interpolation error: the
   grid only sets the profile's spectrum, :math:`S(\\Omega)\\,\\mathrm{sinc}^2(\\Omega h/2)`.
   :func:`profile_step` picks h so that this factor is within ``tol`` (default 1e-3) of 1
   up to the Nyquist frequency of the simulation's sample time at the highest speed.
3. **The wheels.**  With the leading wheel at x₁(t) (the exact integral of the speed,
   piecewise linear between samples: the trapezoid), wheel k is at x₁(t) − d_k and sees
   :math:`z_{wk}(t) = z(x_1(t) - d_k)`, :math:`\\dot z_{wk}(t) = V(t)\\,z'(x_1(t) - d_k)`.
   At constant speed this is exactly z_w1(t − ζ_k), ζ_k = d_k / V (17).
4. **The loop** (:func:`simulate_path`): the vehicle with its actuators (a
   :class:`flexrail.runtime.plant.blocks.Vehicle`, the commands as inputs, D₁ = 0; the one
   of the current payload), its inputs held over each sample (exact zero-order hold, one
   discretisation per payload), closed by a discrete controller stepped once per sample
   (any :class:`Stepper`: it is given the sample y[k] = C₁x(t_k) + θ[k], θ with covariance
   V/dt, and the current speed and payload, and returns the command u[k] held over the
   sample; DESIGN.md's convention).  The outputs are sampled at t_k, as
   :func:`flexrail.runtime.plant.sampled.sampled_exact_rms` at phase 0 gives them.

The payload changes the vehicle's matrices; its state (displacements and velocities from
static equilibrium) is kept across a change.  The vehicle (16) does not depend on the speed
(only the track does); :func:`simulate_path` asks for one vehicle per payload.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from flexrail.errors import ModelError, ParameterError
from flexrail.runtime.plant.blocks import LinearController, TrackBlocks, Vehicle
from flexrail.runtime.plant.simulate import zoh_discretise, zoh_response

__all__ = ["spatial_track", "profile_step", "TrackProfile", "Path", "Stepper",
           "FrozenStepper", "VaryingResult", "simulate_path", "running_rms"]


def spatial_track(module, values: Mapping[str, float]) -> TrackBlocks:
    """The generated track blocks at V = 1 m/s: the shaping filter in space (per metre), its
    intensity W_x (m), and the wheels' distances d_k (m) behind wheel 1 as ``delays``
    (module docstring, point 1)."""
    v = dict(values)
    v["V"] = 1.0
    return TrackBlocks.of(module, v)


def profile_step(speed_max: float, dt: float, tol: float = 1e-3) -> float:
    """The grid step h (m) at which the held noise's factor sinc²(Ωh/2) stays within ``tol``
    of 1 up to Ω = 2π f_N / V_max, f_N = 1/(2 dt) the simulation's Nyquist frequency:
    1 − sinc²(a) ≤ a²/3 gives h = 2√(3 tol)/Ω."""
    if not (math.isfinite(speed_max) and speed_max > 0.0):
        raise ParameterError("speed_max", speed_max, "a finite speed > 0 (m/s)")
    if not (math.isfinite(tol) and 0.0 < tol < 0.1):
        raise ParameterError("tol", tol, "a tolerance in (0, 0.1)")
    omega = 2.0 * math.pi * (0.5 / float(dt)) / float(speed_max)
    return 2.0 * math.sqrt(3.0 * tol) / omega


@dataclass(frozen=True, eq=False)
class TrackProfile:
    """One realisation of the profile on x₀ + i h (module docstring, point 2): the filter
    states ``X`` at the nodes and the held noise ``gamma`` over each cell."""

    track: TrackBlocks           # the spatial blocks (spatial_track)
    x0: float
    h: float
    X: np.ndarray                # (n + 1, states)
    gamma: np.ndarray            # (n,)

    @classmethod
    def generate(cls, track: TrackBlocks, x_start: float, x_end: float, h: float,
                 seed: int, lead: float | None = None) -> "TrackProfile":
        """A seeded profile covering [x_start, x_end]; the filter starts from rest ``lead``
        metres before x_start (default 40 / the slowest spatial pole: e^-40 of its start
        left)."""
        if not (math.isfinite(h) and h > 0.0):
            raise ParameterError("h", h, "a grid step > 0 (m)")
        if not (math.isfinite(x_start) and math.isfinite(x_end) and x_end > x_start):
            raise ParameterError("x_end", x_end, f"a position beyond x_start = {x_start}")
        if lead is None:
            lead = 40.0 / float(np.min(np.abs(track.poles.real)))
        x0 = float(x_start) - float(lead)
        n = int(math.ceil((float(x_end) - x0) / h)) + 1
        rng = np.random.default_rng(seed)
        gamma = rng.standard_normal(n) * math.sqrt(track.W / h)
        ns = track.Af.shape[0]
        # states at x0 + (i + 1) h from the held noise over cells 0..i (exact ZOH)
        Xn = zoh_response((track.Af, track.Bf, np.eye(ns), np.zeros((ns, 1))),
                          gamma[:, None], h, x0=None)
        Ad, Bd = zoh_discretise(track.Af, track.Bf, h)
        X = np.empty((n + 1, ns))
        X[0] = 0.0
        X[1:] = Xn @ Ad.T + gamma[:, None] * Bd[:, 0][None, :]
        return cls(track, x0, float(h), X, gamma)

    @property
    def x_end(self) -> float:
        return self.x0 + self.h * self.gamma.size

    def _eig(self):
        lam, vec = np.linalg.eig(self.track.Af)
        if np.linalg.cond(vec) > 1e8:
            raise ModelError("the spatial shaping filter is nearly defective: its in-cell "
                             "evaluation by eigenvectors would lose accuracy")
        return lam, vec, np.linalg.inv(vec)

    def states(self, x) -> np.ndarray:
        """(N, states): the filter state at the positions ``x`` (m), exact for the held
        noise (module docstring, point 2)."""
        x = np.asarray(x, dtype=float)
        shape, x = x.shape, x.ravel()
        if x.size and (np.min(x) < self.x0 or np.max(x) > self.x_end):
            raise ParameterError("x", (float(np.min(x)), float(np.max(x))),
                                 f"positions within the profile [{self.x0}, {self.x_end}] m")
        i = np.minimum(np.floor((x - self.x0) / self.h).astype(np.int64), self.gamma.size - 1)
        s = x - (self.x0 + i * self.h)
        lam, vec, inv = self._eig()
        e = np.exp(np.multiply.outer(s, lam))                     # (N, ns)
        g = np.expm1(np.multiply.outer(s, lam)) / lam             # ∫_0^s e^{λσ} dσ
        mod = (self.X[i] @ inv.T) * e + (g * (inv @ self.track.Bf[:, 0])[None, :]) \
            * self.gamma[i][:, None]
        return np.real(mod @ vec.T).reshape(shape + (vec.shape[0],))

    def at(self, x) -> tuple[np.ndarray, np.ndarray]:
        """(z, dz/dx) at the positions ``x`` (m)."""
        out = self.states(x) @ self.track.Cf.T
        return out[..., 0], out[..., 1]


@dataclass(frozen=True, eq=False)
class Path:
    """The motion, sampled every ``dt`` from t = 0: speed (m/s) and payload at each sample,
    the leading wheel at ``x_start`` at t = 0."""

    dt: float
    speed: np.ndarray
    payload: np.ndarray
    x_start: float = 0.0

    def __post_init__(self) -> None:
        v = np.asarray(self.speed, dtype=float).ravel()
        p = np.asarray(self.payload, dtype=float).ravel()
        if v.size < 2 or p.shape != v.shape:
            raise ParameterError("payload", p.shape, f"one payload per speed sample {v.shape}")
        if not np.all(np.isfinite(v) & (v > 0.0)):
            raise ParameterError("speed", "non-positive or non-finite", "speeds > 0 (m/s)")
        if not np.all(np.isfinite(p)):
            raise ParameterError("payload", "non-finite", "finite payloads")
        if not (math.isfinite(self.dt) and self.dt > 0.0):
            raise ParameterError("dt", self.dt, "a sample time > 0 (s)")
        object.__setattr__(self, "speed", v)
        object.__setattr__(self, "payload", p)

    @property
    def t(self) -> np.ndarray:
        return np.arange(self.speed.size) * self.dt

    @property
    def position(self) -> np.ndarray:
        """x₁(t_k): the exact integral of the piecewise-linear speed (trapezoid)."""
        inc = 0.5 * (self.speed[1:] + self.speed[:-1]) * self.dt
        return self.x_start + np.concatenate([[0.0], np.cumsum(inc)])


def wheel_inputs(profile: TrackProfile, path: Path) -> np.ndarray:
    """(N, 8): [ż_w1..ż_w4, z_w1..z_w4] at the samples (module docstring, point 3)."""
    x1, d = path.position, profile.track.delays
    z, dz = profile.at(np.subtract.outer(x1, d))                 # (N, 4)
    return np.hstack([path.speed[:, None] * dz, z])


class Stepper(Protocol):
    """A discrete controller run sample by sample: ``reset()`` to rest, then
    ``step(y, speed_mps, payload)`` -> u (the command held over the sample)."""

    dt: float
    sensors: tuple[str, ...]
    actuators: tuple[str, ...]

    def reset(self) -> None: ...

    def step(self, y: np.ndarray, speed_mps: float, payload: float) -> np.ndarray: ...


class FrozenStepper:
    """A fixed discrete :class:`LinearController`: u = C x_c + D y, x_c ← A x_c + B y."""

    def __init__(self, controller: LinearController) -> None:
        if not controller.is_discrete:
            raise ParameterError("controller", controller.name, "a discrete controller")
        self.c, self.dt = controller, float(controller.dt)
        self.sensors, self.actuators = controller.sensors, controller.actuators
        self.reset()

    def reset(self) -> None:
        self.x = np.zeros(self.c.n_states)

    def step(self, y, speed_mps, payload):
        u = self.c.C @ self.x + self.c.D @ y
        self.x = self.c.A @ self.x + self.c.B @ y
        return u


@dataclass(frozen=True, eq=False)
class VaryingResult:
    """The sampled record: ``outputs[k, i]`` output i at t_k (the vehicle's performance
    outputs, then the commands), the wheel inputs, the path."""

    t: np.ndarray
    outputs: np.ndarray
    output_names: tuple[str, ...]
    wheels: np.ndarray
    path: Path

    def output(self, name: str) -> np.ndarray:
        return self.outputs[:, self.output_names.index(name)]


def simulate_path(path: Path, profile: TrackProfile, vehicle_at: Callable[[float], Vehicle],
                  controller: Stepper, sensor_noise, seed: int) -> VaryingResult:
    """The loop of the module docstring (point 4) along ``path``, from rest.

    ``vehicle_at(payload)``: the vehicle with its actuators at a payload (D₁ = 0);
    ``sensor_noise``: a mapping sensor -> intensity ((unit)² s) or None.
    """
    dt = float(controller.dt)
    if abs(dt - path.dt) > 1e-15 * dt:
        raise ParameterError("path.dt", path.dt, f"the controller's sample time {dt:g} s")
    W = wheel_inputs(profile, path)
    cache: dict[float, tuple] = {}

    def discrete(payload: float):
        if payload not in cache:
            v = vehicle_at(payload)
            if np.any(v.D1) or np.any(v.D):
                raise ModelError("the simulated vehicle must take its commands through the "
                                 "actuators (D1 = 0, D = 0)")
            if v.sensors != controller.sensors or v.actuators != controller.actuators:
                raise ParameterError("controller", (controller.sensors, controller.actuators),
                                     f"the vehicle's {v.sensors}, {v.actuators}")
            Ad, Bd = zoh_discretise(v.A, np.hstack([v.B1, v.B2, v.B3]), dt)
            Cz = np.vstack([v.C2, np.zeros((len(v.actuators), v.A.shape[0]))])
            cache[payload] = (Ad, Bd[:, :8], Bd[:, 8:], v.C1, Cz, v.performance, v.actuators)
        return cache[payload]

    first = discrete(float(path.payload[0]))
    sensors = controller.sensors
    V = np.zeros(len(sensors)) if sensor_noise is None else np.array(
        [float(sensor_noise[s]) for s in sensors])
    rng = np.random.default_rng(seed)
    N = path.speed.size
    theta = rng.standard_normal((N, len(sensors))) * np.sqrt(V / dt)
    names = tuple(first[5]) + tuple(first[6])
    nu = len(first[6])
    out = np.empty((N, len(names)))
    X = np.empty((N, first[0].shape[0]))
    x = np.zeros(first[0].shape[0])
    controller.reset()
    step = controller.step
    # runs of constant payload: one discretisation each, the wheels' share precomputed
    cuts = np.flatnonzero(np.diff(path.payload)) + 1
    for a, b in zip(np.concatenate([[0], cuts]), np.concatenate([cuts, [N]])):
        Ad, Bw, Bu, C1, Cz, _, _ = discrete(float(path.payload[a]))
        drive = W[a:b] @ Bw.T
        noisy = theta[a:b]
        AC = np.vstack([Ad, C1])                 # one product gives Ad x and C1 x
        n, pay, speed = Ad.shape[0], float(path.payload[a]), path.speed.tolist()
        for k in range(a, b):
            X[k] = x
            ax = AC @ x
            u = step(ax[n:] + noisy[k - a], speed[k], pay)
            out[k, -nu:] = u
            x = ax[:n] + Bu @ u + drive[k - a]
        out[a:b, :-nu] = X[a:b] @ Cz[:-nu].T
    return VaryingResult(path.t, out, names, W, path)


def running_rms(y: np.ndarray, window: int) -> np.ndarray:
    """RMS of the last ``window`` samples at each sample from the ``window``-th on
    (cumulative sums in extended precision): (N - window + 1, ...)."""
    y = np.asarray(y, dtype=float)
    if not 1 <= int(window) <= y.shape[0]:
        raise ParameterError("window", window, f"an integer in [1, {y.shape[0]}]")
    c = np.cumsum(np.concatenate([np.zeros((1,) + y.shape[1:]), y ** 2]).astype(
        np.longdouble), axis=0)
    return np.sqrt(np.maximum((c[window:] - c[:-window]) / window, 0.0)).astype(float)
