"""Whether a sample time is safe to ship: the discrete design judged on the exact plant.

``flexrail export-controller --dt`` refuses a sample time at which (DESIGN.md, the
targets of the default controller):

* the discrete controller is not stable on its own,
* its sampled-data loop is not stable, on the design model or on the exact-delay plant,
* or it misses the stated accuracy of sampling: each target reduction (``az_center``,
  ``pitch_acc``) on the exact plant within :data:`ACCURACY_POINTS` percentage point of
  the continuous design's.

Numerical warnings of numpy and scipy met on the way (a sample time at which the
Riccati solvers lose their digits) are the error they foretell, not text on a terminal.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field
from typing import Any

from flexrail.errors import DesignError

__all__ = ["ACCURACY_POINTS", "JUDGED", "SampleTimeJudgement", "judge_sample_time",
           "without_warnings"]

ACCURACY_POINTS = 1.0                    # percentage points of RMS reduction
JUDGED = ("az_center", "pitch_acc")      # the reductions the targets are stated for


@dataclass(frozen=True)
class SampleTimeJudgement:
    dt: float
    spectral_radius: float               # the sampled loop on the design model
    rows: list[tuple[str, Any, Any]]     # (label, controller, exact RMS result or None)
    improvements: dict[str, dict[str, float]]
    problems: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.problems

    def sentence(self) -> str:
        return "; ".join(self.problems)


def without_warnings(f, *args):
    """``f(*args)`` with numpy/scipy RuntimeWarnings raised as the DesignError they
    foretell (overflow, invalid values: the sample time has run the solvers out of range)."""
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        try:
            return f(*args)
        except RuntimeWarning as exc:
            raise DesignError(f"numerical breakdown ({exc})") from None


def judge_sample_time(design, dlqg, veh, trk, passive,
                      bandwidth_hz: float = math.inf) -> SampleTimeJudgement:
    """The design at ``design.discrete.dt`` judged as the module docstring says, on the
    exact plant behind the actuators of ``bandwidth_hz`` (the judge, DESIGN.md)."""
    from flexrail.runtime.control.discrete import sampled_data_loop
    from flexrail.runtime.plant.actuator import judged_rms
    from flexrail.runtime.plant.exact import improvement
    dt = design.discrete.dt
    problems = []
    rho = without_warnings(lambda: sampled_data_loop(design.plant, dlqg).spectral_radius)
    if not design.discrete.is_stable:
        problems.append(f"the discrete controller at {dt:g} s is not stable on its own")
    if not rho < 1.0:
        problems.append(f"its sampled loop on the design model is unstable (spectral "
                        f"radius {rho:.6f})")
    rows, imps = [], {}
    for label, ctrl in (("continuous", design.continuous), (f"discrete {dt:g} s",
                                                           design.discrete)):
        try:
            res = without_warnings(judged_rms, veh, trk, ctrl, design.sensor_noise,
                                   bandwidth_hz)
        except (ImportError, NotImplementedError):
            rows.append((label, ctrl, None))
            continue
        except DesignError as exc:
            if ctrl is design.continuous:
                raise
            problems.append(f"its sampled loop on the exact-delay plant is unstable ({exc})")
            rows.append((label, ctrl, None))
            continue
        rows.append((label, ctrl, res))
        imps[label] = improvement(passive.rms, res.rms)
    if len(imps) == 2:
        cont, disc = imps["continuous"], imps[f"discrete {dt:g} s"]
        short = {k: cont[k] - disc[k] for k in JUDGED}
        missed = {k: v for k, v in short.items() if not v <= ACCURACY_POINTS}
        if missed:
            problems.append("on the exact plant it misses the stated accuracy of sampling ("
                            + ", ".join(f"{k} {disc[k]:.1f} % against the continuous "
                                        f"design's {cont[k]:.1f} %" for k in missed)
                            + f"; at most {ACCURACY_POINTS:g} point below)")
    if any(not math.isfinite(v) for d in imps.values() for v in d.values()):
        problems.append("the exact-plant figures are not finite")
    return SampleTimeJudgement(dt, rho, rows, imps, problems)
