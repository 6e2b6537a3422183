"""The Jinja2 environment of the emitters: templates are files, undefined names fail."""

from __future__ import annotations

from functools import lru_cache

import jinja2


@lru_cache(maxsize=None)
def environment() -> jinja2.Environment:
    env = jinja2.Environment(
        loader=jinja2.PackageLoader("flexrail.emit", "templates"),
        undefined=jinja2.StrictUndefined, keep_trailing_newline=True,
        trim_blocks=False, lstrip_blocks=False, autoescape=False)
    env.filters["pyfloat"] = _pyfloat
    return env


def _pyfloat(value) -> str:
    """A float as Python reads it back exactly (``repr``)."""
    return repr(float(value))


def render_template(name: str, **context) -> str:
    return environment().get_template(name).render(**context)
