"""The figures of ``flexrail run``: the paper's Figs 2-6 for passive and active (PNG bytes)."""

from __future__ import annotations

import io

import numpy as np

from flexrail.runtime.report.comparison import Comparison

STYLE = {"passive": {"color": "0.45", "lw": 1.0, "label": "passive"},
         "active": {"color": "tab:red", "lw": 1.0, "label": "LQG active"}}
PLANT = "exact wheel delays"


def _save(fig, sink) -> None:
    """PNG bytes of ``fig`` into ``sink`` (a BytesIO); disk writes belong to emit.write."""
    fig.savefig(sink, dpi=120, format="png")


def _pyplot():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _time_series(c: Comparison, name: str, ylabel: str, title: str, sink, span=10.0):
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7, 3.2))
    for k in ("passive", "active"):
        sim = c.simulation[k]
        t0 = c.settings.duration - span
        keep = sim.t >= t0
        ax.plot(sim.t[keep], sim.output(name)[keep], **STYLE[k])
    ax.set_xlabel("time (s)")
    ax.set_ylabel(ylabel)
    ax.set_title(f"{title} ({PLANT})", fontsize=9)
    ax.legend(loc="upper right")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    _save(fig, sink)
    plt.close(fig)


def _psd(c: Comparison, sink):
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7, 3.6))
    for k in ("passive", "active"):
        f, p = c.welch[k]["az_center"]
        keep = (f >= c.f_hz[0]) & (f <= c.f_hz[-1])
        ax.loglog(f[keep], p[keep], alpha=0.35, color=STYLE[k]["color"], lw=0.8)
        ax.loglog(c.f_hz, c.psd[k]["az_center"], **STYLE[k])
    ax.axvline(c.bending_hz, ls="--", color="tab:blue", lw=0.8)
    ax.text(c.bending_hz, ax.get_ylim()[1], f" first bending {c.bending_hz:.2f} Hz",
            va="top", fontsize=8, color="tab:blue")
    ax.set_xlabel("frequency (Hz)")
    ax.set_ylabel("PSD of az_center ((m/s²)²/Hz)")
    ax.set_title(f"PSD at the car body centre, {PLANT} (exact; Welch of the simulation faint)",
                 fontsize=9)
    ax.legend(loc="lower left")
    ax.grid(alpha=0.3, which="both")
    fig.tight_layout()
    _save(fig, sink)
    plt.close(fig)


def _bode(c: Comparison, name: str, unit: str, title: str, sink):
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7, 3.4))
    for k in ("passive", "active"):
        ax.semilogx(c.f_hz, 20 * np.log10(np.abs(c.response[k][name])), **STYLE[k])
    ax.axvline(c.bending_hz, ls="--", color="tab:blue", lw=0.8)
    ax.set_xlabel("frequency (Hz)")
    ax.set_ylabel(f"|{name} / z_w1| (dB re 1 {unit})")
    ax.set_title(f"{title} ({PLANT})", fontsize=9)
    ax.legend(loc="lower left")
    ax.grid(alpha=0.3, which="both")
    fig.tight_layout()
    _save(fig, sink)
    plt.close(fig)


