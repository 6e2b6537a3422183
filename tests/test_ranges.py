"""The schema's physical ranges, in Python and in the generated C, far outside and at the
edges: 1e+-300, subnormals, -0.0, infinities and NaNs with payloads.  Python's verdict
(:func:`flexrail.params.check_symbol_values`, and the user's path ``--set NAME=VALUE``)
and the C ``flexrail_params_check`` must agree on every value, naming the same field.
"""

from __future__ import annotations

import math
import struct
from fractions import Fraction

import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from cbuild import GCC
from flexrail.errors import ParameterError
from flexrail.params import (SPEED_KMH, TRACK_SCHEMA, VEHICLE_SCHEMA, check_symbol_values,
                             load_parameters)

pytestmark = pytest.mark.skipif(not GCC, reason="the C check needs gcc")

SPECS = {s.name: s for s in VEHICLE_SCHEMA + TRACK_SCHEMA}


def nan_with(payload: int, negative: bool) -> float:
    bits = 0x7FF0000000000000 | (payload & 0x000FFFFFFFFFFFFF) | (negative << 63)
    return struct.unpack("<d", struct.pack("<Q", bits or 0x7FF8000000000000))[0]


def edges(name: str) -> list[float]:
    s = SPECS[name]
    return [s.low, s.high, math.nextafter(s.low, -math.inf), math.nextafter(s.high, math.inf),
            math.nextafter(s.low, math.inf), math.nextafter(s.high, -math.inf)]


FAR = [0.0, -0.0, 5e-324, -5e-324, 2.2250738585072014e-308, 2.225073858507201e-308, 1e-300,
       -1e-300, 1e300, -1e300, 1.7976931348623157e308, math.inf, -math.inf, math.nan]

payload_nans = st.builds(nan_with, st.integers(1, 2 ** 52 - 1), st.booleans())


@st.composite
def values(draw):
    """A few fields far outside, at the edge of, or inside their range; the rest default."""
    names = draw(st.lists(st.sampled_from(sorted(SPECS)), min_size=1, max_size=3,
                          unique=True))
    out = {}
    for name in names:
        out[name] = draw(st.one_of(
            st.sampled_from(FAR + edges(name)), payload_nans,
            st.floats(allow_nan=True, allow_infinity=True, allow_subnormal=True),
            st.floats(SPECS[name].low, SPECS[name].high)))
    return out


@pytest.fixture(scope="module")
def cmodel(tmp_path_factory):
    from test_c_model import _shared_library
    return _shared_library(str(tmp_path_factory.mktemp("ranges")), 1, 2, "render")


def c_verdict(m, changed) -> str | None:
    rc = m.check(changed)
    if rc == 0:
        return None
    name = {code: macro for macro, code in m.codes.items()}[rc]
    return {"FLEXRAIL_E_LB_GEOMETRY": "Lb", "FLEXRAIL_E_LW_GEOMETRY": "Lw"}.get(
        name, name.removeprefix("FLEXRAIL_E_"))


def python_verdict(full) -> str | None:
    try:
        check_symbol_values(full)
    except ParameterError as exc:
        return exc.name.upper()
    return None


def admitted(name: str, v: float) -> bool:
    """The range rule written another way: exact rational comparison of finite values."""
    s = SPECS[name]
    return math.isfinite(v) and Fraction(s.low) <= Fraction(v) <= Fraction(s.high)


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(values())
def test_python_schema_and_c_check_agree_far_outside_the_ranges(cmodel, changed):
    full = dict(cmodel.default_values(), **changed)
    c = c_verdict(cmodel, changed)
    py = python_verdict(full)
    assert (c or "").upper() == (py or ""), (changed, c, py)
    for name, v in changed.items():          # a value outside its range is always refused
        if not admitted(name, v):
            assert c is not None and py is not None, (name, v)


@settings(max_examples=150, deadline=None)
@given(st.sampled_from([s.name for s in VEHICLE_SCHEMA]),
       st.one_of(st.sampled_from(FAR), st.floats(allow_nan=False, allow_subnormal=True)))
def test_set_on_the_command_line_refuses_what_the_c_check_refuses(name, v):
    """The user's path: ``--set NAME=repr(v)`` through the parameter parser."""
    try:
        load_parameters(overrides=[f"{name}={v!r}"])
        accepted = True
    except ParameterError as exc:
        accepted = False
        assert exc.name in (name, "Lb", "Lw")
    geometry_ok = True
    if admitted(name, v) and name in ("L", "Lb", "Lw"):
        d = dict(load_parameters().vehicle, **{name: v})
        geometry_ok = d["Lb"] < d["L"] / 2 and d["Lw"] < d["Lb"]
    assert accepted == (admitted(name, v) and geometry_ok), (name, v)


def test_speed_is_checked_in_km_h_and_the_c_check_in_m_s_at_the_same_bounds(cmodel):
    for kmh, ok in ((SPEED_KMH.low, True), (SPEED_KMH.high, True),
                    (math.nextafter(SPEED_KMH.high, math.inf), False), (0.0, False)):
        try:
            p = load_parameters(overrides=[f"speed_kmh={kmh!r}"])
            assert ok
            assert cmodel.check({"V": p.V}) == 0
        except ParameterError:
            assert not ok


def test_a_non_finite_matrix_names_the_parameter_that_causes_it():
    """The runtime checks evaluated matrices: a module that overflows for a large Ks (as a
    formula could near a range's edge) is reported as Ks, not as a bare numeric failure."""
    import types

    import numpy as np

    from flexrail.errors import ModelError
    from flexrail.runtime.model import GeneratedModel, load_model, systems

    real = load_model()

    def overflowing(fn):
        def f(values):
            out = fn(values)
            if values["Ks"] > 1e9:
                out["A"] = np.full_like(out["A"], np.inf)
            return out
        return f

    module = types.SimpleNamespace(state_space=overflowing(real.module.state_space),
                                   complete_system=overflowing(real.module.complete_system))
    model = GeneratedModel(real.source, real.document, module)
    with pytest.raises(ParameterError) as err:
        systems(model, load_parameters(overrides=["Ks=2e9", "Mb=30000"]))
    assert err.value.name == "Ks" and "matrix A is not finite" in str(err.value)
    assert "Mb" not in str(err.value)
    broken = types.SimpleNamespace(
        state_space=lambda v: dict(real.module.state_space(v), C2=np.full((6, 14), np.nan)),
        complete_system=real.module.complete_system)
    with pytest.raises(ModelError, match="vehicle matrix C2 .* is not finite"):
        systems(GeneratedModel(real.source, real.document, broken), load_parameters())
    real_at_edge = systems(real, load_parameters(overrides=["Ks=1e10", "Mb=100"]))
    assert all(np.isfinite(m).all() for m in real_at_edge.combined.values())
