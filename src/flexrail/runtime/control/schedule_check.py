"""Safe while the schedule changes (issue 18, point 3): the 1 ms scheduled family run along a
path in speed and payload on the exact-delay simulation at varying speed
(:mod:`flexrail.runtime.plant.varying`), against the stationary RMS of its frozen loops.

1. **The scheduled controller in time** (:class:`ScheduledStepper`): at every sample the
   family's Φ, Γ_u, C₁, K, M blended at the current (speed, payload) (the bilinear weights
   of :meth:`ControllerFamily.corners`), then the current estimator of the blend and the
   command roll-off, stepped as the C code steps it
   (:mod:`flexrail.runtime.control.schedule_discrete`, point 2-3):
   :math:`\\hat x = x_c + M(y - C_1x_c)`, :math:`v = -K\\hat x`,
   :math:`u = p\\,u_{-1} + (1 - p)v`, :math:`x_c \\leftarrow \\Phi\\hat x + \\Gamma_u v`.
   Its state keeps its meaning while the point moves (speed-invariant coordinates).
   :class:`SwitchedStepper` is what the schedule must not be: the nearest node's
   controller, each switch starting from rest (no bumpless transfer).
2. **The frozen loops** (:meth:`MovingCheck.frozen`): at each point of the path the
   controller the schedule gives there, on the vehicle with its actuators at that payload,
   with the wheel delays exact: the stationary RMS at the sample instants
   (:func:`flexrail.runtime.plant.sampled.sampled_exact_rms`, phase 0, the instants the
   simulation records) and the sampled loop's spectral radius.
3. **The envelope.**  For each output the running RMS over a window of ``window`` s must
   stay below ``factor`` × the largest frozen RMS of the points the window passes (the
   speed grid's points bracketing the window's speeds, at each payload in it; the frozen
   RMS is taken monotone between neighbouring grid points).  The factor is the batch
   statistics' (:func:`envelope_factor`): a stationary run cut into windows of the same
   length gives the coefficient of variation c of a window's mean square; a window's mean
   square is then taken as σ²χ²_ν/ν with ν = 2/c² degrees of freedom, and the factor on the
   RMS is :math:`\\sqrt{\\chi^2_\\nu(1 - \\alpha/n)/\\nu}` with n the independent windows of
   the record checked (Bonferroni), α = 1e-3 by default: a stationary loop exceeds it in a
   record with probability ≤ α.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from flexrail.errors import ModelError, ParameterError
from flexrail.params import Parameters
from flexrail.runtime.control.envelope import operating_point
from flexrail.runtime.control.schedule import ControllerFamily
from flexrail.runtime.model import GeneratedModel, systems
from flexrail.runtime.plant.actuator import actuated_vehicle
from flexrail.runtime.plant.blocks import Vehicle
from flexrail.runtime.plant.sampled import sampled_exact_rms
from flexrail.runtime.plant.varying import (FrozenStepper, Path, TrackProfile, VaryingResult,
                                            profile_step, running_rms, simulate_path,
                                            spatial_track)

__all__ = ["KMH", "ScheduledStepper", "SwitchedStepper", "ramp_path", "MovingCheck",
           "envelope_factor", "Envelope", "check_envelope"]

KMH = 3.6          # km/h per m/s: the schedule's axis is in km/h, the plant's speed in m/s


class ScheduledStepper:
    """The family's 1 ms controller blended at every sample (module docstring, point 1)."""

    def __init__(self, family: ControllerFamily) -> None:
        if family.dt is None:
            raise ParameterError("family", "continuous", "a family designed at a sample time")
        self.family, self.dt = family, float(family.dt)
        self.sensors, self.actuators = family.sensors, family.actuators
        self.p = math.exp(-2.0 * math.pi * family.rolloff_hz * self.dt) \
            if family.rolloff_hz > 0.0 else 0.0
        self._key, self._m = None, None
        self.reset()

    def reset(self) -> None:
        n = self.family.nodes[0].discrete.Phi.shape[0]
        self.xc = np.zeros(n)
        self.u = np.zeros(len(self.actuators))

    def matrices(self, speed_mps: float, payload: float) -> dict[str, np.ndarray]:
        """The family's blend at the point (:meth:`ControllerFamily.discrete_matrices`),
        kept while the point stays."""
        key = (float(speed_mps), float(payload))
        if key != self._key:
            self._m = self.family.discrete_matrices(speed_mps * KMH, payload)
            self._key = key
        return self._m

    def step(self, y, speed_mps, payload):
        m = self.matrices(speed_mps, payload)
        xh = self.xc + m["M"] @ (y - m["C1"] @ self.xc)
        v = -(m["K"] @ xh)
        self.u = self.p * self.u + (1.0 - self.p) * v
        self.xc = m["Phi"] @ xh + m["Gu"] @ v
        return self.u