def _front(c: Comparison, sink):
    """Fig. 7: az_center against pitch_acc reduction on the exact plant, other limits held."""
    from flexrail.runtime.report.comparison import PAPER_TABLE_III
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6, 4.2))
    pts = [(e.improvement["pitch_acc"], e.improvement["az_center"]) for e in c.front
           if e.improvement]
    if pts:
        x, y = zip(*sorted(pts))
        ax.plot(x, y, "o-", color="tab:blue", lw=1.0, ms=4,
                label="trade-off front (other limits held)")
    imp = c.improvement("active")
    ax.plot([imp["pitch_acc"]], [imp["az_center"]], "*", color="tab:red", ms=12,
            label="default LQG")
    if "skyhook" in c.rms:
        sk = c.improvement("skyhook")
        ax.plot([sk["pitch_acc"]], [sk["az_center"]], "s", color="tab:green", ms=7,
                label="skyhook")
    paper = {k: 100 * (1 - a / p) for k, (p, a) in PAPER_TABLE_III.items()}
    ax.plot([paper["pitch_acc"]], [paper["az_center"]], "D", color="0.3", ms=7,
            label="paper (its Pade-2 model)")
    ax.axhline(60, ls=":", color="0.5", lw=0.8)
    ax.axvline(50, ls=":", color="0.5", lw=0.8)
    ax.set_xlabel("pitch_acc RMS reduction (%)")
    ax.set_ylabel("az_center RMS reduction (%)")
    ax.set_title(f"Fig. 7  trade-off on the {PLANT}", fontsize=9)
    ax.legend(loc="lower right", fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    _save(fig, sink)
    plt.close(fig)


def _margin_front(c: Comparison, sink):
    """Fig. 8: performance against the guaranteed (simultaneous) disk margin behind real
    actuators: the LQG/LTR family over its LTR noise q, and where the shipped one sits."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6, 4.2))
    pts = [p for p in c.margin_front if p.az_center is not None]
    if pts:
        x = [p.simultaneous for p in pts]
        ax.plot(x, [p.az_center for p in pts], "o-", color="tab:blue", lw=1.0, ms=4,
                label="az_center, LQG/LTR family (q)")
        ax.plot(x, [p.pitch_acc for p in pts], "s--", color="tab:orange", lw=1.0, ms=4,
                label="pitch_acc, same designs")
        for p in pts:
            ax.annotate(f"q={p.ltr_q:g}", (p.simultaneous, p.az_center), fontsize=6,
                        textcoords="offset points", xytext=(3, 3))
    shipped = c.robustness[0] if c.robustness else None
    if shipped is not None and shipped.improvement is None:
        ax.axvline(0.0, color="tab:red", lw=1.5,
                   label=f"{shipped.label}: unstable behind these actuators")
    ax.axvline(0.8, ls=":", color="0.5", lw=0.8)
    ax.axhline(60, ls=":", color="0.5", lw=0.8)
    ax.axhline(50, ls=":", color="0.7", lw=0.8)
    ax.set_xlabel("disk margin, both actuator commands at once (symmetric)")
    ax.set_ylabel("RMS reduction (%)")
    ax.set_title(f"Fig. 8  performance against guaranteed margin on the {PLANT}\n"
                 "(behind first-order actuators; travel and force limits not held)",
                 fontsize=9)
    ax.legend(loc="lower right", fontsize=7)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    _save(fig, sink)
    plt.close(fig)


FIGURES = ("fig2_vertical_acceleration.png", "fig3_pitch_acceleration.png",
           "fig4_psd_centre.png", "fig5_response_vertical.png", "fig6_response_pitch.png",
           "fig7_trade_off.png", "fig8_margin_trade_off.png")


def render_figures(c: Comparison) -> dict[str, bytes]:
    """Figs 2-6 as PNG bytes, ``{file name: bytes}``; :func:`flexrail.emit.write` writes them."""
    sinks = {name: io.BytesIO() for name in FIGURES}
    s = [sinks[name] for name in FIGURES]
    _time_series(c, "az_center", "az_center (m/s²)",
                 "Vertical acceleration at the car body centre", s[0])
    _time_series(c, "pitch_acc", "pitch_acc (rad/s²)", "Pitch acceleration of the car body",
                 s[1])
    _psd(c, s[2])
    _bode(c, "az_center", "s⁻²", "Frequency response: track (wheel 1) to vertical acceleration",
          s[3])
    _bode(c, "pitch_acc", "rad/(m s²)", "Frequency response: track (wheel 1) to pitch "
          "acceleration", s[4])
    _front(c, s[5])
    _margin_front(c, s[6])
    return {name: sink.getvalue() for name, sink in sinks.items()}
