"""Assemble the derived model into a :class:`flexrail.ir.ModelIR` for the emitters."""

from __future__ import annotations

import sympy as sp

from flexrail import __version__
import math

from flexrail.derive import beam, codegen, track
from flexrail.derive.actuator import BANDWIDTH, actuator_equation, actuator_model
from flexrail.derive.equations import derivation_equations
from flexrail.derive.vehicle import ACTUATORS, WHEELS, VehicleModel
from flexrail.ir import ModeInfo, ModelIR, ParameterInfo, SystemIR
from flexrail.params import MAX_PADE_ORDER, PERFORMANCE_OUTPUTS, TRACK_SCHEMA, VEHICLE_SCHEMA, Parameters

LANGUAGES = ("python", "c")


def _system(parameters, definitions, matrices, states, inputs, outputs, values) -> SystemIR:
    program = codegen.matrix_program(parameters, definitions, matrices)
    code = {lang: codegen.print_program(program, lang) for lang in LANGUAGES}
    return SystemIR(tuple(states), inputs, outputs,
                    codegen.evaluate(program, len(definitions), values), code, tuple(parameters))


def build_model(params: Parameters) -> ModelIR:
    """Derive the vehicle (16) and the complete system (19) for ``params``'s structure.

    The matrices are parametric; ``params`` supplies the structure (modes, Padé order,
    sensors) and the preset values at which ``model.json`` is evaluated.
    """
    vm = VehicleModel(params.modes)
    sensors = params.lqg.sensors
    mats = vm.matrices(sensors)
    values = params.symbol_values()
    vnames = tuple(s.name for s in VEHICLE_SCHEMA)
    tnames = tuple(s.name for s in TRACK_SCHEMA)
    defs = vm.shape_definitions
    vehicle = _system(vnames, defs, mats, vm.state_names,
                      {"B1": tuple(f"{w}_dot" for w in WHEELS), "B2": WHEELS, "B3": ACTUATORS},
                      {"C1": tuple(sensors), "C2": PERFORMANCE_OUTPUTS}, values)

    tm = track.track_model(params.pade_order)
    combined_mats = track.complete_system(mats, tm)
    combined = _system(vnames + tnames, defs, combined_mats, vm.state_names + tm.states,
                       {"B1": ("gamma",), "B2": ACTUATORS},
                       {"C1": tuple(sensors), "C2": PERFORMANCE_OUTPUTS}, values)

    # the track blocks on their own: the runtime composes exact delays and Padé delays of
    # any order from them (DESIGN.md, "The physics exists once")
    filt = track.shaping_filter()
    track_mats = {"Af": filt.A, "Bf": filt.B, "Cf": filt.C,
                  "zeta": sp.Matrix([list(track.wheel_delays())])}
    track_sys = _system(tnames + ("Lw", "Lb"), (), track_mats, ("zw1", "zw1_dot"),
                        {"Bf": ("gamma",)}, {"Cf": ("zw1", "zw1_dot"),
                                             "zeta": ("zeta1", "zeta2", "zeta3", "zeta4")},
                        values)
    pade = tuple(tuple(tuple(float(c) for c in part) for part in track.pade_coefficients(n))
                 for n in range(1, MAX_PADE_ORDER + 1))

    subs = {sp.Symbol(k, positive=True): v for k, v in values.items()}
    W = float(tm.W.xreplace(subs))
    W_code = {"python": codegen.print_program(
        codegen.matrix_program(tnames, (), {"W": sp.Matrix([[tm.W]])}), "python"),
        "c": codegen.print_program(
        codegen.matrix_program(tnames, (), {"W": sp.Matrix([[tm.W]])}), "c")}
    W_code = {lang: prog["matrices"][0]["entries"][0]["code"] for lang, prog in W_code.items()}

    modes = []
    for mode in vm.modes:
        proj = beam.modal_projection(mode)
        modes.append(ModeInfo(f"q{mode.index}", str(mode.lam), str(mode.sigma),
                              float(proj.omega.xreplace(subs)), float(proj.zeta.xreplace(subs))))

    pinfo = tuple(
        ParameterInfo(s.name, s.unit, s.description, float(values[s.name]), float(s.low),
                      float(s.high), group)
        for group, schema in (("vehicle", VEHICLE_SCHEMA), ("track", TRACK_SCHEMA))
        for s in schema)
    spectrum = {"name": params.spectrum.name, "source": params.spectrum.source,
                "speed_kmh": params.speed_kmh}
    # the actuators (DESIGN.md: part of the vehicle model), evaluated at the preset's
    # bandwidth; the ideal actuator (inf) has no states and no numbers
    am = actuator_model(len(ACTUATORS))
    bandwidth = float(params.actuator_bandwidth_hz)
    act_values = {} if math.isinf(bandwidth) else {BANDWIDTH: bandwidth}
    act_mats = {"Aa": am.Aa, "Ba": am.Ba, "Ca": am.Ca}
    program = codegen.matrix_program((BANDWIDTH,), (), act_mats)
    act_sys = SystemIR(tuple(f"force_{u}" for u in ACTUATORS), {"Ba": ACTUATORS},
                       {"Ca": tuple(f"force_{u}" for u in ACTUATORS)},
                       codegen.evaluate(program, 0, act_values) if act_values else {},
                       {lang: codegen.print_program(program, lang) for lang in LANGUAGES},
                       (BANDWIDTH,))
    equations = derivation_equations(vm, tm, mats, values) + (actuator_equation(am),)
    return ModelIR(__version__, params.name, params.modes, params.pade_order, spectrum, pinfo,
                   tuple(modes), vehicle, combined, W, W_code, equations, track_sys, pade,
                   act_sys, bandwidth)


__all__ = ["build_model"]
