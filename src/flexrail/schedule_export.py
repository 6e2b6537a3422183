"""The pipeline of ``flexrail export-controller --schedule``: the controller family
scheduled on speed and payload (:mod:`flexrail.runtime.control.schedule`), designed on the
grid, its frozen loops checked, written as ``flexrail-controller/2`` JSON
(:mod:`flexrail.runtime.control.schedule_file`) and as C99
(:mod:`flexrail.emit.c_schedule`), every file through :mod:`flexrail.emit.writer`.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Callable


from flexrail.errors import DesignError, OptionError
from flexrail.params import FULL_PAYLOAD_KG, Parameters, parse_axis

__all__ = ["pool_map", "frozen_loop_check", "export_schedule"]


def pool_map(jobs: int):
    """``map`` over the sweep's process pool (results in order), or the builtin map."""
    if jobs <= 1:
        return map
    from flexrail.runtime.sweep.engines import pool_engine

    def mapper(fn, items):
        engine = pool_engine(jobs)
        try:
            futures = [engine.submit(fn, (item,)) for item in items]
            out = [engine.result(f) for f in futures]
        except BaseException:
            engine.close(True)
            raise
        engine.close(False)
        return out
    return mapper


def frozen_loop_check(fam, params: Parameters, model) -> tuple[int, list[tuple]]:
    """The frozen sampled-data loop (the family's dt, its actuators) on the exact vehicle
    at every node and every cell's centre and edge midpoints: (points checked, the unstable
    (speed, payload) points)."""
    from flexrail.runtime.control.envelope import operating_point
    from flexrail.runtime.control.margins import input_loop
    from flexrail.runtime.model import systems

    def mids(axis):
        out = list(axis) + [(a + b) / 2 for a, b in zip(axis, axis[1:])]
        return sorted(out)
    points = [(s, p) for s in mids(fam.speeds_kmh) for p in mids(fam.payloads)]
    bad = []
    for s, p in points:
        v = systems(model, operating_point(params, s, p)).exact_vehicle()
        c = fam.discrete_controller(s, p) if fam.dt else fam.controller(s, p)
        if not input_loop(v, c, fam.actuator_bandwidth_hz).is_stable():
            bad.append((s, p))
    return len(points), bad


def export_schedule(args, params: Parameters, dt: float, prefix: str,
                    progress: Callable[[str], None], version: str) -> int:
    """``export-controller --schedule``: design, check, write; prints what it wrote."""
    from flexrail.emit import check_output_folder, write, write_file
    from flexrail.runtime.control.schedule import (DEFAULT_PAYLOADS, DEFAULT_SPEEDS_KMH,
                                                   SPEED_RANGE_KMH, design_family)
    from flexrail.runtime.control.schedule_file import family_document
    from flexrail.runtime.model import load_model
    speeds = (DEFAULT_SPEEDS_KMH if args.schedule_speeds is None else
              parse_axis(args.schedule_speeds, "--schedule-speeds", 1.0, 600.0, "km/h"))
    payloads = (DEFAULT_PAYLOADS if args.schedule_payloads is None else
                parse_axis(args.schedule_payloads, "--schedule-payloads", 0.0, 1.0))
    if args.schedule_evaluations < 0:
        raise OptionError("--schedule-evaluations", args.schedule_evaluations,
                          "must be an integer >= 0")
    if args.jobs < 1:
        raise OptionError("--jobs", args.jobs, "must be an integer >= 1")
    write_c = not args.json or args.out_given
    if write_c:
        check_output_folder(args.out)
    model = load_model(args.model)
    progress(f"designing {len(speeds) * len(payloads)} nodes ({len(speeds)} speeds x "
             f"{len(payloads)} payloads, {args.schedule_evaluations} designs tuned per node, "
             f"{args.jobs} worker(s))")
    fam = design_family(params, args.model, speeds, payloads, args.schedule_evaluations,
                        mapper=pool_map(args.jobs), dt=dt)
    checked, bad = frozen_loop_check(fam, params, model)
    verdict = (f"frozen {dt:g} s loops on the exact vehicle with the "
               f"{fam.actuator_bandwidth_hz:g} Hz actuators: {checked - len(bad)}/{checked} "
               f"stable (nodes, cell centres and edge midpoints)")
    if bad and not args.force:
        raise DesignError(f"the scheduled family is refused: {verdict}; first unstable at "
                          f"{bad[0][0]:g} km/h, payload {bad[0][1]:g} (pass --force to write "
                          f"it anyway)")
    design = {"parameters": args.params or f"preset {args.preset or 'e6_shinkansen'}",
              "overrides": list(args.set), "spectrum": params.spectrum.name,
              "modes": params.modes, "model_content_hash": model.content_hash,
              "speed_range_kmh": list(SPEED_RANGE_KMH), "frozen_loops": verdict,
              "payload_kg_full": FULL_PAYLOAD_KG,
              **({"warning": f"written with --force: {verdict}"} if bad else {})}
    doc = family_document(fam, design)
    dhash = doc["design"]["design_hash"]
    if args.json:
        write_file(args.json, json.dumps(doc, indent=1) + "\n")
        print(f"wrote {args.json} ({doc['format']}, {len(fam.nodes)} nodes, design hash "
              f"{dhash})")
    if write_c:
        from flexrail.emit import c_schedule
        from flexrail.runtime.control.export import schedule_context
        files = c_schedule.render(schedule_context(fam, model.content_hash, version, dhash),
                                  prefix)
        out = Path(args.out)
        write({rel.split("/", 1)[1]: text for rel, text in files.items()}, out)
        print(f"wrote {prefix}_lqg_schedule.h, {prefix}_lqg_schedule.c to {out}/: "
              f"{len(fam.nodes)} nodes, {len(fam.states)} states, sampled every {dt:g} s, "
              f"design hash {dhash}")
    print(f"{fam.rule} (continuous), {fam.discrete_rule} (at {dt:g} s); {verdict}")
    return 0
