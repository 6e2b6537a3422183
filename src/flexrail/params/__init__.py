"""Parameters: the schema, the presets, reading files, ``--set`` overrides, sweep specs.

This package is the only place that parses user input (TOML files, ``NAME=VALUE``
overrides, sweep specifications).  The CLI, the generator and the runtime all take a
validated :class:`Parameters` from here.  A module per job:

* :mod:`~flexrail.params.schema` -- names, SI units, allowed ranges, the parameter set
  and the checks of single values;
* :mod:`~flexrail.params.presets` -- the shipped E6 preset and track spectra;
* :mod:`~flexrail.params.validate` -- merged tables to a validated :class:`Parameters`;
* :mod:`~flexrail.params.overrides` -- ``--set NAME=VALUE``;
* :mod:`~flexrail.params.load` -- reading a TOML parameter file, :func:`load_parameters`;
* :mod:`~flexrail.params.sweep` -- sweep specifications.

It imports only ``flexrail.errors`` and the standard library.  Every name below stays
importable as ``flexrail.params.<name>``.
"""

from __future__ import annotations

from flexrail.params.load import default_parameters, load_parameters
from flexrail.params.overrides import parse_override
from flexrail.params.presets import preset_path, track_spectra
from flexrail.params.schema import (DEFAULT_MEASUREMENTS, MAX_MODES, MAX_PADE_ORDER,
                                    MAX_SAMPLE_TIME, NOISE_RANGE, PERFORMANCE_OUTPUTS, Q_RANGE,
                                    R_RANGE, SIGNALS, SPEED_KMH, TRACK_SCHEMA, VEHICLE_SCHEMA,
                                    LQGSettings, Parameters, ParamSpec, TrackSpectrum,
                                    _check_vehicle, check_symbol_values, parse_axis,
                                    parse_sample_time)
from flexrail.params.sweep import (FULL_PAYLOAD_KG, MAX_SWEEP_POINTS, SWEEP_DISTRIBUTIONS,
                                   SWEEP_EXTRA_AXES, SWEEP_METHODS, Distribution, SweepSpec,
                                   check_dask_address,
                                   load_sweep_spec, sweep_point_parameters)

__all__ = [
    "preset_path",
    "ParamSpec",
    "VEHICLE_SCHEMA",
    "TRACK_SCHEMA",
    "TrackSpectrum",
    "LQGSettings",
    "Parameters",
    "SIGNALS",
    "PERFORMANCE_OUTPUTS",
    "DEFAULT_MEASUREMENTS",
    "load_parameters",
    "default_parameters",
    "track_spectra",
    "parse_override",
    "parse_sample_time",
    "parse_axis",
    "check_symbol_values",
    "SPEED_KMH",
    "FULL_PAYLOAD_KG",
    "Distribution",
    "SweepSpec",
    "load_sweep_spec",
    "sweep_point_parameters",
    "check_dask_address",
]
