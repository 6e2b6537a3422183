"""flexrail tune: the search finds weights that meet every target, with a margin."""

from __future__ import annotations

from flexrail.params import default_parameters
from flexrail.runtime.report.comparison import compare
from flexrail.runtime.model import load_model
from flexrail.runtime.control.tune import Problem, evaluate, tune


def test_default_weights_meet_every_target_and_the_tuner_scores_as_run_does():
    """The tuner scores the unreduced 52-state design; run reports the shipped 28-state
    reduction: within half a point of each other (the reduction's cost)."""
    from flexrail.runtime.report.comparison import Settings
    params = default_parameters()
    ev = evaluate(Problem.of(params, load_model()), params.lqg)
    assert ev.worst > 0.0, ev.margins
    c = compare(params, settings=Settings(front_points=0))
    for name, v in ev.improvement.items():
        if name in c.improvement_percent:
            assert abs(v - c.improvement_percent[name]) < 0.5, name


def test_search_from_worse_weights_finds_every_margin_positive():
    from dataclasses import replace
    params = default_parameters()
    worse = replace(params.lqg, R=(6e-9, 6e-9))
    p = replace(params, lqg=worse)
    assert evaluate(Problem.of(p, load_model()), worse).worst < 0
    ev = tune(p, maxiter=120, grid=False)
    assert ev.worst > 0.0, ev.margins
    assert set(ev.margins) >= {"az_center_reduction", "pitch_acc_reduction", "u1_rms",
                               "travel_front_increase", "az_rear_reduction"}


def test_the_printed_table_is_a_loadable_parameter_file(tmp_path):
    """What `flexrail tune` prints after its comment line loads back to the same weights."""
    from dataclasses import replace

    from flexrail.params import load_parameters
    from flexrail.runtime.control.tune import Evaluation, format_evaluation
    base = default_parameters().lqg
    weights = replace(base, Q=dict(base.Q, az_center=12.345678, travel_rear=3.2e5),
                      R=(4.5e-9, 7.25e-10))
    text = format_evaluation(Evaluation(weights, {"u1_rms": 0.1}, {"az_center": 60.0},
                                        {"u1": 1000.0}, {}), default_parameters())
    lines = text.splitlines()
    start = max(i for i, line in enumerate(lines) if line.startswith("#")) + 1
    (tmp_path / "w.toml").write_text("\n".join(lines[start:]) + "\n")
    got = load_parameters(tmp_path / "w.toml").lqg
    assert got.R == (4.5e-9, 7.25e-10)
    assert got.Q["az_center"] == 12.3457 and got.Q["travel_rear"] == 3.2e5
    assert got.Q["pitch_acc"] == base.Q["pitch_acc"]
