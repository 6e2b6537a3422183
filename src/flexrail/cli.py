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
    p.add_argument("--params", metavar="FILE", help="TOML parameter file (over the E6 preset)")
    p.add_argument("--set", metavar="NAME=VALUE", action="append", default=[],
                   help="override one parameter (repeatable), e.g. --set Ks=400000")


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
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

    run = sub.add_parser("run", help="LQG design and the passive-versus-active comparison")
    _add_params(run)
    run.add_argument("--model", metavar="DIR", help="model folder from `flexrail generate` "
                     "(default: the built-in model)")
    run.add_argument("--out", default="results", metavar="DIR",
                     help="folder for the figures (default: ./results)")
    run.add_argument("--json", metavar="FILE", help="write the flexrail-results/1 file")
    run.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    run.add_argument("--truth-order", type=int, default=12, metavar="N",
                     help="also evaluate the controller on the plant with Padé order N "
                          "(default 12: delays within 1 %%; 0 skips it)")

    tune = sub.add_parser("tune", help="search the LQG weights for the default targets")
    _add_params(tune)
    tune.add_argument("--model", metavar="DIR", help="model folder (default: built-in)")

    rep = sub.add_parser("track-report", help="wheel delays and the cost of the Padé delays")
    _add_params(rep)

    exp = sub.add_parser("export-controller",
                         help="the discrete LQG controller as C99 (flexrail_lqg.h, .c)")
    _add_params(exp)
    exp.add_argument("--dt", default="0.001", metavar="SECONDS",
                     help="sample time of the controller (default 0.001 s)")
    exp.add_argument("--model", metavar="DIR", help="model folder from `flexrail generate` "
                     "(default: the built-in model)")
    exp.add_argument("--out", default="controller", metavar="DIR",
                     help="output folder (default: ./controller)")
    _sweep_parser(sub)
    return parser


def _load(args):
    from flexrail.params import load_parameters
    return load_parameters(args.params, args.set, getattr(args, "modes", None))


def cmd_generate(args) -> int:
    params = _load(args)
    from flexrail.emit import write
    from flexrail.generation import generated_files
    ir, dlqg, files, note = generated_files(params)
    out = Path(args.out)
    if note:
        print(f"flexrail generate: {out}/c/ gets no LQG controller ({note}); make one with "
              f"`flexrail export-controller --model {out} --dt SECONDS` and the same "
              f"parameters", file=sys.stderr)
    if args.check:
        return _check(files, out)
    write(files, out)
    print(f"wrote {len(files)} files to {out}/ (content hash {ir.to_context()['content_hash']})")
    from flexrail.runtime.summary import model_summary
    print(model_summary(ir.vehicle.states, ir.modes, ir.vehicle.matrices["A"]))
    if dlqg is not None:
        print(f"LQG controller: c/flexrail_lqg.h, .c, sampled every {dlqg.dt:g} s "
              f"(design hash {dlqg.design_hash})")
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

    from flexrail.runtime.comparison import compare, results_document
    from flexrail.runtime.model import load_model
    from flexrail.runtime.tables import format_tables
    t0 = time.perf_counter()
    model = load_model(args.model)
    _progress("designing the LQG controller")
    from flexrail.params import MAX_PADE_ORDER
    from flexrail.runtime.comparison import Settings
    if not 0 <= args.truth_order <= MAX_PADE_ORDER:
        from flexrail.errors import ParameterError
        raise ParameterError("--truth-order", args.truth_order,
                             f"must be an integer from 0 (skip) to {MAX_PADE_ORDER}")
    c = compare(params, model, Settings(truth_order=args.truth_order), progress=_progress)
    figures: list[str] = []
    if not args.no_figures:
        _progress(f"drawing figures into {args.out}/")
        from flexrail.emit import write
        from flexrail.runtime.figures import render_figures
        figures = [str(p) for p in write(render_figures(c), args.out)]
    print(format_tables(c))
    if figures:
        print("\nfigures: " + " ".join(figures))
    if args.json:
        doc = results_document(c, figures)
        from flexrail.emit import write
        target = Path(args.json)
        write({target.name: json.dumps(doc, indent=1) + "\n"}, target.parent)
        print(f"results: {args.json}")
    print(f"done in {time.perf_counter() - t0:.1f} s")
    return 0


def cmd_track_report(args) -> int:
    params = _load(args)
    from flexrail.runtime.delays import format_track_report, track_report
    print(format_track_report(track_report(params)))
    return 0