class SwitchedStepper:
    """The nearest node's 1 ms controller, each switch starting from rest: a schedule
    without bumpless transfer (what the envelope must catch)."""

    def __init__(self, family: ControllerFamily) -> None:
        self.family, self.dt = family, float(family.dt)
        self.sensors, self.actuators = family.sensors, family.actuators
        self._steppers: dict[tuple[float, float], FrozenStepper] = {}
        self.reset()

    def reset(self) -> None:
        self.node = None

    def step(self, y, speed_mps, payload):
        f = self.family
        s = min(f.speeds_kmh, key=lambda a: abs(a - speed_mps * KMH))
        p = min(f.payloads, key=lambda a: abs(a - payload))
        if (s, p) not in self._steppers:
            self._steppers[(s, p)] = FrozenStepper(f.discrete_controller(s, p))
        if self.node != (s, p):
            self._steppers[(s, p)].reset()
            self.node = (s, p)
        return self._steppers[(s, p)].step(y, speed_mps, payload)


def ramp_path(dt: float, speeds_kmh: tuple[float, float], ramp_s: float, settle_s: float,
              hold_s: float, payloads: tuple[float, float] = (0.0, 1.0),
              step_at_s: float | None = None) -> Path:
    """``settle_s`` at the first speed, a linear ramp to the second over ``ramp_s`` (0: a
    step), ``hold_s`` at the second; the payload steps from the first to the second value
    at ``step_at_s`` (None: no step)."""
    n = int(round((settle_s + ramp_s + hold_s) / dt)) + 1
    t = np.arange(n) * dt
    v0, v1 = (float(v) / KMH for v in speeds_kmh)
    frac = np.clip((t - settle_s) / ramp_s, 0.0, 1.0) if ramp_s > 0 else \
        (t >= settle_s).astype(float)
    pay = np.full(n, float(payloads[0]))
    if step_at_s is not None:
        pay[t >= step_at_s] = float(payloads[1])
    return Path(dt, v0 + (v1 - v0) * frac, pay)


@dataclass(eq=False)
class MovingCheck:
    """A family on the vehicle of ``params`` (its actuators, sensors and sensor noise):
    the vehicles per payload, the spatial track, the frozen loops along a path."""

    params: Parameters
    model: GeneratedModel
    family: ControllerFamily
    _frozen: dict = field(default_factory=dict)

    @cached_property
    def track(self):
        return spatial_track(self.model.module, systems(self.model, self.params).values)

    def vehicle_at(self, payload: float) -> Vehicle:
        p = self.params
        veh = [systems(self.model, operating_point(p, s, payload)).exact_vehicle()
               for s in (self.family.speeds_kmh[0], self.family.speeds_kmh[-1])]
        if any(not np.array_equal(getattr(veh[0], k), getattr(veh[1], k))
               for k in ("A", "B1", "B2", "B3", "C1", "C2")):
            raise ModelError("the vehicle's matrices depend on the speed: the varying-speed "
                             "simulation holds one vehicle per payload")
        return actuated_vehicle(veh[0], p.actuator_bandwidth_hz)

    def profile(self, path: Path, seed: int, tol: float = 1e-3) -> TrackProfile:
        x = path.position
        h = profile_step(float(np.max(path.speed)), path.dt, tol)
        return TrackProfile.generate(self.track, float(x[0] - np.max(self.track.delays)),
                                     float(x[-1]), h, seed)

    def simulate(self, path: Path, seed: int, stepper=None) -> VaryingResult:
        """The path through ``stepper`` (default: the scheduled controller)."""
        c = ScheduledStepper(self.family) if stepper is None else stepper
        return simulate_path(path, self.profile(path, seed), self.vehicle_at, c,
                             self.params.lqg.sensor_noise, seed + 1)

    def radius(self, speed_kmh: float, payload: float) -> float:
        """The spectral radius of the frozen sampled loop at the point, composed here: the
        vehicle with its actuators held over a sample (ZOH) and the scheduled controller,
        :math:`[[A_d + B_u D_c C_1, B_u C_c], [B_c C_1, A_c]]`."""
        from flexrail.runtime.plant.simulate import zoh_discretise
        v = self.vehicle_at(payload)
        c = self.family.discrete_controller(speed_kmh, payload)
        Ad, Bu = zoh_discretise(v.A, v.B3, c.dt)
        M = np.block([[Ad + Bu @ c.D @ v.C1, Bu @ c.C], [c.B @ v.C1, c.A]])
        return float(np.max(np.abs(np.linalg.eigvals(M))))

    def frozen(self, speed_kmh: float, payload: float):
        """The frozen loop at the point (module docstring, point 2): (RMS at the sample
        instants by output, spectral radius)."""
        key = (float(speed_kmh), float(payload))
        if key not in self._frozen:
            p = operating_point(self.params, speed_kmh, payload)
            s = systems(self.model, p)
            r = sampled_exact_rms(actuated_vehicle(s.exact_vehicle(), p.actuator_bandwidth_hz),
                                  s.track, self.family.discrete_controller(*key),
                                  p.lqg.sensor_noise, phase=0.0)
            self._frozen[key] = (r.rms, float(r.details["spectral_radius"]))
        return self._frozen[key]


