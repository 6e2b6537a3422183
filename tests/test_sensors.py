"""Sensors other than the generated set: the runtime's C1/D1 against the reference.

``flexrail.runtime.model.systems`` builds C1 and D1 for another choice of sensors from the
rows of C2 and D (no regeneration).  Here they are compared with the hand-coded reference
(``tests/reference.py``) built for that choice, for the vehicle and the complete system.
The choices include accelerometers (a non-zero D1: the actuator force reaches them
directly), a travel sensor alone, and the generated sensors in another order.
"""

from __future__ import annotations

import numpy as np
import pytest

import reference as ref

CHOICES = [("az_center", "pitch_acc"), ("travel_rear",),
           ("az_rear", "travel_front", "az_front"), ("travel_rear", "travel_front", "az_rear",
                                                      "az_front", "az_center")]


def _close(name, got, want, tol=1e-10):
    got, want = np.asarray(got, float), np.asarray(want, float)
    assert got.shape == want.shape, name
    assert np.abs(got - want).max() <= tol * max(np.abs(want).max(), 1e-300), name


@pytest.mark.parametrize("sensors", CHOICES)
def test_other_sensors_match_the_reference(tmp_path, sensors):
    from flexrail.params import load_parameters
    from flexrail.runtime.model import load_model, systems
    toml = tmp_path / "p.toml"
    toml.write_text('base = "e6_shinkansen"\n[lqg]\nsensors = [' +
                    ", ".join(f'"{s}"' for s in sensors) + "]\n", encoding="utf-8")
    params = load_parameters(toml)
    assert params.lqg.sensors == sensors
    got = systems(load_model(), params)
    assert got.sensors == sensors
    veh = ref.vehicle_state_space(ref.E6_PARAMETERS, 1, measurements=sensors)
    comb = ref.complete_system(ref.E6_PARAMETERS, 1, 2, measurements=sensors)
    for key in ("C1", "D1"):
        _close(f"vehicle {key}", got.vehicle[key], veh[key])
        _close(f"complete {key}", got.combined[key], comb[key])
    if any(s.startswith("az") or s == "pitch_acc" for s in sensors):
        assert np.abs(veh["D1"]).max() > 0      # so a zeroed D1 would fail above
