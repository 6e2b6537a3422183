"""Figures of a sweep (PNG bytes; emit.write puts them on disk).

* ``vs_speed.png``: comfort (Wb) and the az_center and pitch_acc RMS reductions against
  speed, passive, fixed and redesigned; at each speed the median over the other axes
  (line) and their 10th-90th percentiles (band), stable points only;
* ``map_<x>_<y>.png``: over two axes, the share of points (over the other axes) where the
  fixed controller meets every target, with the cells that hold an unstable point marked
  and, in each cell, how many of its points are stable and their median az_center
  reduction.

The figures are drawn from :class:`FigureSample`: every row of a sweep of at most
:data:`FIGURE_ROWS` points, else a uniform sample of that many (seeded by the spec hash,
so the same sweep draws the same figures), which the figures then say.  Its rows hold
only the columns the figures read: memory stays that of the sample whatever the sweep.
"""

from __future__ import annotations

import io
import math
import random
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

__all__ = ["render_sweep_figures", "FigureSample", "FIGURE_ROWS"]

FIGURE_ROWS = 20_000          # rows a figure is drawn from, at most
_READ = ("wb_az_center", "az_center.change_pct", "pitch_acc.change_pct", "meets_targets",
         "spectral_abscissa")  # the columns of each controller that the figures read

STYLE = {"passive": {"color": "0.45", "label": "passive"},
         "fixed": {"color": "tab:red", "label": "fixed controller"},
         "redesigned": {"color": "tab:blue", "label": "redesigned at each point"}}


def _pyplot():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _png(fig) -> bytes:
    sink = io.BytesIO()
    fig.savefig(sink, dpi=110, format="png", metadata={"Software": None})
    return sink.getvalue()


def _band(ax, rows, x: str, key, style):
    xs = sorted({r[x] for r in rows})
    med, lo, hi = [], [], []
    for v in xs:
        vals = np.array([key(r) for r in rows if r[x] == v], dtype=float)
        vals = vals[np.isfinite(vals)]
        if vals.size == 0:
            med.append(math.nan), lo.append(math.nan), hi.append(math.nan)
            continue
        med.append(float(np.median(vals)))
        lo.append(float(np.percentile(vals, 10)))
        hi.append(float(np.percentile(vals, 90)))
    ax.plot(xs, med, marker="o", ms=3, color=style["color"], label=style["label"])
    ax.fill_between(xs, lo, hi, color=style["color"], alpha=0.15, lw=0)


class FigureSample:
    """The rows the figures are drawn from, taken one at a time in point order: all of
    them up to ``size``, then a uniform sample of ``size`` (reservoir sampling, Algorithm
    R, seeded by the spec hash), each kept to the columns the figures read."""

    def __init__(self, plan, size: int | None = None) -> None:
        spec = plan.spec
        wanted = {"point", *spec.names} | {f"{c}.{k}" for c in STYLE for k in _READ}
        self.keys = [c for c in plan.columns if c in wanted]
        self.size, self.n = size or FIGURE_ROWS, 0
        self.kept: list[dict[str, Any]] = []
        self._rng = random.Random(int(spec.hash, 16))

    def add(self, r: Mapping[str, Any]) -> None:
        if self.n < self.size:
            self.kept.append({k: r[k] for k in self.keys})
        else:
            j = self._rng.randrange(self.n + 1)
            if j < self.size:
                self.kept[j] = {k: r[k] for k in self.keys}
        self.n += 1

    @property
    def rows(self) -> list[dict[str, Any]]:
        """The kept rows, in point order."""
        return sorted(self.kept, key=lambda r: r["point"])