def cmd_export_controller(args) -> int:
    params = _load(args)
    from flexrail.params import parse_sample_time
    dt = parse_sample_time(args.dt, "--dt")
    from flexrail.emit import c_controller, write
    from flexrail.runtime.comparison import design
    from flexrail.runtime.controller import (controller_context, export_controller,
                                             sampled_data_loop)
    from flexrail.runtime.lqg import closed_loop
    from flexrail.runtime.model import load_model, systems
    from flexrail.runtime.simulate import stationary_rms
    model = load_model(args.model)
    plant, lqg = design(params, systems(model, params))
    dlqg = export_controller(plant, lqg, dt, model.content_hash)
    files = c_controller.render(controller_context(dlqg, model.content_hash, __version__))
    out = Path(args.out)
    write({rel.split("/", 1)[1]: text for rel, text in files.items()}, out)
    print(f"wrote flexrail_lqg.h, flexrail_lqg.c to {out}/: sampled every {dlqg.dt:g} s, "
          f"design hash {dlqg.design_hash}, model {model.content_hash} ({model.source})")
    loop = sampled_data_loop(plant, dlqg)
    sampled = loop.stationary_rms()
    cont = stationary_rms(closed_loop(plant, lqg), lqg.noise_intensity)
    print(f"stationary RMS, continuous design vs sampled at {dlqg.dt:g} s (spectral radius "
          f"{loop.spectral_radius:.6f}):")
    for name in loop.outputs:
        print(f"  {name:<14}{cont[name]:12.4e}{sampled[name]:12.4e}"
              f"{100.0 * (sampled[name] / cont[name] - 1.0):+8.1f} %")
    return 0


def cmd_tune(args) -> int:
    params = _load(args)
    from flexrail.runtime.model import load_model
    from flexrail.runtime.tune import TARGETS, format_evaluation, tune
    _progress("searching the weights (grid, then Nelder-Mead): about 10 s")
    ev = tune(params, load_model(args.model))
    print("targets: " + ", ".join(f"{k} {v:g}" for k, v in TARGETS.items()))
    print(format_evaluation(ev))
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
                    help="finish an interrupted sweep in DIR, skipping its finished points")
    sw.add_argument("--model", metavar="DIR", help="model folder (default: built-in)")
    sw.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    sw.add_argument("--no-progress", action="store_true", help="no progress bar")


def cmd_sweep(args) -> int:
    from flexrail.params import load_sweep_spec
    spec = load_sweep_spec(args.spec)
    from flexrail.runtime.sweep_run import plan, run_sweep
    if args.jobs is not None and args.jobs < 1:
        from flexrail.errors import ParameterError
        raise ParameterError("--jobs", args.jobs, "must be an integer >= 1")
    if args.dask is not None:
        from flexrail.runtime.sweep_run import DASK_HINT
        try:
            import distributed  # noqa: F401
        except ImportError:
            raise FlexrailError(DASK_HINT) from None
    p = plan(spec, args.model)
    import signal

    def _terminate(signum, frame):   # SIGTERM as Ctrl-C: stop the workers, keep the parts
        raise KeyboardInterrupt
    signal.signal(signal.SIGTERM, _terminate)
    _progress(f"{len(p.points)} points ({p.context.fixed_label}), spec hash {spec.hash}")
    res = run_sweep(p, args.out, jobs=args.jobs or args.workers, dask=args.dask,
                    resume=args.resume, progress=not args.no_progress,
                    write_figures=not args.no_figures, log=_progress)
    from flexrail.runtime.sweep_run import summary
    print(summary(p, res.rows))
    rate = res.computed / res.seconds if res.seconds > 0 else math.inf
    print(f"{res.computed} points computed, {res.skipped} already done; "
          f"{res.seconds:.1f} s ({rate:.1f} points/s, {res.engine}); results in {args.out}/")
    return 0


COMMANDS = {"generate": cmd_generate, "run": cmd_run, "tune": cmd_tune,
            "track-report": cmd_track_report, "export-controller": cmd_export_controller,
            "sweep": cmd_sweep}


def main(argv: Sequence[str] | None = None) -> int:
    parser = _parser()
    args = parser.parse_args(argv)
    try:
        return COMMANDS[args.command](args)
    except FlexrailError as exc:
        print(f"flexrail: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("flexrail: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
