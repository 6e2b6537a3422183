"""Text tables of ``flexrail run``: Tables III and IV on the exact-delay plant, the paper's
figures beside ours, then the same controller on the Padé design model, labelled."""

from __future__ import annotations

from flexrail.params import PERFORMANCE_OUTPUTS, SIGNALS
from flexrail.runtime.report.comparison import PAPER_TABLE_III, PAPER_TABLE_IV, Comparison
from flexrail.runtime.plant.exact import improvement

LABELS = {"passive": "passive", "active": "LQG", "discrete": "LQG 1 ms", "skyhook": "skyhook"}


def format_tables(c: Comparison) -> str:
    p = c.params
    d = c.design
    cases = c.cases
    lines = [f"flexrail: {p.name}, {p.speed_kmh:g} km/h, track {p.spectrum.name}, "
             f"{p.modes} bending mode(s), sensors {' '.join(p.lqg.sensors)}",
             f"model: {c.model.source} (content hash {c.model.content_hash}); "
             f"first bending mode of the passive vehicle {c.bending_hz:.3f} Hz",
             f"controller: {d.description}",
             f"  alone it is {'stable' if d.continuous.is_stable else 'UNSTABLE'} "
             f"(continuous, {d.continuous.n_states} states)"
             + ("" if d.discrete is None else
                f" and {'stable' if d.discrete.is_stable else 'UNSTABLE'} (1 ms discrete, "
                f"{d.discrete.n_states} states)")]
    if c.accuracy:
        lines.append("  its tables are reproducible to " + ", ".join(
            f"{v:.0e} ({k})" for k, v in c.accuracy.items()) + " of each table's largest "
            "entry (spread under a 1e-15 perturbation of the design model)")
    lines += [""]
    bw = p.actuator_bandwidth_hz
    actuators = ("ideal actuators, as the paper's" if bw == float("inf")
                 else f"first-order actuators of {bw:g} Hz")
    lines += ["Table III  RMS responses on the EXACT-DELAY plant (wheel delays e^-s*zeta exact;"
              f" {actuators}; method error " + ", ".join(f"{LABELS[k]} {c.error[k]:.0e}" for k in cases) + ")"]
    head = f"{'output':<14}{'unit':<8}" + "".join(f"{LABELS[k]:>11}" for k in cases)
    head += "".join(f"{'% ' + LABELS[k]:>12}" for k in cases if k != "passive")
    lines += [head + "  | paper: passive active    %"]
    for name in PERFORMANCE_OUTPUTS:
        row = f"{name:<14}{SIGNALS[name][0]:<8}" + "".join(
            f"{c.rms[k][name]:>11.4g}" for k in cases)
        row += "".join(f"{c.improvement(k)[name]:>11.1f}%" for k in cases if k != "passive")
        if name in PAPER_TABLE_III:
            pp, pa = PAPER_TABLE_III[name]
            row += f"  |  {pp:>7.4g} {pa:>6.4g} {100 * (1 - pa / pp):>5.1f}%"
        lines.append(row)
    lines += ["(% = RMS reduction over passive; the paper's figures are for its own, "
              "unstated, track and speed, on its Pade-2 model)", "",
              "Table IV  actuator forces on the exact-delay plant      | paper: RMS    max",
              f"{'force':<14}" + "".join(f"{'RMS ' + LABELS[k]:>14}" for k in cases
                                         if k != "passive")
              + f"{'max LQG':>10}  |"]
    for u in c.systems.actuators:
        pr, pm = PAPER_TABLE_IV[u]
        lines.append(f"{u:<14}" + "".join(f"{c.rms[k][u]:>12.0f} N" for k in cases
                                          if k != "passive")
                     + f"{c.maxima['active'][u]:>8.0f} N  |  {pr:>7.0f} {pm:>7.0f}")
    lines += [f"(max over a {c.settings.duration:g} s seeded simulation with exactly shifted "
              f"wheel inputs, seed {c.settings.seed}, dt {c.settings.dt:g} s)", "",
              "Ride comfort on the exact-delay plant (0.05-50 Hz)   ISO 2631-1 Wk RMS (m/s^2)"
              "   Sperling Wz",
              f"{'signal':<14}{'passive':>12}{'LQG':>12}{'passive':>14}{'LQG':>10}"]
    for n, idx in c.comfort["passive"].items():
        a = c.comfort["active"][n]
        lines.append(f"{n:<14}{idx['iso2631_wk_rms']:>12.4f}{a['iso2631_wk_rms']:>12.4f}"
                     f"{idx['sperling_wz']:>14.3f}{a['sperling_wz']:>10.3f}")
    pi = improvement(c.pade2["passive"], c.pade2["active"])
    lines += ["", f"For comparison with the paper: the same LQG on the paper's design model, "
              f"wheel delays by Pade order {p.pade_order} (NOT the vehicle)",
              f"{'output':<14}{'unit':<8}{'passive':>11}{'LQG':>11}{'% LQG':>11}"]
    for name in PERFORMANCE_OUTPUTS:
        lines.append(f"{name:<14}{SIGNALS[name][0]:<8}{c.pade2['passive'][name]:>11.4g}"
                     f"{c.pade2['active'][name]:>11.4g}{pi[name]:>10.1f}%")
    if c.speeds:
        lines += ["", "The default controller (designed at "
                  f"{p.speed_kmh:g} km/h) at other speeds, exact plant, % reduction; beside "
                  "it a design retuned at each speed and the scheduled family frozen there",
                  f"{'km/h':>6}{'az_c fixed':>12}{'pitch fixed':>12}{'targets':>9}"
                  f"{'az_c retuned':>14}{'pitch retuned':>14}{'targets':>9}"
                  f"{'az_c sched':>12}{'pitch sched':>12}{'targets':>9}"]

        def sched(r, key):
            if r.scheduled is None:
                return f"{'-':>12}"
            return f"{r.scheduled[key]:>11.1f}%" if key in r.scheduled else f"{'unstable':>12}"
        for r in c.speeds:
            met = ("-" if r.scheduled_meets is None else
                   "met" if r.scheduled_meets else "MISSED")
            lines.append(f"{r.speed_kmh:>6g}{r.fixed['az_center']:>11.1f}%"
                         f"{r.fixed['pitch_acc']:>11.1f}%{'met' if r.fixed_meets else 'MISSED':>9}"
                         f"{r.retuned.get('az_center', float('nan')):>13.1f}%"
                         f"{r.retuned.get('pitch_acc', float('nan')):>13.1f}%"
                         f"{'met' if r.retuned_meets else 'MISSED':>9}"
                         f"{sched(r, 'az_center')}{sched(r, 'pitch_acc')}{met:>9}")
    if c.robustness:
        from flexrail.runtime.report.robustness import format_robustness
        from flexrail.runtime.report.robustness import judged_bandwidth
        lines += ["", format_robustness(c.robustness, judged_bandwidth(p))]
    for note in c.notes:
        lines.append(f"note: {note}")
    return "\n".join(lines)