def envelope_factor(stationary: VaryingResult, exact: dict[str, float], window_s: float,
                    n_windows: float, alpha: float = 1e-3, skip_s: float = 0.0):
    """The batch statistics of a stationary record cut into windows of ``window_s``
    (module docstring, point 3): per output (factor, c, mean of the windows' mean squares
    over the exact σ², its standard error), for ``n_windows`` independent windows checked."""
    import scipy.stats
    dt = float(stationary.t[1] - stationary.t[0])
    nw = int(round(window_s / dt))
    y = stationary.outputs[int(round(skip_s / dt)):]
    b = y.shape[0] // nw
    if b < 8:
        raise ParameterError("window_s", window_s, "at most 1/8 of the stationary record")
    ms = np.mean(y[:b * nw].reshape(b, nw, -1) ** 2, axis=1)          # (b, outputs)
    out = {}
    for i, name in enumerate(stationary.output_names):
        mean, sd = float(np.mean(ms[:, i])), float(np.std(ms[:, i], ddof=1))
        c = sd / mean
        nu = 2.0 / c ** 2
        f = math.sqrt(scipy.stats.chi2.ppf(1.0 - alpha / max(n_windows, 1.0), nu) / nu)
        out[name] = {"factor": f, "cv": c, "ratio": mean / exact[name] ** 2,
                     "stderr": sd / math.sqrt(b) / exact[name] ** 2, "batches": b}
    return out


@dataclass(frozen=True)
class Envelope:
    """Per output: the largest running RMS over its bound (≤ 1: within), where (s), and the
    largest frozen RMS along the path."""

    worst: dict[str, float]
    at_s: dict[str, float]
    largest_frozen: dict[str, float]

    @property
    def within(self) -> bool:
        return all(v <= 1.0 for v in self.worst.values())


def check_envelope(check: MovingCheck, result: VaryingResult, speeds_kmh, window_s: float,
                   factors: dict[str, float], skip_s: float = 0.0) -> Envelope:
    """The running RMS of ``result`` against the bound of the module docstring (point 3),
    the frozen loops on the speed grid ``speeds_kmh`` (covering the path) at the path's
    payloads."""
    grid = np.array(sorted(float(s) for s in speeds_kmh))
    path = result.path
    v = path.speed * KMH
    if v.min() < grid[0] - 1e-9 or v.max() > grid[-1] + 1e-9:
        raise ParameterError("speeds_kmh", (grid[0], grid[-1]), "a grid covering the path")
    nw = int(round(window_s / path.dt))
    i0 = int(round(skip_s / path.dt))
    R = running_rms(result.outputs[i0:], nw)
    names = result.output_names
    pays = sorted(set(path.payload[i0:].tolist()))
    table = {(s, p): check.frozen(s, p)[0] for s in grid for p in pays}
    worst = dict.fromkeys(names, 0.0)
    at = dict.fromkeys(names, 0.0)
    # windows with the same bracket of grid points and payloads share a bound
    lo = np.searchsorted(grid, v[i0:] - 1e-9, side="right") - 1
    hi = np.searchsorted(grid, v[i0:] + 1e-9, side="left")
    lo, hi = np.clip(lo, 0, grid.size - 1), np.clip(hi, 0, grid.size - 1)
    from numpy.lib.stride_tricks import sliding_window_view
    wlo = sliding_window_view(lo, nw).min(axis=1)
    whi = sliding_window_view(hi, nw).max(axis=1)
    pay = path.payload[i0:]
    pmin, pmax = (f(sliding_window_view(pay, nw), axis=1) for f in (np.min, np.max))
    keys = np.stack([wlo, whi, pmin, pmax], axis=1)
    uniq, inv = np.unique(keys, axis=0, return_inverse=True)
    bounds = np.empty((uniq.shape[0], len(names)))
    for j, (a, b, p0, p1) in enumerate(uniq):
        pts = [table[(s, p)] for s in grid[int(a):int(b) + 1] for p in pays if p0 <= p <= p1]
        bounds[j] = [max(r[n] for r in pts) * factors[n] for n in names]
    ratio = R / bounds[inv.ravel()]
    k = np.argmax(ratio, axis=0)
    largest = {n: max(r[n] for r in table.values()) for n in names}
    for i, n in enumerate(names):
        worst[n] = float(ratio[k[i], i])
        at[n] = float((i0 + k[i] + nw - 1) * path.dt)
    return Envelope(worst, at, largest)
