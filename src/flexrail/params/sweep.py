"""Sweep specifications: ``flexrail sweep SPEC.toml`` parsed and validated, and the parameter
set of one sweep point."""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any, Mapping

from flexrail.errors import ParameterError
from flexrail.params.load import load_parameters
from flexrail.params.presets import track_spectra
from flexrail.params.toml_file import loads_limited
from flexrail.params.schema import (VEHICLE_SCHEMA, _TRACK, _VEHICLE, Parameters, _check_int)

# `flexrail sweep SPEC.toml` (README, "Operating envelope"): a grid of axes, optional Monte
# Carlo on top of it, and what to compute at each point.  Parsed and validated here, as
# every other parameter input; the runtime (flexrail.runtime.sweep.point) plans and evaluates.

# A full car's payload: 60 seated passengers at 80 kg each (an assumption: an E6 ordinary
# car seats about 60; 80 kg is a passenger with hand luggage).  It is spread evenly along
# the body, so it adds dM to Mb and the inertia of a uniform rod, dM L^2 / 12, to Ib.
FULL_PAYLOAD_KG = 60 * 80.0
SWEEP_EXTRA_AXES: dict[str, str] = {
    "payload": "passenger load as a fraction of a full car (0 empty .. 1 full, "
               f"{FULL_PAYLOAD_KG:g} kg spread along the body)",
    "actuator_bandwidth_hz": "first-order lag on each actuator force, corner frequency (Hz; "
                             "inf = ideal)",
}
_SWEEP_RANGES: dict[str, tuple[float, float, bool]] = {   # low, high, low inclusive
    "payload": (0.0, 2.0, True),
    "actuator_bandwidth_hz": (0.0, math.inf, False),      # inf: ideal actuators
    "speed_kmh": (0.0, 1000.0, False),
}
SWEEP_METHODS = ("lhs", "iid")
SWEEP_DISTRIBUTIONS = ("uniform", "normal", "lognormal")
MAX_SWEEP_POINTS = 10_000_000


@dataclass(frozen=True)
class Distribution:
    """One random parameter: ``uniform [low, high]``, ``normal [mean, std]`` or
    ``lognormal [median, sigma of ln]``, truncated to the parameter's allowed range."""

    name: str
    kind: str
    args: tuple[float, float]
    low: float
    high: float


