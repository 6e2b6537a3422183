"""Reading a parameter set: a TOML file (each fault to read it one line naming the file),
merged over the built-in preset, then the ``--set`` overrides, then validation."""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any, Iterable, Mapping

from flexrail.errors import FileError, ParameterError
from flexrail.params.overrides import _apply_overrides
from flexrail.params.presets import _default_data
from flexrail.params.schema import Parameters, _table
from flexrail.params.toml_file import loads_limited
from flexrail.params.validate import _validate


def _merge(base: Mapping[str, Any], top: Mapping[str, Any]) -> dict[str, Any]:
    """``top`` over ``base``, tables merged recursively (so [lqg.Q] keeps other weights)."""
    out = dict(base)
    for key, value in top.items():
        if isinstance(value, Mapping) and isinstance(out.get(key), Mapping):
            out[key] = _merge(out[key], value)
        else:
            out[key] = value
    return out


def _read_toml(path: Path) -> dict[str, Any]:
    """A parameter file: any fault to read it is one line naming it (``--params``)."""
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise ParameterError("--params", str(path), "file not found") from None
    except IsADirectoryError:
        raise ParameterError("--params", str(path), "is a folder, not a TOML file") from None
    except OSError as exc:
        raise FileError(f"--params {path}", exc.strerror or str(exc)) from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ParameterError("--params", str(path), f"is not UTF-8 text (byte {exc.start}: "
                             f"{data[exc.start:exc.start + 1]!r})") from None
    try:
        return loads_limited(text, str(path))
    except tomllib.TOMLDecodeError as exc:
        raise ParameterError("--params", str(path), f"is not valid TOML ({exc})") from None


def load_parameters(path: str | Path | None = None, overrides: Iterable[str] = (),
                    modes: int | None = None) -> Parameters:
    """Load and validate a parameter set.

    Without ``path`` the built-in E6 preset is used.  A TOML file given by ``path``
    describes the vehicle (``[vehicle]``, all of Table II) and the operating point
    (``[operation]``) completely, unless it says ``base = "e6_shinkansen"``, in which case
    its entries replace the preset's.  ``[track]``, ``[model]`` and ``[lqg]`` default to
    DESIGN's operating point.  Then each ``NAME=VALUE`` override applies, then ``modes``
    (the ``--modes`` option).  Raises :class:`flexrail.errors.ParameterError` naming the
    parameter, its value and what is allowed.
    """
    data = _default_data()
    if path is not None:
        user = _read_toml(Path(path))
        known = {"name", "source", "base", "vehicle", "operation", "track", "model", "lqg",
                 "actuator"}
        for key in user:
            if key not in known:
                raise ParameterError(key, user[key],
                                     f"unknown table; known: {', '.join(sorted(known))}")
        for key in ("name", "source", "base"):
            if key in user and not isinstance(user[key], str):
                raise ParameterError(key, user[key], "must be a string")
        for key in ("vehicle", "operation", "track", "model", "lqg", "actuator"):
            if key in user:
                _table(key, user[key])
        base = user.get("base")
        if base is None:
            # a file without `base` describes its vehicle and operating point completely;
            # track, model and LQG settings default to the preset's
            data = {"vehicle": {}, "operation": {}, "track": data["track"],
                    "model": data["model"], "lqg": data["lqg"],
                    "actuator": data.get("actuator", {})}
        elif base != "e6_shinkansen":
            raise ParameterError("base", base, "must be 'e6_shinkansen' (the built-in preset)")
        for key, value in user.items():
            if key == "base":
                continue
            if isinstance(value, dict) and isinstance(data.get(key), dict):
                if key == "track" and "spectrum" in value:
                    data[key] = {}
                data[key] = _merge(data[key], value)
            else:
                data[key] = value
    _apply_overrides(data, overrides)
    if modes is not None:
        data.setdefault("model", {})["modes"] = modes
    return _validate(data)


def default_parameters() -> Parameters:
    """The paper's E6 Shinkansen at DESIGN's default operating point."""
    return load_parameters()
