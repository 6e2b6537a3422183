"""The end of a sweep streams over its parts (issue 19, "big sweeps"): results.csv, the
summary and the figures of a synthetic sweep of many parts, each checked against what
the test itself made (its own values, its own formatting, its own counts), and the
merge's peak memory (tracemalloc) flat in the number of points, far below the table."""

from __future__ import annotations

import hashlib
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

from flexrail.emit import write
from flexrail.errors import FlexrailError
from flexrail.params import load_sweep_spec
from flexrail.runtime.sweep.parts import render_part
from flexrail.runtime.sweep.point import PointSet, SweepContext, TARGETS, columns
from flexrail.runtime.sweep.results import finish
from flexrail.runtime.sweep.run import SweepPlan

PART_ROWS = 200
FIXED_HASH = "none"          # the synthetic plan has no controller's numbers to bind


def _plan(tmp_path: Path, n_draws: int) -> SweepPlan:
    """A real spec (a text axis among them) and its columns; rows are made by the test,
    so the plan needs no design (its context holds no controller)."""
    from flexrail.runtime.model import load_model
    tmp_path.mkdir(parents=True, exist_ok=True)
    (tmp_path / "spec.toml").write_text(
        '[axes]\nspeed_kmh = [200.0, 250.0, 300.0, 350.0]\nspectrum = ["FRA4", "FRA6"]\n'
        f'[random]\nn = {n_draws}\nseed = 5\nmethod = "iid"\n'
        'Cs = {uniform = [1.0e5, 1.2e5]}\n[compute]\npassive = true\nfixed = "default"\n')
    spec = load_sweep_spec(tmp_path / "spec.toml")
    doc = load_model(None).document
    cols = columns(spec, doc["outputs"]["C2"], doc["inputs"]["B3"])
    return SweepPlan(spec, PointSet(spec), cols, SweepContext(spec, None, None, "synthetic"),
                     "synthetic")


class Synthetic:
    """The parts of a sweep of ``plan``'s points, made here with short decimals (small
    parts), some points unstable, one planted worst point for the az_center target and
    meets_targets at every seventh point; and everything the test expects from them,
    computed here: the CSV's sha256, the counts, the worst point, the margins."""

    def __init__(self, plan: SweepPlan, out: Path) -> None:
        self.n = n = len(plan.points)
        cols, names = plan.columns, list(plan.spec.names)
        numeric = [c for c in cols if c != "point" and c not in names]
        at = {c: k for k, c in enumerate(numeric)}
        margin = [at[c] for c in numeric if c.startswith("fixed.disk_margin.")]
        self.worst = n // 3 if (n // 3) % 97 != 3 else n // 3 + 1
        csv_sha = hashlib.sha256((",".join(cols) + "\n").encode())
        self.holds = self.unstable = self.size = 0
        self.margins: list[float] = []
        rng = np.random.default_rng(1)
        for first in range(0, n, PART_ROWS):
            idx = np.arange(first, min(first + PART_ROWS, n))
            values = np.round(rng.uniform(-1.0, 1.0, (len(idx), len(numeric))), 3)
            for c in numeric:
                if c.endswith(".spectral_abscissa"):
                    values[:, at[c]] = np.where(idx % 97 == 3, 0.5, -1.0 - np.abs(
                        values[:, at[c]]))
            values[idx == self.worst, at["fixed.target.az_center_reduction"]] = -5.0
            rows = []
            for i, vals in zip(idx.tolist(), values.tolist()):
                row = {"point": i, **{c: plan.points[i][c] for c in names},
                       **dict(zip(numeric, vals))}
                for c in numeric:
                    if c.endswith(".meets_targets"):
                        row[c] = int(i % 7 == 0)
                rows.append(row)
                line = ",".join(str(v) if isinstance(v, (int, str)) else repr(v)
                                for v in (row[c] for c in cols)) + "\n"
                csv_sha.update(line.encode())
                self.size += len(line)
                self.holds += row["fixed.meets_targets"]
                if row["fixed.spectral_abscissa"] < 0:
                    self.margins.append(min(vals[k] for k in margin))
                else:
                    self.unstable += 1
            first, last = rows[0]["point"], rows[-1]["point"]
            folder = out / f"parts/{first // 1000:05d}"
            folder.mkdir(parents=True, exist_ok=True)
            (folder / f"points-{first:08d}-{last:08d}.csv").write_text(
                render_part(cols, rows, plan.spec.hash, FIXED_HASH, first, last))
        self.csv_sha256 = csv_sha.hexdigest()