@dataclass(frozen=True)
class SweepSpec:
    """A validated sweep specification (TOML), see :func:`load_sweep_spec`."""

    source: str
    base: str | None                       # None: the built-in preset; else a parameter file
    axes: tuple[tuple[str, tuple[Any, ...]], ...]
    n_random: int
    seed: int | None
    method: str
    distributions: tuple[Distribution, ...]
    passive: bool
    fixed: str | None                      # "default", a controller file, or None
    redesigned: bool
    map_axes: tuple[str, ...]
    document: Mapping[str, Any]            # the canonical spec (JSON-safe), as hashed

    @property
    def names(self) -> tuple[str, ...]:
        """Every swept name, axes first, in the order of the results' columns."""
        return tuple(n for n, _ in self.axes) + tuple(d.name for d in self.distributions)

    @property
    def n_grid(self) -> int:
        n = 1
        for _, values in self.axes:
            n *= len(values)
        return n

    @property
    def n_points(self) -> int:
        return self.n_grid * max(1, self.n_random)

    @property
    def hash(self) -> str:
        import hashlib
        import json
        text = json.dumps(self.document, sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()[:16]


def _sweep_range(name: str) -> tuple[float, float, bool]:
    if name in _SWEEP_RANGES:
        return _SWEEP_RANGES[name]
    spec = _VEHICLE.get(name) or _TRACK.get(name)
    return spec.low, spec.high, False


def _sweep_allowed(name: str) -> str:
    low, high, incl = _sweep_range(name)
    lo = f"[{low:g}" if incl else f"({low:g}"
    if name == "actuator_bandwidth_hz":
        return f"must be a number in {lo}, inf] (inf: ideal actuators)"
    hi = "inf)" if math.isinf(high) else f"{high:g}]"
    return f"must be a finite number in {lo}, {hi}"


def _sweep_number(name: str, value: Any, where: str) -> float:
    low, high, incl = _sweep_range(name)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParameterError(where, value, _sweep_allowed(name))
    v = float(value)
    finite = math.isfinite(v) or (v == math.inf and high == math.inf)
    if not finite or not ((low <= v) if incl else (low < v)) or v > high:
        raise ParameterError(where, value, _sweep_allowed(name))
    return v


def _sweepable() -> list[str]:
    return ([s.name for s in VEHICLE_SCHEMA] + ["speed_kmh", "spectrum", "Av", "Omega_c",
            "Omega_s"] + list(SWEEP_EXTRA_AXES))


def _check_sweep_name(name: str, where: str, value: Any) -> None:
    if name not in _sweepable():
        raise ParameterError(where, value, f"unknown parameter; a sweep can vary "
                             f"{', '.join(_sweepable())}")


def _base_value(base: Parameters, name: str) -> float:
    if name in base.vehicle:
        return base.vehicle[name]
    if name == "speed_kmh":
        return base.speed_kmh
    if name in ("Av", "Omega_c", "Omega_s"):
        return getattr(base.spectrum, name)
    raise ParameterError(f"axes.{name}", "relative", "a relative axis needs a base value; "
                         f"{name} has none (give its values)")


def _axis(name: str, raw: Any, base: Parameters) -> tuple[Any, ...]:
    where = f"axes.{name}"
    _check_sweep_name(name, where, raw)
    if name == "spectrum":
        spectra = track_spectra()
        if not isinstance(raw, list) or not raw:
            raise ParameterError(where, raw, "must be a non-empty list of track spectra "
                                 f"({', '.join(spectra)})")
        for v in raw:
            if v not in spectra:
                raise ParameterError(where, v, f"must be one of {', '.join(spectra)}")
        values: tuple[Any, ...] = tuple(raw)
    elif isinstance(raw, list):
        if not raw:
            raise ParameterError(where, raw, "an axis needs at least one value")
        values = tuple(_sweep_number(name, v, where) for v in raw)
    elif isinstance(raw, Mapping):
        keys = set(raw)
        kinds = keys & {"range", "relative"}
        if len(kinds) != 1 or keys != kinds | {"n"}:
            raise ParameterError(where, dict(raw), "must be a list of values, "
                                 "{range = [low, high], n = N} or {relative = [low, high], "
                                 "n = N} (factors of the base value)")
        kind = kinds.pop()
        n = _check_int(f"{where}.n", raw["n"], 1, 100_000)
        ends = raw[kind]
        if (not isinstance(ends, list) or len(ends) != 2
                or any(isinstance(e, bool) or not isinstance(e, (int, float)) or
                       not math.isfinite(e) for e in ends)):
            raise ParameterError(f"{where}.{kind}", ends, "must be two finite numbers")
        a, b = (float(e) for e in ends)
        if kind == "relative":
            ref = _base_value(base, name)
            a, b = a * ref, b * ref
        if n == 1 and a != b:
            raise ParameterError(f"{where}.n", n, "must be >= 2 for a range with two ends")
        values = tuple(a + (b - a) * i / (n - 1) if n > 1 else a for i in range(n))
        values = tuple(_sweep_number(name, v, where) for v in values)
    else:
        raise ParameterError(where, raw, "must be a list of values or {range = [low, high], "
                             "n = N}")
    if len(set(values)) != len(values):
        raise ParameterError(where, list(values), "must not repeat a value")
    return values


def _distribution(name: str, raw: Any) -> Distribution:
    where = f"random.{name}"
    _check_sweep_name(name, where, raw)
    if name == "spectrum":
        raise ParameterError(where, raw, "the track spectrum is a list axis, not random")
    if not isinstance(raw, Mapping) or len(raw) != 1 or next(iter(raw)) not in \
            SWEEP_DISTRIBUTIONS:
        raise ParameterError(where, raw, "must be one of {uniform = [low, high]}, "
                             "{normal = [mean, std]}, {lognormal = [median, sigma_ln]}")
    kind, args = next(iter(raw.items()))
    if (not isinstance(args, list) or len(args) != 2
            or any(isinstance(a, bool) or not isinstance(a, (int, float)) or
                   not math.isfinite(a) for a in args)):
        raise ParameterError(f"{where}.{kind}", args, "must be two finite numbers")
    a, b = (float(x) for x in args)
    low, high, _ = _sweep_range(name)
    if kind == "uniform":
        _sweep_number(name, a, f"{where}.uniform[0]")
        _sweep_number(name, b, f"{where}.uniform[1]")
        if not a < b:
            raise ParameterError(f"{where}.uniform", args, "must be [low, high] with low < high")
        low, high = a, b
    elif kind == "normal":
        _sweep_number(name, a, f"{where}.normal[0]")
        if not b > 0:
            raise ParameterError(f"{where}.normal[1]", b, "the standard deviation must be > 0")
    else:
        _sweep_number(name, a, f"{where}.lognormal[0]")
        if not a > 0:
            raise ParameterError(f"{where}.lognormal[0]", a, "the median must be > 0")
        if not b > 0:
            raise ParameterError(f"{where}.lognormal[1]", b, "sigma (of ln) must be > 0")
    high = min(high, 1e300)
    return Distribution(name, kind, (a, b), low, high)


def _read_spec(path: Path) -> dict[str, Any]:
    try:
        return loads_limited(path.read_text(encoding="utf-8"), str(path))
    except (FileNotFoundError, IsADirectoryError, PermissionError, UnicodeDecodeError) as exc:
        raise ParameterError("SPEC", str(path), f"must be a readable UTF-8 TOML file "
                             f"({type(exc).__name__})") from None
    except tomllib.TOMLDecodeError as exc:
        raise ParameterError("SPEC", str(path), f"is not valid TOML ({exc})") from None


def _file_digest(path: Path, name: str) -> str:
    import hashlib
    try:
        return hashlib.sha256(path.read_bytes()).hexdigest()[:16]
    except OSError as exc:
        raise ParameterError(name, str(path), f"must be a readable file "
                             f"({exc.strerror or type(exc).__name__})") from None


def load_sweep_spec(path: str | Path) -> SweepSpec:
    """Load and validate a sweep specification; raises ParameterError naming the entry.

    ``path`` is a file, or the name of a spec shipped in ``presets/sweeps/``.  Tables:
    ``base`` (``"e6_shinkansen"`` or a parameter file, relative to the spec),
    ``[axes]`` (the grid: each a list, ``{range = [a, b], n = N}`` or
    ``{relative = [a, b], n = N}``), ``[random]`` (``n``, ``seed``, ``method`` = lhs | iid,
    one distribution per parameter), ``[compute]`` (``passive``, ``fixed`` = "default",
    false or a ``flexrail-controller/1`` file, ``redesigned``) and ``[figures]``
    (``map = [x, y]``, the axes of the feasibility map).  Every point's parameter set is
    checked by :func:`sweep_point_parameters` before any work (the runtime does that).
    """
    p = Path(path)
    if not p.exists() and p.suffix == "" and p.name == str(path):
        # a shipped spec by name (presets/sweeps/<name>.toml), e.g. `flexrail sweep robustness`
        shipped = resources.files("flexrail.presets").joinpath("sweeps", f"{p.name}.toml")
        if shipped.is_file():
            p = Path(str(shipped))
    data = _read_spec(p)
    known = {"base", "axes", "random", "compute", "figures"}
    for key in data:
        if key not in known:
            raise ParameterError(key, data[key], f"unknown sweep table; known: "
                                 f"{', '.join(sorted(known))}")
    base = data.get("base", "e6_shinkansen")
    if not isinstance(base, str) or not base:
        raise ParameterError("base", base, "must be 'e6_shinkansen' or a parameter file")
    base_path: str | None = None
    base_digest = "e6_shinkansen"
    if base != "e6_shinkansen":
        bp = Path(base) if Path(base).is_absolute() else p.parent / base
        if not bp.is_file():
            raise ParameterError("base", base, "must be 'e6_shinkansen' or an existing "
                                 f"parameter file (looked for {bp})")
        base_path, base_digest = str(bp), _file_digest(bp, "base")
    base_params = load_parameters(base_path)
    axes_in = data.get("axes", {})
    if not isinstance(axes_in, Mapping):
        raise ParameterError("axes", axes_in, "must be a table of name = values")
    axes = tuple((name, _axis(name, raw, base_params)) for name, raw in axes_in.items())
    rnd = data.get("random", {})
    if not isinstance(rnd, Mapping):
        raise ParameterError("random", rnd, "must be a table")
    n_random, seed, method, dists = 0, None, "lhs", ()
    if rnd:
        n_random = _check_int("random.n", rnd.get("n"), 1, MAX_SWEEP_POINTS)
        if "seed" not in rnd:
            raise ParameterError("random.seed", None, "missing: Monte Carlo needs a seed "
                                 "(an integer >= 0) so that the sweep can be repeated")
        seed = _check_int("random.seed", rnd["seed"], 0, 2**63 - 1)
        method = rnd.get("method", "lhs")
        if method not in SWEEP_METHODS:
            raise ParameterError("random.method", method, f"must be one of "
                                 f"{', '.join(SWEEP_METHODS)}")
        dists = tuple(_distribution(k, v) for k, v in rnd.items()
                      if k not in ("n", "seed", "method"))
        if not dists:
            raise ParameterError("random", dict(rnd), "names no random parameter")
        for d in dists:
            if d.name in axes_in:
                raise ParameterError(f"random.{d.name}", d.kind, "is already an axis")
    comp = data.get("compute", {})
    if not isinstance(comp, Mapping):
        raise ParameterError("compute", comp, "must be a table")
    for key in comp:
        if key not in ("passive", "fixed", "redesigned"):
            raise ParameterError(f"compute.{key}", comp[key], "unknown; known: passive, "
                                 "fixed, redesigned")
    flags = {}
    for key, default in (("passive", True), ("redesigned", False)):
        flags[key] = comp.get(key, default)
        if not isinstance(flags[key], bool):
            raise ParameterError(f"compute.{key}", flags[key], "must be true or false")
    fixed = comp.get("fixed", "default")
    fixed_digest: str | None = None
    if fixed is False:
        fixed = None
    elif fixed != "default":
        if not isinstance(fixed, str) or not fixed:
            raise ParameterError("compute.fixed", fixed, "must be \"default\", false or the "
                                 "path of a flexrail-controller/1 JSON file")
        fp = Path(fixed) if Path(fixed).is_absolute() else p.parent / fixed
        fixed_digest = _file_digest(fp, "compute.fixed")
        fixed = str(fp)
    if not (flags["passive"] or fixed or flags["redesigned"]):
        raise ParameterError("compute", dict(comp), "computes nothing: set passive, fixed "
                             "or redesigned")
    figs = data.get("figures", {})
    if not isinstance(figs, Mapping) or set(figs) - {"map"}:
        raise ParameterError("figures", figs, "must be a table with map = [x, y]")
    names = [n for n, _ in axes]
    map_axes = figs.get("map")
    if map_axes is None:
        map_axes = [n for n, v in axes if len(v) > 1][:2]
        map_axes = map_axes if len(map_axes) == 2 else []
    if (not isinstance(map_axes, list) or len(map_axes) not in (0, 2)
            or any(m not in names for m in map_axes) or len(set(map_axes)) != len(map_axes)):
        raise ParameterError("figures.map", map_axes, f"must be two different axes of "
                             f"[axes] ({', '.join(names)})")
    n_points = max(1, n_random) * math.prod(len(v) for _, v in axes)
    if n_points > MAX_SWEEP_POINTS:
        raise ParameterError("axes", n_points, f"a sweep of at most {MAX_SWEEP_POINTS} points")
    document = {
        "base": base, "base_digest": base_digest,
        # JSON has no infinity: an ideal actuator bandwidth is written "inf"
        "axes": {n: [x if not (isinstance(x, float) and math.isinf(x)) else "inf" for x in v]
                 for n, v in axes},
        "random": ({"n": n_random, "seed": seed, "method": method,
                    "distributions": {d.name: {d.kind: list(d.args)} for d in dists}}
                   if n_random else None),
        "compute": {"passive": flags["passive"], "fixed": "default" if fixed == "default"
                    else (None if fixed is None else fixed_digest),
                    "redesigned": flags["redesigned"]},
        "figures": {"map": list(map_axes)},
    }
    return SweepSpec(str(p), base_path, axes, n_random, seed, method, dists,
                     flags["passive"], fixed, flags["redesigned"], tuple(map_axes), document)


_DASK_SCHEMES = ("tcp", "tls")


def check_dask_address(address: str) -> str:
    """``--dask``: ``local``, ``HOST:PORT`` or ``tcp://HOST:PORT`` (``tls://`` too, where
    Dask's configuration holds the TLS settings: the engine checks that); else one line."""
    import re
    allowed = ("must be 'local', HOST:PORT or tcp://HOST:PORT (tls://HOST:PORT with Dask's "
               "TLS settings configured)")
    if address == "local":
        return address
    m = re.fullmatch(r"(?:([A-Za-z][A-Za-z0-9+.-]*)://)?([^\s/:]+|\[[0-9A-Fa-f:.]+\])"
                     r"(?::(\d{1,5}))?/?", address)
    if m is None:
        raise ParameterError("--dask", address, allowed)
    scheme = (m.group(1) or "tcp").lower()
    if scheme not in _DASK_SCHEMES:
        raise ParameterError("--dask", address, f"the scheme {scheme}:// is not one flexrail "
                             f"can use; {allowed}")
    if m.group(3) is not None and not 0 < int(m.group(3)) < 65536:
        raise ParameterError("--dask", address, f"the port must be in 1..65535; {allowed}")
    return address


def sweep_point_parameters(spec: SweepSpec, point: Mapping[str, Any]) -> Parameters:
    """The parameter set of one sweep point (``payload`` applied, the actuator bandwidth
    left to the runtime): the base, then each swept value as a ``NAME=VALUE`` override."""
    overrides = [f"{k}={v!r}" if not isinstance(v, str) else f"{k}={v}"
                 for k, v in point.items() if k not in SWEEP_EXTRA_AXES]
    params = load_parameters(spec.base, overrides)
    payload = point.get("payload", 0.0)
    if payload:
        dM = float(payload) * FULL_PAYLOAD_KG
        v = params.vehicle
        params = load_parameters(spec.base, overrides + [
            f"Mb={v['Mb'] + dM!r}", f"Ib={v['Ib'] + dM * v['L'] ** 2 / 12.0!r}"])
    return params
