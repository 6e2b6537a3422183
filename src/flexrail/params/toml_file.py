"""TOML text to a table, within limits: numbers that fit a float, structures of sane depth.

``tomllib`` meets a 5000-digit integer with Python's integer-string limit (a bare
ValueError), arrays nested 100 000 deep with a RecursionError, and ``1e400`` with an
infinity nobody wrote.  Before parsing, one scan of the text (strings and comments
skipped) finds a number longer than :data:`MAX_NUMBER_CHARS` characters, a float literal
beyond the float range, or arrays and inline tables nested deeper than
:data:`MAX_DEPTH`, and names the key it belongs to (``table.key``).  Parameter files
(:mod:`flexrail.params.load`) and sweep specs (:mod:`flexrail.params.sweep`) both read
through :func:`loads_limited`.
"""

from __future__ import annotations

import math
import re
import tomllib
from typing import Any

from flexrail.errors import ParameterError

__all__ = ["MAX_NUMBER_CHARS", "MAX_DEPTH", "loads_limited"]

MAX_NUMBER_CHARS = 100     # a float has 17 significant digits; 100 characters is generous
MAX_DEPTH = 16             # arrays and inline tables inside one another (a matrix is 2)
_NUMBER = re.compile(r"[+-]?(\d[\d_]*(\.[\d_]*)?([eE][+-]?[\d_]+)?|\.\d[\d_]*)")
_TOKEN = re.compile(r"[A-Za-z0-9_.+\-:]+")


def _excerpt(token: str) -> str:
    return token if len(token) <= 24 else f"{token[:12]}…{token[-6:]} ({len(token)} characters)"


def _scan(text: str) -> tuple[str, str, str] | None:
    """(key, offending text, what is wrong) of the first number or nesting beyond the
    limits, or None.  A light tokenizer: enough to skip strings, comments and keys."""
    i, n = 0, len(text)
    table = ""                 # the current [table] or [[array of tables]]
    key = ""                   # the key of the statement being read
    depth = 0                  # brackets and braces open inside a value
    in_value = False           # after '=' of a top-level statement
    while i < n:
        ch = text[i]
        if ch == "#":
            j = text.find("\n", i)
            i = n if j < 0 else j
            continue
        if ch in "\"'":
            triple = text.startswith(ch * 3, i)
            end = ch * 3 if triple else ch
            j = i + len(end)
            while j < n:
                if ch == '"' and text[j] == "\\":
                    j += 2
                    continue
                if text.startswith(end, j):
                    break
                if not triple and text[j] == "\n":
                    break
                j += 1
            if not in_value and depth == 0:
                key += text[i:j + len(end)]
            i = j + len(end)
            continue
        if ch == "\n" and depth == 0:
            in_value, key = False, ""
            i += 1
            continue
        if not in_value and depth == 0:
            if ch == "[" and not key.strip():      # a table header
                j = text.find("\n", i)
                line = text[i:n if j < 0 else j].split("#", 1)[0].strip()
                table = line.strip("[]").strip()
                i = n if j < 0 else j
                continue
            if ch == "=":
                in_value = True
                i += 1
                continue
            key += ch
            i += 1
            continue
        where = ".".join(p for p in (table, key.strip().replace('"', "").replace(
            " ", "")) if p)
        if ch in "[{":
            depth += 1
            if depth > MAX_DEPTH:
                return where, ch * 3 + "…", (f"arrays and inline tables nested deeper than "
                                              f"{MAX_DEPTH} levels")
            i += 1
            continue
        if ch in "]}":
            depth = max(depth - 1, 0)
            i += 1
            continue
        m = _TOKEN.match(text, i)
        if m is None:
            i += 1
            continue
        token = m.group(0)
        rest = text[m.end():m.end() + 200].lstrip(" \t")
        if depth and rest.startswith("="):     # a key inside an inline table
            i = m.end()
            continue
        if _NUMBER.fullmatch(token):
            if len(token) > MAX_NUMBER_CHARS:
                return where, _excerpt(token), (f"a number longer than {MAX_NUMBER_CHARS} "
                                                f"characters")
            if any(c in token for c in ".eE") and not math.isfinite(
                    float(token.replace("_", ""))):
                return where, _excerpt(token), ("beyond the range of a float (about "
                                                "1.8e308); write inf if infinity is meant")
        elif len(token) > MAX_NUMBER_CHARS and token[:1] in "+-0123456789":
            return where, _excerpt(token), f"a value longer than {MAX_NUMBER_CHARS} characters"
        i = m.end()
    return None


def loads_limited(text: str, source: str) -> dict[str, Any]:
    """``tomllib.loads(text)``, after the scan; a fault is a ParameterError naming the key
    (and ``source``, the file).  A syntax error is left to the caller's handler of
    :class:`tomllib.TOMLDecodeError`."""
    found = _scan(text)
    if found is not None:
        key, value, problem = found
        raise ParameterError(f"{key or '(top level)'} (in {source})", value, problem)
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError:
        raise
    except (ValueError, RecursionError, MemoryError) as exc:   # what the scan did not see
        raise ParameterError(f"(in {source})", type(exc).__name__,
                             f"the TOML parser gave up: {str(exc).splitlines()[0][:200]}"
                             ) from None