def _finish_measured(plan: SweepPlan, out: Path) -> tuple[str, int]:
    import matplotlib.pyplot  # noqa: F401 - imported before measuring: not the merge's
    tracemalloc.start()
    try:
        text, _ = finish(plan, out, FIXED_HASH, True, write)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    return text, peak


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def test_the_end_of_a_sweep_streams_over_its_parts_in_bounded_memory(tmp_path,
                                                                     monkeypatch):
    import flexrail.runtime.sweep.figures as figures
    monkeypatch.setattr(figures, "FIGURE_ROWS", 2000)   # both sweeps beyond the sample
    peaks, sizes = {}, {}
    for n_draws in (1000, 4000):                       # 8 000 and 32 000 points
        folder = tmp_path / f"n{n_draws}"
        plan = _plan(folder, n_draws)
        syn = Synthetic(plan, folder / "out")
        text, peaks[syn.n] = _finish_measured(plan, folder / "out")
        sizes[syn.n] = syn.size
        # results.csv: the test's own rows, formatted by the test, in point order
        assert _sha256(folder / "out" / "results.csv") == syn.csv_sha256
        # the summary: counts, the planted worst point, the median margin, as counted here
        lines = text.splitlines()
        assert lines[0].startswith(f"sweep {plan.spec.hash}: {syn.n} points")
        assert lines[1] == (f"fixed: meets every target at {syn.holds} of {syn.n} points "
                            f"({100.0 * syn.holds / syn.n:.1f} %); unstable at {syn.unstable}")
        az = next(x for x in lines if x.strip().startswith("az_center_reduction"))
        assert f"worst stable -5.000 at point {syn.worst} (" in az
        median = sorted(syn.margins)[len(syn.margins) // 2]
        assert lines[-1].strip() == (f"disk margin              smallest "
                                     f"{min(syn.margins):.3g}, median {median:.3g} "
                                     f"(stable points)")
        assert (folder / "out" / "summary.txt").read_text() == text + "\n"
        assert len(lines) == 3 + len(TARGETS) + 1
        # the figures were drawn, from a sample that says so
        assert sorted(p.name for p in (folder / "out" / "figures").iterdir()) == [
            "map_speed_kmh_spectrum.png", "vs_speed.png"]
    small, big = sorted(peaks)
    # flat in the number of points: four times the points add at most the summary's
    # 8 bytes per stable point, and 2 MB of slack
    assert peaks[big] < peaks[small] + 8 * (big - small) + 2e6, peaks
    # and far below holding the rows (as a list of dicts would: measured here)
    assert peaks[big] < 0.25 * _row_bytes(plan.columns) * big, (peaks, sizes)


def _row_bytes(cols) -> float:
    """What one row of these columns takes in memory as a dict of floats."""
    tracemalloc.start()
    try:
        rows = [{c: float(i) + 0.5 for c in cols} for i in range(1000)]
        size = tracemalloc.get_traced_memory()[0]
    finally:
        tracemalloc.stop()
    del rows
    return size / 1000


def test_the_merge_takes_each_point_once_in_order_and_refuses_a_gap(tmp_path):
    """Parts that interleave (a resume's chunks), overlap (a rewritten part) or fail
    verification: each point once, from the first part in path order that holds it; a
    point that no verified part holds is one error naming it, and results.csv stays."""
    from flexrail.runtime.sweep.parts import merged_rows
    plan = _plan(tmp_path, 3)                      # 24 points
    cols, n = plan.columns, len(plan.points)

    def row(i, tag=0.0):
        return {"point": i, **{c: plan.points[i][c] for c in plan.spec.names},
                **{c: float(i) + tag for c in cols if c not in plan.spec.names
                   and c != "point"}}

    def part(points, tag=0.0, damage=False):
        first, last = points[0], points[-1]
        text = render_part(cols, [row(i, tag) for i in points], plan.spec.hash, FIXED_HASH,
                           first, last)
        if damage:
            text = text.replace(",", ";", 3)
        folder = tmp_path / "out" / "parts" / "00000"
        folder.mkdir(parents=True, exist_ok=True)
        (folder / f"points-{first:08d}-{last:08d}.csv").write_text(text)
    part([0, 1, 2, 5, 6])                       # interleaved with the next
    part([3, 4])
    part([5, 6, 7], tag=0.5)                    # overlaps: points 5 and 6 come from above
    part([8, 9, 10, 11], damage=True)           # fails verification: not used
    part([8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18, 19, 20, 21, 22, 23])
    rows = list(merged_rows(tmp_path / "out", cols, plan.spec.hash, FIXED_HASH, n,
                            text_columns=plan.text_columns))
    assert [r["point"] for r in rows] == list(range(n))
    assert [r["passive.az_center"] for r in rows[4:8]] == [4.0, 5.0, 6.0, 7.5]
    assert [r["spectrum"] for r in rows[:6]] == ["FRA4"] * 3 + ["FRA6"] * 3   # text kept
    write({"results.csv": "old\n"}, tmp_path / "out")
    (tmp_path / "out" / "parts" / "00000" / "points-00000003-00000004.csv").unlink()
    with pytest.raises(FlexrailError, match=r"no verified part holds point 3 .*--resume"):
        finish(plan, tmp_path / "out", FIXED_HASH, False, write)
    assert (tmp_path / "out" / "results.csv").read_text() == "old\n"
    assert not [p for p in (tmp_path / "out").iterdir() if p.name.startswith(".flexrail")]
