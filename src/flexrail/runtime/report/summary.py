"""Text summary of a model: states, bending modes, passive eigenvalues (Hz, damping)."""

from __future__ import annotations

from typing import Sequence

import numpy as np


def modal_frequencies(A: np.ndarray) -> list[tuple[float, float, complex]]:
    """(natural frequency Hz, damping ratio, eigenvalue) of each oscillatory or real pole."""
    ev = np.linalg.eigvals(np.asarray(A, dtype=float))
    ev = ev[np.imag(ev) >= 0]
    rows = []
    for lam in sorted(ev, key=abs):
        wn = abs(lam)
        rows.append((wn / (2 * np.pi), -lam.real / wn if wn > 0 else 1.0, complex(lam)))
    return rows


def model_summary(states: Sequence[str], modes, A) -> str:
    lines = [f"states ({len(states)}): {' '.join(states)}", "bending modes (uncoupled beam):"]
    for m in modes:
        lines.append(f"  {m.name}: lambda = {float(m.lam):.12f}, "
                     f"f = {m.omega / (2 * np.pi):.4f} Hz, zeta = {100 * m.zeta:.3f} %")
    lines.append("passive vehicle eigenvalues:")
    for f, z, lam in modal_frequencies(np.asarray(A)):
        lines.append(f"  {f:8.4f} Hz  zeta = {100 * z:7.3f} %   "
                     f"({lam.real:+.4f} {lam.imag:+.4f}j) 1/s")
    return "\n".join(lines)
