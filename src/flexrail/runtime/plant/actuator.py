"""The first-order actuator between a force command and the force, composed on a block.

Each actuator force follows its command through

.. math::

    \\dot f_i = \\omega_a (u_{c,i} - f_i), \\qquad \\omega_a = 2\\pi f_a,

i.e. :math:`F(s) = \\omega_a/(s + \\omega_a)` (DESIGN.md, "Physical conventions";
``inf`` is the paper's ideal actuator, F = 1).  Two compositions, each exact:

* :func:`with_actuator_lag` — the lag after a controller (the controller's output is
  then the force): what the exact-delay judge needs, since it evaluates a vehicle driven
  by forces and a controller that produces them;
* :func:`actuated_vehicle` — the lag before the vehicle (its inputs are the commands,
  the forces two more states and two more performance outputs ``force_<u>``): the plant
  the loop is broken on at the command, and the plant a discrete controller is sampled on.
"""

from __future__ import annotations

import math

import numpy as np

from flexrail.runtime.plant.blocks import LinearController, Vehicle

__all__ = ["is_ideal", "actuator_rate", "with_actuator_lag", "actuated_vehicle", "judged_rms"]


def is_ideal(bandwidth_hz: float | None) -> bool:
    """Whether ``bandwidth_hz`` (None or inf) is the ideal actuator."""
    return bandwidth_hz is None or bandwidth_hz == math.inf


def actuator_rate(bandwidth_hz: float) -> float:
    """:math:`\\omega_a = 2\\pi f_a` (rad/s) of a finite bandwidth in Hz."""
    return 2.0 * math.pi * float(bandwidth_hz)


def with_actuator_lag(ctrl: LinearController, bandwidth_hz: float | None) -> LinearController:
    """``ctrl`` followed by a first-order lag :math:`\\omega_a/(s + \\omega_a)` on each force
    (:math:`\\omega_a = 2\\pi f_a`): states [xc; xl], :math:`\\dot x_l = \\omega_a(C x_c +
    D y - x_l)`, u = x_l.  None or inf: the ideal actuator, ``ctrl`` itself."""
    if is_ideal(bandwidth_hz):
        return ctrl
    wa = actuator_rate(bandwidth_hz)
    nc, m = ctrl.n_states, len(ctrl.actuators)
    A = np.block([[ctrl.A, np.zeros((nc, m))], [wa * ctrl.C, -wa * np.eye(m)]])
    B = np.vstack([ctrl.B, wa * ctrl.D])
    C = np.hstack([np.zeros((m, nc)), np.eye(m)])
    return LinearController(A, B, C, np.zeros_like(ctrl.D), ctrl.sensors, ctrl.actuators,
                            None, f"{ctrl.name} + {bandwidth_hz:g} Hz actuators",
                            ctrl.states + tuple(f"lag_{u}" for u in ctrl.actuators))


def actuated_vehicle(v: Vehicle, bandwidth_hz: float | None) -> Vehicle:
    """The vehicle (16) driven through the actuators: inputs the commands, states [x; f],
    the forces f as the performance outputs ``force_<u>`` after the vehicle's own.

    .. math::

        \\frac{d}{dt}\\begin{bmatrix} x \\\\ f\\end{bmatrix} =
        \\begin{bmatrix} A & B_3 \\\\ 0 & -\\omega_a I\\end{bmatrix}
        \\begin{bmatrix} x \\\\ f\\end{bmatrix} +
        \\begin{bmatrix} 0 \\\\ \\omega_a I\\end{bmatrix} u_c, \\quad
        y = [C_1\\ D_1]\\,[x; f], \\quad z = [C_2\\ D]\\,[x; f].

    The feed-through of the force (D1, D) becomes a state column, so the commands reach
    no output directly.  None or inf: the vehicle with ``force_<u>`` = u (no states).
    """
    m, n = v.B3.shape[1], v.A.shape[0]
    forces = tuple(f"force_{u}" for u in v.actuators)
    if is_ideal(bandwidth_hz):
        C2 = np.vstack([v.C2, np.zeros((m, n))])
        D = np.vstack([v.D, np.eye(m)])
        return Vehicle(v.A, v.B1, v.B2, v.B3, v.C1, v.D1, C2, D, v.states, v.sensors,
                       v.performance + forces, v.actuators)
    wa = actuator_rate(bandwidth_hz)
    A = np.block([[v.A, v.B3], [np.zeros((m, n)), -wa * np.eye(m)]])
    zero = np.zeros((m, v.B1.shape[1]))
    B3 = np.vstack([np.zeros((n, m)), wa * np.eye(m)])
    C1 = np.hstack([v.C1, v.D1])
    C2 = np.vstack([np.hstack([v.C2, v.D]), np.hstack([np.zeros((m, n)), np.eye(m)])])
    return Vehicle(A, np.vstack([v.B1, zero]), np.vstack([v.B2, zero]), B3, C1,
                   np.zeros_like(v.D1), C2, np.zeros((C2.shape[0], m)), v.states + forces,
                   v.sensors, v.performance + forces, v.actuators)


def judged_rms(vehicle: Vehicle, track, controller: LinearController | None, sensor_noise,
               bandwidth_hz: float | None):
    """The exact-delay RMS of ``controller`` on ``vehicle`` with the actuators of
    ``bandwidth_hz`` between its commands and the forces (DESIGN.md: the judge includes
    them); ``u1``, ``u2`` are then the forces, which Table IV limits.

    A continuous controller takes the lag on its side (:func:`with_actuator_lag`); a
    sampled one drives the actuated vehicle (:func:`actuated_vehicle`), whose force
    outputs replace the commands.
    """
    from flexrail.runtime.plant.exact import exact_rms
    if controller is None or is_ideal(bandwidth_hz):
        return exact_rms(vehicle, track, controller, sensor_noise)
    if not controller.is_discrete:
        return exact_rms(vehicle, track, with_actuator_lag(controller, bandwidth_hz),
                         sensor_noise)
    from dataclasses import replace
    res = exact_rms(actuated_vehicle(vehicle, bandwidth_hz), track, controller, sensor_noise)
    rms, err = dict(res.rms), dict(res.error)
    for u in vehicle.actuators:
        rms[u], err[u] = rms.pop(f"force_{u}"), err.pop(f"force_{u}")
    return replace(res, rms=rms, error=err)
