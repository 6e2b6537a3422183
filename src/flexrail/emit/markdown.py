"""Target ``generated/derivation.md``: every derived equation in LaTeX, paper numbering."""

from __future__ import annotations

from typing import Mapping

from flexrail.emit.templating import header, render_template


def render(ctx: Mapping) -> dict[str, str]:
    return {"derivation.md": render_template("derivation.md.j2", header=header(ctx), **ctx)}
