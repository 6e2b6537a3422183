"""Target ``generated/flexrail_model.py`` (and the package ``__init__.py``): numpy code."""

from __future__ import annotations

from typing import Mapping

from flexrail.emit.templating import header, render_template


def render(ctx: Mapping) -> dict[str, str]:
    functions = [
        {"name": "state_space", "code": ctx["vehicle"]["code"]["python"], "noise": False,
         "doc": "Matrices A, B1, B2, B3, C1, D1, C2, D of eq. (16) at ``params`` (SI)."},
        {"name": "complete_system", "code": ctx["combined"]["code"]["python"], "noise": True,
         "doc": "Matrices A, B1 (gamma), B2 (u), C1, D1, C2, D of eq. (19) and the "
                "white-noise intensity W, at ``params`` (vehicle and track, SI)."},
    ]
    if ctx.get("track"):
        functions.append(
            {"name": "track_blocks", "code": ctx["track"]["code"]["python"], "noise": True,
             "doc": "The track blocks of (17)-(18) at ``params``: the shaping filter "
                    "(Af, Bf from gamma, Cf giving z_w1 and its rate), the wheel delays "
                    "zeta (1 x 4, s) and the white-noise intensity W."})
    if ctx.get("actuator"):
        functions.append(
            {"name": "actuator_blocks", "code": ctx["actuator"]["code"]["python"],
             "noise": False,
             "doc": "The actuators at ``params['actuator_bandwidth_hz']`` (a finite "
                    "bandwidth, Hz): force f' = Aa f + Ba u_c from the commands u_c, "
                    "u = Ca f (flexrail.derive.actuator; the ideal actuator, inf, has no "
                    "block)."})
    text = render_template("flexrail_model.py.j2", header=header(ctx), functions=functions,
                           **{**ctx, "noise_intensity_code": ctx["noise_intensity_code"]["python"]})
    init = render_template("__init__.py.j2", header=header(ctx), **ctx)
    return {"flexrail_model.py": text, "__init__.py": init}
