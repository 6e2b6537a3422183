"""Command line: ``flexrail generate``, ``flexrail run``, ``flexrail track-report``,
``flexrail export-controller``, ...

Thin: parse, call, print.  A user mistake prints one line and exits with status 2.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import Sequence

from flexrail import __version__
from flexrail.errors import FlexrailError


def _add_params(p: argparse.ArgumentParser) -> None:
    source = p.add_mutually_exclusive_group()
    source.add_argument("--params", metavar="FILE", help="TOML parameter file (over the E6 "
                        "preset)")
    source.add_argument("--preset", metavar="NAME", help="a shipped parameter file instead: "
                        "e6_shinkansen (the default) or paper_table3 (the paper's Table III "
                        "under flexrail's reading of its track input)")
    p.add_argument("--set", metavar="NAME=VALUE", action="append", default=[],
                   help="override one parameter (repeatable), e.g. --set Ks=400000")


def _add_c_prefix(p: argparse.ArgumentParser) -> None:
    p.add_argument("--c-prefix", default="flexrail", metavar="NAME",
                   help="start of every exported C name, macro, type and C file name "
                        "(NAME_model.h, NAME_state_space, NAME_NX; default: flexrail)")


class _Parser(argparse.ArgumentParser):
    """argparse with a one-line error (the usage is one ``--help`` away), status 2."""

    def error(self, message: str):
        _error(f"error: {message} (see `{self.prog} --help`)")
        raise SystemExit(2)


def _parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="flexrail", description="Flexible-bodied railway vehicle model generator "
        "with LQG active secondary suspension (Khadanga & Lee).")
    parser.add_argument("--version", action="version", version=f"flexrail {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)

    gen = sub.add_parser("generate", help="derive the model and write generated/")
    _add_params(gen)
    gen.add_argument("--modes", type=int, metavar="N", help="number of bending modes (default 1)")
    gen.add_argument("--out", default="generated", metavar="DIR",
                     help="output folder (default: ./generated)")
    gen.add_argument("--check", action="store_true",
                     help="render into memory and fail with a diff if DIR differs")
    _add_c_prefix(gen)

    run = sub.add_parser("run", help="LQG design and the passive-versus-active comparison")
    _add_params(run)
    run.add_argument("--model", metavar="DIR", help="model folder from `flexrail generate` "
                     "(default: the built-in model)")
    run.add_argument("--out", default="results", metavar="DIR",
                     help="folder for the figures (default: ./results)")
    run.add_argument("--json", metavar="FILE", help="write the flexrail-results/1 file")
    run.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    run.add_argument("--front", type=int, default=4, metavar="N",
                     help="points of the trade-off front of Fig. 7 (default 4; 0 skips it)")
    run.add_argument("--speeds", metavar="KMH,...", default="",
                     help="also report the default controller at these speeds (km/h) beside "
                          "a design retuned at each, e.g. 200,250,300,360")

    tune = sub.add_parser("tune", help="search the LQG weights for the default targets")
    _add_params(tune)
    tune.add_argument("--model", metavar="DIR", help="model folder (default: built-in)")
    tune.add_argument("--maxiter", type=int, default=300, metavar="N",
                      help="Nelder-Mead evaluations after the grid (default 300)")
    tune.add_argument("--front", type=int, default=0, metavar="N",
                      help="instead: N points of the az_center/pitch_acc trade-off front on "
                           "the exact plant (Fig. 7)")

    rep = sub.add_parser("track-report", help="wheel delays and the cost of the Padé delays")
    _add_params(rep)
    rep.add_argument("--model", metavar="DIR", help="model folder from `flexrail generate` "
                     "(default: the built-in model)")

    exp = sub.add_parser("export-controller",
                         help="the discrete LQG controller as C99 (NAME_lqg.h, .c)")
    _add_params(exp)
    exp.add_argument("--dt", default="0.001", metavar="SECONDS",
                     help="sample time of the controller (default 0.001 s)")
    exp.add_argument("--model", metavar="DIR", help="model folder from `flexrail generate` "
                     "(default: the built-in model)")
    exp.add_argument("--out", default=None, metavar="DIR",
                     help="output folder of the C files (default: ./controller; with "
                          "--json only the JSON file is written unless --out is given)")
    exp.add_argument("--json", metavar="FILE",
                     help="write the controller as flexrail-controller/1 JSON (continuous "
                          "and discrete, for python-control, Octave or MATLAB)")
    exp.add_argument("--force", action="store_true",
                     help="write a controller whose sample time is refused (unstable, or "
                          "beyond the stated accuracy), the warning in its design block")
    exp.add_argument("--schedule", action="store_true",
                     help="instead: the controller family scheduled on speed and payload "
                          "(LQG/LTR nodes on a grid, blended): flexrail-controller/2 with "
                          "--json, NAME_lqg_schedule.h, .c in --out")
    exp.add_argument("--schedule-speeds", metavar="KMH,...", default=None,
                     help="with --schedule: the grid's speeds (default "
                          "200,240,280,300,320,340,360 km/h)")
    exp.add_argument("--schedule-payloads", metavar="P,...", default=None,
                     help="with --schedule: the grid's payloads, fractions of a full car "
                          "(default 0,0.5,1)")
    exp.add_argument("--schedule-evaluations", metavar="N", type=int, default=80,
                     help="with --schedule: designs each node's weight tune tries (default "
                          "80; 0: the rule's weights untuned)")
    exp.add_argument("--jobs", metavar="N", type=int, default=1,
                     help="with --schedule: worker processes for the node designs (default 1)")
    _add_c_prefix(exp)
    _add_export_fmu(sub)
    _sweep_parser(sub)
    return parser


def _add_export_fmu(sub) -> None:
    fmu = sub.add_parser("export-fmu", help="FMI 2.0 FMUs of the vehicle, the complete "
                         "system and the LQG controller")
    _add_params(fmu)
    fmu.add_argument("--what", choices=["vehicle", "complete", "controller", "all"],
                     default="all", help="which FMU (default: all three)")
    fmu.add_argument("--kind", choices=["me", "cs", "both"], default="both",
                     help="Model Exchange, Co-Simulation or both in one FMU (default: both; "
                          "the controller is always Co-Simulation)")
    fmu.add_argument("--dt", default="0.001", metavar="SECONDS",
                     help="sample time of the controller FMU (default 0.001 s)")
    fmu.add_argument("--out", default="fmu", metavar="DIR",
                     help="output folder (default: ./fmu)")
    fmu.add_argument("--sources-only", action="store_true",
                     help="source-code FMUs only: do not build binaries/linux64/*.so")


def cmd_export_fmu(args) -> int:
    params = _load(args)
    from flexrail.params import parse_sample_time
    dt = parse_sample_time(args.dt, "--dt")
    from flexrail.emit import write
    from flexrail.fmu_export import WHAT, export_fmus
    what = WHAT if args.what == "all" else (args.what,)
    files = export_fmus(params, what, args.kind, dt, build=not args.sources_only,
                        progress=_progress)
    paths = write(files, args.out)
    kinds = {"me": "Model Exchange", "cs": "Co-Simulation",
             "both": "Model Exchange and Co-Simulation"}[args.kind]
    built = "sources only" if args.sources_only else "sources and binaries/linux64"
    import math
    plants = ""
    if set(what) & {"vehicle", "complete"}:
        bw = params.actuator_bandwidth_hz
        plants = (f"; plant FMUs: {kinds}, " + (
            "inputs the forces (ideal actuators)" if math.isinf(bw) else
            f"inputs the force commands, through {bw:g} Hz first-order actuators"))
    print(f"wrote {' '.join(str(p) for p in paths)} (FMI 2.0, {built}{plants}"
          f"{'; controller sampled every %g s' % dt if 'controller' in what else ''})")
    return 0


def _load(args):
    from flexrail.params import load_parameters, preset_path
    path = preset_path(args.preset) if args.preset is not None else args.params
    return load_parameters(path, args.set, getattr(args, "modes", None))


def cmd_generate(args) -> int:
    from flexrail.emit.c import c_prefix
    prefix = c_prefix(args.c_prefix)
    params = _load(args)
    from flexrail.emit import check_output_folder, write
    from flexrail.generation import generated_files
    if not args.check:
        check_output_folder(args.out)      # before the derivation, not after
    ir, dlqg, files, note = generated_files(params, prefix)
    out = Path(args.out)
    if note:
        print(f"flexrail generate: {out}/c/ gets no LQG controller ({note}); make one with "
              f"`flexrail export-controller --model {out} --dt SECONDS` and the same "
              f"parameters", file=sys.stderr)
    if args.check:
        return _check(files, out)
    from flexrail.emit.check import CONTROLLER_TOL, settle
    settled = settle(files, out)
    kept = dlqg is not None and settled[f"c/{prefix}_lqg.c"] != files[f"c/{prefix}_lqg.c"]
    write(settled, out)
    print(f"wrote {len(files)} files to {out}/ (content hash {ir.to_context()['content_hash']})")
    from flexrail.runtime.report.summary import model_summary
    print(model_summary(ir.vehicle.states, ir.modes, ir.vehicle.matrices["A"]))
    if dlqg is not None:
        print(f"LQG controller: c/{prefix}_lqg.h, .c, sampled every {dlqg.dt:g} s "
              f"(design hash {dlqg.design_hash}" + (
                  f"; the files on disk agree within {CONTROLLER_TOL:g} of each table's "
                  f"scale and were kept)" if kept else ")"))
    return 0


def _check(files: dict[str, str], out: Path) -> int:
    from flexrail.emit.check import differences
    diffs = differences(files, out)
    if diffs:
        sys.stdout.writelines(diffs[:400])
        if len(diffs) > 400:
            print(f"... ({len(diffs) - 400} more diff lines)")
        print(f"flexrail generate --check: {out}/ differs from what the generator makes now; "
              f"run `flexrail generate --out {out}`", file=sys.stderr)
        return 1
    print(f"flexrail generate --check: {out}/ is up to date ({len(files)} files)")
    return 0


def _progress(msg: str) -> None:
    print(f"... {msg}", file=sys.stderr, flush=True)


def cmd_run(args) -> int:
    params = _load(args)
    import json
    import time

    from flexrail.errors import OptionError
    from flexrail.runtime.report.comparison import Settings, compare, results_document
    from flexrail.runtime.model import load_model
    from flexrail.runtime.report.tables import format_tables
    if not 0 <= args.front <= 50:
        raise OptionError("--front", args.front, "must be an integer from 0 to 50")
    speeds = []
    for text in filter(None, (v.strip() for v in args.speeds.split(","))):
        try:
            v = float(text)
        except ValueError:
            raise OptionError("--speeds", text, "must be speeds in km/h, e.g. "
                                 "200,250,300,360") from None
        if not (v == v and 0 < v <= 600):
            raise OptionError("--speeds", text, "each speed must be in (0, 600] km/h")
        speeds.append(v)
    t0 = time.perf_counter()
    from flexrail.emit import check_output_file, check_output_folder
    if not args.no_figures:
        check_output_folder(args.out)
    if args.json:
        check_output_file(args.json)
    model = load_model(args.model)
    _progress("designing the controller (Padé design model), evaluating on the exact plant")
    c = compare(params, model, Settings(front_points=0 if args.no_figures else args.front,
                                        speeds=tuple(speeds)), progress=_progress)
    figures: list[str] = []
    if not args.no_figures:
        _progress(f"drawing figures into {args.out}/")
        from flexrail.emit import write
        from flexrail.runtime.report.figures import render_figures
        figures = [str(p) for p in write(render_figures(c), args.out)]
    print(format_tables(c))
    if figures:
        print("\nfigures: " + " ".join(figures))
    if args.json:
        doc = results_document(c, figures)
        from flexrail.emit import write_file
        write_file(args.json, json.dumps(doc, indent=1) + "\n")
        print(f"results: {args.json}")
    print(f"done in {time.perf_counter() - t0:.1f} s")
    return 0


def cmd_track_report(args) -> int:
    params = _load(args)
    from flexrail.runtime.model import load_model
    from flexrail.runtime.report.track_report import format_track_report, track_report
    print(format_track_report(track_report(params, load_model(args.model))))
    return 0


def cmd_export_controller(args) -> int:
    args.out_given = args.out is not None
    args.out = args.out or "controller"
    from flexrail.emit.c import c_prefix
    prefix = c_prefix(args.c_prefix)
    params = _load(args)
    from flexrail.params import parse_sample_time
    dt = parse_sample_time(args.dt, "--dt")
    if args.schedule:
        from flexrail.schedule_export import export_schedule
        return export_schedule(args, params, dt, prefix, _progress, __version__)
    from flexrail.errors import OptionError
    for name in ("schedule_speeds", "schedule_payloads"):
        if getattr(args, name) is not None:
            raise OptionError(f"--{name.replace('_', '-')}", getattr(args, name),
                              "only with --schedule")
    import json

    from flexrail.emit import c_controller, check_output_folder, write
    if not args.json or args.out_given:
        check_output_folder(args.out)
    from flexrail.runtime.control.design import design_default
    from flexrail.runtime.control.export import controller_context, export_design
    from flexrail.runtime.control.controller_file import controller_document
    from flexrail.runtime.plant.exact import exact_rms
    from flexrail.runtime.control.design import design_accuracy
    from flexrail.runtime.model import load_model, systems
    from flexrail.runtime.control.sample_time import judge_sample_time, without_warnings
    model = load_model(args.model)
    sys = systems(model, params)
    design = without_warnings(design_default, params, sys, dt)
    dlqg = export_design(design, model.content_hash)
    veh, trk = sys.exact_vehicle(), sys.track
    passive = exact_rms(veh, trk)
    verdict = judge_sample_time(design, dlqg, veh, trk, passive, params.actuator_bandwidth_hz)
    if not verdict.ok and not args.force:
        from flexrail.errors import DesignError
        raise DesignError(f"--dt {dt:g}: refused, {verdict.sentence()}; choose a shorter "
                          f"sample time, or pass --force to write it anyway")
    if args.json:
        from flexrail.runtime.plant.exact import LinearController
        shipped = LinearController(dlqg.Ad, dlqg.Bd, dlqg.Cd, dlqg.Dd, dlqg.sensors,
                                   dlqg.actuators, dlqg.dt, "lqg_discrete", dlqg.states)
        doc = controller_document(design.continuous, shipped, {
            "model": design.description, "weights": design.weights,
            "sensor_noise": design.sensor_noise,
            "operating_point": {"speed_kmh": params.speed_kmh,
                                "spectrum": params.spectrum.name, "modes": params.modes},
            "model_content_hash": model.content_hash, "c_design_hash": dlqg.design_hash,
            **({} if verdict.ok else {"warning": f"written with --force: "
                                      f"{verdict.sentence()}"}),
            "accuracy": {**design_accuracy(params, design), "what": (
                "spread of each table, relative to its largest entry, when the design "
                "model is perturbed by 1e-15 of each entry: the digits that are data")}})
        from flexrail.emit import write_file
        write_file(args.json, json.dumps(doc, indent=1) + "\n")
        print(f"wrote {args.json} ({doc['format']}, design hash {doc['design']['design_hash']})")
    if not args.json or args.out_given:
        files = c_controller.render(controller_context(dlqg, model.content_hash, __version__),
                                    prefix)
        out = Path(args.out)
        write({rel.split("/", 1)[1]: text for rel, text in files.items()}, out)
        print(f"wrote {prefix}_lqg.h, {prefix}_lqg.c to {out}/: sampled every {dlqg.dt:g} s, "
              f"{dlqg.n_states} states, design hash {dlqg.design_hash}, model "
              f"{model.content_hash} ({model.source})")
    if not verdict.ok:
        _error(f"warning: --force: written although {verdict.sentence()}")
    print(f"{design.description}; sampled loop on the design model: spectral radius "
          f"{verdict.spectral_radius:.6f}; controller alone: continuous "
          f"{'stable' if design.continuous.is_stable else 'UNSTABLE'}, discrete "
          f"{'stable' if design.discrete.is_stable else 'UNSTABLE'}")
    print("exact-delay plant, reduction of the RMS over passive (%):")
    for label, ctrl, res in verdict.rows:
        if res is None:
            continue
        imp = verdict.improvements[label]
        print(f"  {label:<18}" + "  ".join(f"{k} {v:+.1f}" for k, v in imp.items())
              + f"  (u1 {res.rms['u1']:.0f} N, u2 {res.rms['u2']:.0f} N; method error "
              f"{res.max_error:.1e}; controller {'stable' if ctrl.is_stable else 'UNSTABLE'})")
    return 0


def cmd_tune(args) -> int:
    params = _load(args)
    from flexrail.errors import OptionError
    from flexrail.runtime.model import load_model
    from flexrail.runtime.control.tune import TARGETS, format_evaluation, front, tune
    if not 0 <= args.maxiter <= 100000:
        raise OptionError("--maxiter", args.maxiter, "must be an integer from 0 to 100000")
    if not 0 <= args.front <= 200:
        raise OptionError("--front", args.front, "must be an integer from 0 to 200")
    model = load_model(args.model)
    if args.front:
        points = front(params, args.front, model, progress=_progress)
        from flexrail.runtime.control.tune import DISK_TARGETS
        print("trade-off front on the exact-delay plant (other limits held; disk margins at "
              "the actuator commands, the smaller loop at a time and both at once):")
        print(f"{'pitch_acc %':>12}{'az_center %':>13}{'travel_f %':>12}{'travel_r %':>12}"
              f"{'u1 N':>8}{'u2 N':>8}{'disk':>7}{'both':>7}")

        def disk(e, key):        # the margin itself, from its margin to DISK_TARGETS
            m = e.margins.get(key)
            return "-" if m is None or not math.isfinite(m) else \
                f"{DISK_TARGETS[key] * (1.0 + m):.2f}"
        for e in points:
            if e.improvement:
                i = e.improvement
                print(f"{i['pitch_acc']:>12.1f}{i['az_center']:>13.1f}{i['travel_front']:>12.1f}"
                      f"{i['travel_rear']:>12.1f}{e.actuator_rms['u1']:>8.0f}"
                      f"{e.actuator_rms['u2']:>8.0f}{disk(e, 'disk_loop_at_a_time'):>7}"
                      f"{disk(e, 'disk_both'):>7}")
        return 0
    _progress("searching the weights on the exact-delay plant (grid, then Nelder-Mead)")
    ev = tune(params, model, maxiter=args.maxiter, progress=_progress)
    print("targets: " + ", ".join(f"{k} {v:g}" for k, v in TARGETS.items()))
    print(format_evaluation(ev, params))
    return 0 if ev.worst > 0 else 1


def _sweep_parser(sub) -> None:
    sw = sub.add_parser("sweep", help="operating envelope and robustness on the exact-delay "
                        "plant (a TOML spec of axes and Monte Carlo)")
    sw.add_argument("spec", metavar="SPEC.toml", help="the sweep specification")
    engine = sw.add_mutually_exclusive_group()
    engine.add_argument("--jobs", type=int, metavar="N",
                        help="local worker processes (default: all cores)")
    engine.add_argument("--dask", metavar="ADDRESS",
                        help="a Dask scheduler address, or 'local' for a LocalCluster "
                             "(needs pip install \"flexrail[sweep]\")")
    sw.add_argument("--workers", type=int, metavar="N",
                    help="with --dask local: the number of workers (default: all cores)")
    sw.add_argument("--out", default="sweep", metavar="DIR",
                    help="results folder (default: ./sweep)")
    sw.add_argument("--resume", action="store_true",
                    help="finish an interrupted sweep in DIR, skipping its finished points "
                         "(every part verified first; a damaged one is recomputed)")
    sw.add_argument("--strict-resume", action="store_true",
                    help="with --resume: refuse, writing nothing, if any part or the fixed "
                         "controller fails verification")
    sw.add_argument("--model", metavar="DIR", help="model folder (default: built-in)")
    sw.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    sw.add_argument("--no-progress", action="store_true", help="no progress bar")


def cmd_sweep(args) -> int:
    from flexrail.errors import OptionError
    from flexrail.params import check_dask_address, load_sweep_spec
    for opt, v in (("--jobs", args.jobs), ("--workers", args.workers)):
        if v is not None and v < 1:
            raise OptionError(opt, v, "must be an integer >= 1")
    if args.strict_resume and not args.resume:
        raise OptionError("--strict-resume", True, "goes with --resume")
    if args.dask is not None:
        check_dask_address(args.dask)
    spec = load_sweep_spec(args.spec)
    from flexrail.runtime.sweep.run import _cpu_count, estimate, plan, run_sweep
    if args.dask is not None:
        from flexrail.runtime.sweep.run import DASK_HINT
        try:
            import distributed  # noqa: F401
        except ImportError:
            raise FlexrailError(DASK_HINT) from None
        from flexrail.runtime.sweep.engines import check_tls
        check_tls(args.dask)
    workers = args.jobs or args.workers or _cpu_count()
    chunks, seconds = estimate(spec, workers)
    on = (f"{workers} workers" if args.dask is None or args.dask == "local"
          else f"{workers} workers if the cluster has as many")
    _progress(f"plan: {spec.n_points} points in about {chunks} chunks, about "
              f"{_duration(seconds)} on {on} (spec hash {spec.hash})")
    p = plan(spec, args.model)
    _progress(f"fixed controller: {p.context.fixed_label}")
    res = run_sweep(p, args.out, jobs=args.jobs or args.workers, dask=args.dask,
                    resume=args.resume, progress=not args.no_progress,
                    write_figures=not args.no_figures, strict_resume=args.strict_resume,
                    log=_progress, warn=lambda s: _error(f"warning: {s}"))
    print(res.summary)
    rate = res.computed / res.seconds if res.seconds > 0 else math.inf
    print(f"{res.computed} points computed, {res.skipped} already done; "
          f"{res.seconds:.1f} s ({rate:.1f} points/s, {res.engine}); results in {args.out}/")
    return 0


def _duration(seconds: float) -> str:
    for unit, size in (("days", 86400.0), ("h", 3600.0), ("min", 60.0)):
        if seconds >= 2 * size:
            return f"{seconds / size:.1f} {unit}"
    return f"{seconds:.0f} s"


COMMANDS = {"generate": cmd_generate, "run": cmd_run, "tune": cmd_tune,
            "track-report": cmd_track_report, "export-controller": cmd_export_controller,
            "export-fmu": cmd_export_fmu,
            "sweep": cmd_sweep}


def _error(message: str) -> None:
    """One line on stderr; a closed stderr is no reason for a traceback."""
    try:
        print(f"flexrail: {message}", file=sys.stderr, flush=True)
    except OSError:
        pass


def _quiet_stdout() -> None:
    """After a broken pipe: point stdout at /dev/null so the exit flush does not fail."""
    import os
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):
        pass


class _Stopped(KeyboardInterrupt):
    """SIGINT or SIGTERM, raised where the interpreter next gets control."""


_STOPS = {"SIGINT": (130, "interrupted"), "SIGTERM": (143, "terminated")}


def _stop_handlers():
    """Handlers for SIGINT and SIGTERM that record the signal and raise :class:`_Stopped`
    once (a second signal while stopping is ignored), unless the signal is ignored;
    returns the list the signals are
    recorded in and a function that restores the previous handlers."""
    import signal
    import threading
    received: list[str] = []
    if threading.current_thread() is not threading.main_thread():
        return received, lambda: None

    def handler(signum, frame):
        if received:
            return
        received.append(signal.Signals(signum).name)
        raise _Stopped(received[0])
    # an ignored signal stays ignored: the parent asked for that (``nohup``, a script's
    # background job), and the interpreter does the same with SIGINT
    previous = {name: signal.signal(getattr(signal, name), handler) for name in _STOPS
                if signal.getsignal(getattr(signal, name)) is not signal.SIG_IGN}

    def restore():
        for name, old in previous.items():
            signal.signal(getattr(signal, name), old)
    return received, restore


def main(argv: Sequence[str] | None = None) -> int:
    """Run one command: 0 on success; a user mistake or an OS fault is one line on stderr
    and status 2; Ctrl-C is one line and 130, SIGTERM one line and 143 (also when a
    library swallowed the interrupt); a closed stdout (``| head``) ends quietly."""
    received, restore = _stop_handlers()
    try:
        status = _main(argv, received)
        if received:          # the interrupt reached code that swallowed it: still stop
            raise _Stopped(received[0])
        restore()
        return status
    except BaseException as exc:
        # a signal came: whatever it became on its way out (KeyboardInterrupt, or what a
        # library made of it, such as an extension module's "ImportError: initialization
        # failed" when it arrived during that module's import), the answer is its line
        if not (received or isinstance(exc, KeyboardInterrupt)):
            restore()
            raise
        import signal
        for name in _STOPS:                  # one signal, one line: no second
            signal.signal(getattr(signal, name), signal.SIG_IGN)
        code, word = _STOPS.get(received[0] if received else "SIGINT")
        _error(word)
        return code          # the handlers stay ignoring: the process is ending


def _held_runtime_warnings():
    """numpy's and scipy's RuntimeWarnings held back while a command runs: an error line
    is all a user sees if the command fails (the warning foretold it); after a success
    each is one line.  Other warnings pass as before."""
    import warnings
    held: list[str] = []
    shown = warnings.showwarning

    def show(message, category, filename, lineno, file=None, line=None):
        if issubclass(category, RuntimeWarning):
            text = f"warning: {str(message).splitlines()[0]} ({Path(filename).name})"
            if text not in held:
                held.append(text)
            return
        shown(message, category, filename, lineno, file, line)
    warnings.showwarning = show
    return held, lambda: setattr(warnings, "showwarning", shown)


def _main(argv: Sequence[str] | None, received: list[str]) -> int:
    from flexrail.errors import describe_os_error
    held, release = _held_runtime_warnings()
    try:
        args = _parser().parse_args(argv)
        status = COMMANDS[args.command](args)
        for text in held:
            _error(text)
        sys.stdout.flush()     # a broken pipe shows here, not at exit
        return status
    except FlexrailError as exc:
        if received:        # what a library made of the signal: the signal's line alone
            raise _Stopped(received[0]) from None
        _error(f"error: {exc}")
        return 2
    except SystemExit as exc:       # argparse: --help, --version, a usage error
        return exc.code if isinstance(exc.code, int) else 0 if exc.code is None else 2
    except BrokenPipeError:
        _quiet_stdout()
        return 141          # as a shell reports a process ended by SIGPIPE
    except OSError as exc:
        if received:
            raise _Stopped(received[0]) from None
        _error(f"error: {describe_os_error(exc)}")
        return 2
    finally:
        release()


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
