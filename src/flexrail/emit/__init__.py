"""Emitters: one module per target; pure ``render(context)`` kept apart from ``write()``.

``render_all(ir)`` returns ``{relative_path: text}`` for every target, the folder's
manifest included; :func:`write` (in :mod:`flexrail.emit.writer`) is the only function in
flexrail that puts files on disk (generated code, the controller, and the figures and
results file of ``flexrail run``).
"""

from __future__ import annotations

from typing import Mapping

from flexrail.emit.templating import header
from flexrail.emit.writer import check_output_file, check_output_folder, write, write_file
from flexrail.ir import ModelIR

__all__ = ["header", "render_all", "write", "write_file", "check_output_file",
           "check_output_folder"]


def render_all(ir: ModelIR, controller: Mapping | None = None,
               c_prefix: str = "flexrail") -> dict[str, str]:
    """Render every target for a model: ``{relative path: text}``, nothing written.

    The folder's manifest (:mod:`flexrail.manifest`: each file's sha256 and the content
    hash) is one of the files; :func:`write` writes it last.

    ``controller`` is the JSON-safe context of a discrete LQG controller designed for this
    model (:func:`flexrail.runtime.control.export.controller_context`; the CLI designs it).
    With it, ``c/`` also holds ``flexrail_lqg.{h,c}``, the build files compile them into
    the library and the example runs the controlled vehicle too; without it ``c/`` holds
    the model and the passive example only.  ``c_prefix`` starts every exported C name
    and C file name (:func:`flexrail.emit.c.c_prefix`).
    """
    from flexrail.emit import c, c_controller, json, markdown, python
    ctx = ir.to_context()
    files: dict[str, str] = {}
    for module in (json, python, markdown):
        files.update(module.render(ctx))
    if controller is not None and controller["content_hash"] != ctx["content_hash"]:
        from flexrail.errors import FlexrailError
        raise FlexrailError(f"the LQG controller {controller['design_hash']} was designed for "
                            f"the model {controller['content_hash']}, not for "
                            f"{ctx['content_hash']}")
    files.update(c.render(ctx, controller, c_prefix))
    if controller is not None:
        files.update(c_controller.render(controller, c_prefix))
    from flexrail import manifest
    files[manifest.NAME] = manifest.render(files, header(ctx), ctx["version"],
                                           ctx["content_hash"])
    return dict(sorted(files.items()))


