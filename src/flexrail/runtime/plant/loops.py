"""The one place a continuous closed loop is assembled.

A plant :math:`\\dot x = A x + B_e e + B_u u`, :math:`y = C_1 x + D_1 u + \\theta`,
:math:`z = C_2 x + D u` (``e`` the exogenous inputs: the wheel profiles and rates of the
vehicle (16), or the white noise γ of a complete system (19)) and a strictly proper
controller :math:`\\dot x_c = A_c x_c + B_c y`, :math:`u = C_c x_c`:

.. math::

    \\frac{d}{dt}\\begin{bmatrix} x \\\\ x_c \\end{bmatrix} =
    \\begin{bmatrix} A & B_u C_c \\\\ B_c C_1 & A_c + B_c D_1 C_c \\end{bmatrix}
    \\begin{bmatrix} x \\\\ x_c \\end{bmatrix}
    + \\begin{bmatrix} B_e \\\\ 0 \\end{bmatrix} e
    + \\begin{bmatrix} 0 \\\\ B_c \\end{bmatrix} \\theta, \\qquad
    \\begin{bmatrix} z \\\\ u \\end{bmatrix} =
    \\begin{bmatrix} C_2 & D C_c \\\\ 0 & C_c \\end{bmatrix}
    \\begin{bmatrix} x \\\\ x_c \\end{bmatrix}.

A controller that feeds y through (D_c != 0) would put white sensor noise straight into
the forces (infinite variance): refused.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flexrail.errors import DesignError

__all__ = ["Feedback", "feedback"]


@dataclass(frozen=True, eq=False)
class Feedback:
    """The closed loop's matrices: ``A``, ``B_ext`` (exogenous inputs), ``B_noise``
    (sensor noise), ``C`` (rows [z; u])."""

    A: np.ndarray
    B_ext: np.ndarray
    B_noise: np.ndarray
    C: np.ndarray


def feedback(A, B_ext, Bu, C1, D1, C2, D, controller) -> Feedback:
    """Close ``controller`` (a :class:`flexrail.runtime.plant.exact.LinearController`, continuous,
    or None for the passive plant) around the plant (module docstring)."""
    A, B_ext, Bu, C1, D1, C2, D = (np.asarray(M, dtype=float)
                                   for M in (A, B_ext, Bu, C1, D1, C2, D))
    n, m, r = A.shape[0], Bu.shape[1], C1.shape[0]
    if controller is None:
        return Feedback(A, B_ext, np.zeros((n, r)), np.vstack([C2, np.zeros((m, n))]))
    c = controller
    if np.any(c.D):
        raise DesignError(f"controller {c.name} feeds the sensor noise through to the forces "
                          f"(D != 0): their RMS would be infinite")
    nc = c.n_states
    Acl = np.block([[A, Bu @ c.C], [c.B @ C1, c.A + c.B @ D1 @ c.C]])
    B = np.vstack([B_ext, np.zeros((nc, B_ext.shape[1]))])
    Bn = np.vstack([np.zeros((n, r)), c.B])
    C = np.block([[C2, D @ c.C], [np.zeros((m, n)), c.C]])
    return Feedback(Acl, B, Bn, C)