def _vs_speed(rows: Sequence[Mapping[str, Any]], cases: Sequence[str], note: str = "") -> bytes:
    plt = _pyplot()
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.6))
    for c in cases:
        _band(axes[0], rows, "speed_kmh", lambda r, c=c: r[f"{c}.wb_az_center"], STYLE[c])
    axes[0].set_ylabel("Wb-weighted RMS of az_center (m/s²)")
    axes[0].set_title("comfort (EN 12299 Wb)")
    for ax, out in ((axes[1], "az_center"), (axes[2], "pitch_acc")):
        for c in cases:
            if c != "passive":
                _band(ax, rows, "speed_kmh", lambda r, c=c, o=out: -r[f"{c}.{o}.change_pct"],
                      STYLE[c])
        target = {"az_center": 60.0, "pitch_acc": 50.0}[out]
        ax.axhline(target, ls="--", color="k", lw=0.8)
        lo, hi = ax.get_ylim()
        ax.set_ylim(max(lo, -100.0), min(max(hi, target + 5.0), 100.0))
        ax.set_ylabel(f"{out} RMS reduction (%)")
        ax.set_title(f"{out} (target {target:g} %)")
    for ax in axes:
        ax.set_xlabel("speed (km/h)")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle("exact-delay plant, stable points: median over the other axes, band = "
                 "10th-90th percentile" + (f"; {note}" if note else ""), fontsize=9)
    fig.tight_layout()
    data = _png(fig)
    plt.close(fig)
    return data


def _map(rows: Sequence[Mapping[str, Any]], x: str, y: str, note: str = "") -> bytes:
    plt = _pyplot()
    xs, ys = sorted({r[x] for r in rows}, key=str), sorted({r[y] for r in rows}, key=str)
    if all(isinstance(v, float) for v in xs):
        xs = sorted(xs)
    if all(isinstance(v, float) for v in ys):
        ys = sorted(ys)
    share = np.full((len(ys), len(xs)), np.nan)
    unstable = np.zeros_like(share, dtype=bool)
    notes = {}
    for i, yv in enumerate(ys):
        for j, xv in enumerate(xs):
            cell = [r for r in rows if r[x] == xv and r[y] == yv]
            if cell:
                share[i, j] = np.mean([r["fixed.meets_targets"] == 1 for r in cell])
                stable = [r for r in cell if r["fixed.spectral_abscissa"] < 0]
                unstable[i, j] = len(stable) < len(cell)
                az = [-r["fixed.az_center.change_pct"] for r in stable]
                notes[(i, j)] = f"{len(stable)}/{len(cell)} stable" + (
                    f"\naz {np.median(az):.0f} %" if az else "")
    fig, ax = plt.subplots(figsize=(7.6, 4.8))
    im = ax.imshow(share, origin="lower", cmap="RdYlGn", vmin=0.0, vmax=1.0, aspect="auto")
    for (i, j), text in notes.items():
        ax.text(j, i + 0.28, text, ha="center", va="top", fontsize=6.5, color="white")
    ii, jj = np.nonzero(unstable)
    if ii.size:
        ax.plot(jj, ii - 0.3, "kx", ms=7, mew=1.5, label="holds an unstable point")
        ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.13), fontsize=8, frameon=False)
    ax.set_xticks(range(len(xs)), [f"{v:g}" if isinstance(v, float) else v for v in xs])
    ax.set_yticks(range(len(ys)), [f"{v:g}" if isinstance(v, float) else v for v in ys])
    ax.set_xlabel(x)
    ax.set_ylabel(y)
    fig.colorbar(im, ax=ax, label="share of points where the fixed controller meets "
                 "every target")
    ax.set_title("where the fixed controller holds (exact-delay plant)"
                 + (f"\n{note}" if note else ""), fontsize=10)
    fig.tight_layout()
    data = _png(fig)
    plt.close(fig)
    return data


def render_sweep_figures(plan, rows: Sequence[Mapping[str, Any]],
                         of: int | None = None) -> dict[str, bytes]:
    """The figures that the sweep's axes allow (none without speed or two axes), from
    ``rows``: every point, or (``of`` > their number) a uniform sample of ``of`` points,
    :class:`FigureSample`, which the figures then say."""
    spec = plan.spec
    note = (f"a uniform sample of {len(rows)} of {of} points" if of is not None
            and of > len(rows) else "")
    cases = [c for c in ("passive", "fixed", "redesigned")
             if rows and f"{c}.wb_az_center" in rows[0]]
    out: dict[str, bytes] = {}
    if rows and "speed_kmh" in spec.names and len({r["speed_kmh"] for r in rows}) > 1:
        out["vs_speed.png"] = _vs_speed(rows, cases, note)
    if rows and len(spec.map_axes) == 2 and "fixed.meets_targets" in rows[0]:
        x, y = spec.map_axes
        out[f"map_{x}_{y}.png"] = _map(rows, x, y, note)
    return out
