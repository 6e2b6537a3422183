"""The shipped presets: the E6 Shinkansen parameter file and the track spectra
(``src/flexrail/presets/*.toml``), read once per process."""

from __future__ import annotations

import copy
import tomllib
from functools import lru_cache
from importlib import resources
from pathlib import Path
from typing import Any

from flexrail.errors import ParameterError
from flexrail.params.schema import _AV_UNITS, TrackSpectrum


def track_spectra() -> dict[str, TrackSpectrum]:
    """The track spectra shipped in ``presets/track_spectra.toml``, Av converted to m·rad."""
    return dict(_shipped_spectra())


@lru_cache(maxsize=1)
def _shipped_spectra() -> dict[str, TrackSpectrum]:
    # read once per process: a sweep validates thousands of parameter sets
    text = resources.files("flexrail.presets").joinpath("track_spectra.toml").read_text()
    out = {}
    for name, entry in tomllib.loads(text).items():
        scale = _AV_UNITS[entry["Av_unit"]]
        out[name] = TrackSpectrum(name, entry["source"], entry["Av"] * scale,
                                  entry["Omega_c"], entry["Omega_s"])
    return out


def _default_data() -> dict[str, Any]:
    return copy.deepcopy(_preset_data())   # the caller merges into it


@lru_cache(maxsize=1)
def _preset_data() -> dict[str, Any]:
    text = resources.files("flexrail.presets").joinpath("e6_shinkansen.toml").read_text()
    return tomllib.loads(text)


def preset_path(name: str) -> Path:
    """The parameter file of a preset shipped in ``presets/`` (``--preset NAME``), for
    :func:`flexrail.params.load_parameters`; raises :class:`ParameterError` naming the
    shipped ones."""
    folder = resources.files("flexrail.presets")
    shipped = sorted(f.name[:-len(".toml")] for f in folder.iterdir()
                     if f.name.endswith(".toml") and f.name != "track_spectra.toml")
    if name not in shipped:
        raise ParameterError("--preset", name, f"must be one of {', '.join(shipped)}")
    return Path(str(folder.joinpath(f"{name}.toml")))
