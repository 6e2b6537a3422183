"""The manifest of a generated folder: which files flexrail made there, and their sha256.

A model folder (``generated/``, any ``flexrail generate --out DIR``) holds
``flexrail-manifest.json`` (format ``flexrail-manifest/1``, DESIGN.md "Writing files"):

```
{"_generated": "...", "format": "flexrail-manifest/1",
 "generator": {"version": ..., "content_hash": ...},
 "files": {"__init__.py": "<sha256 hex>", "c/flexrail_model.c": ..., ...}}
```

It is rendered with the other files and written last (:func:`flexrail.emit.write`), so a
folder whose files all match its manifest is complete and of one generation.  Before the
writer touches a file it puts a record in the manifest's place that says the folder is
incomplete and lists each file of the old and the new generation with the hashes it may
have (:func:`render_pending`); a run killed while writing leaves that record, and
:func:`verify` refuses the folder.  The manifest is also how regeneration knows which files are
flexrail's own (to remove those no longer made) without touching anything else.

Nothing here writes; this module is shared by the writer (emit) and the loader (runtime).
"""

from __future__ import annotations

import hashlib
import json
import posixpath
from dataclasses import dataclass
from typing import Any, Mapping, Protocol

from flexrail.errors import ModelError

NAME = "flexrail-manifest.json"
FORMAT = "flexrail-manifest/1"
TEMP_PREFIX = ".flexrail-tmp-"
"""Every temporary file flexrail writes starts with this (then the writer's pid)."""


class Folder(Protocol):  # pathlib.Path and importlib.resources' Traversable
    def joinpath(self, *parts: str) -> Any: ...


def sha256(data: str | bytes) -> str:
    return hashlib.sha256(data.encode("utf-8") if isinstance(data, str) else data).hexdigest()


def check_relative_path(rel: object, where: str) -> str:
    """``rel`` if it is a plain relative path inside the folder (no ``..``, not absolute)."""
    if (not isinstance(rel, str) or not rel or rel.startswith("/") or "\\" in rel
            or "\0" in rel or posixpath.normpath(rel) != rel
            or any(part in ("", ".", "..") for part in rel.split("/"))):
        raise ModelError(f"{where}: {rel!r} is not a file name inside the folder")
    return rel


def render(files: Mapping[str, str | bytes], header: str, version: str,
           content_hash: str) -> str:
    """The manifest's text for ``files`` (every other file of the folder), deterministic."""
    doc = {"_generated": header, "format": FORMAT,
           "generator": {"version": version, "content_hash": content_hash},
           "files": {rel: sha256(files[rel]) for rel in sorted(files) if rel != NAME}}
    return json.dumps(doc, indent=1) + "\n"


def render_pending(files: Mapping[str, str | bytes], old: "Manifest | None", version: str,
                   content_hash: str) -> str:
    """The record the writer puts in the manifest's place before it writes anything.

    It lists every file of the earlier generation and of this one with each sha256 the
    file may have (old or new), and says the folder is incomplete: if the writer is
    killed, loaders refuse the folder, and the next run knows every file that is
    flexrail's (so it can remove those its output no longer has).
    """
    digests: dict[str, set[str]] = {rel: set(d) for rel, d in (old.files if old else {}).items()}
    for rel in files:
        if rel != NAME:
            digests.setdefault(rel, set()).add(sha256(files[rel]))
    doc = {"format": FORMAT, "complete": False,
           "generator": {"version": version, "content_hash": content_hash},
           "files": {rel: sorted(digests[rel]) for rel in sorted(digests)}}
    return json.dumps(doc, indent=1) + "\n"


@dataclass(frozen=True)
class Manifest:
    content_hash: str
    version: str
    files: Mapping[str, tuple[str, ...]]   # relative path -> its sha256 (hex): one, or
    complete: bool = True                  # those it may have while a write is under way


def parse(text: str | bytes, where: str) -> Manifest:
    """A manifest's text, checked for shape; :class:`ModelError` naming ``where`` if not."""
    try:
        doc = json.loads(text)
    except (ValueError, UnicodeDecodeError) as exc:
        raise ModelError(f"{where}: not valid JSON ({exc})") from None
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        found = doc.get("format") if isinstance(doc, dict) else type(doc).__name__
        raise ModelError(f"{where}: format {found!r}, expected {FORMAT!r}")
    gen, files = doc.get("generator"), doc.get("files")
    if (not isinstance(gen, dict) or not isinstance(gen.get("content_hash"), str)
            or not isinstance(gen.get("version"), str)):
        raise ModelError(f"{where}: 'generator' must hold 'version' and 'content_hash'")
    if not isinstance(files, dict) or not files:
        raise ModelError(f"{where}: 'files' must be a table of file name = sha256")
    complete = doc.get("complete", True)
    if not isinstance(complete, bool):
        raise ModelError(f"{where}: 'complete' must be true or false")
    listed = {}
    for rel, digest in files.items():
        check_relative_path(rel, where)
        digests = (digest,) if isinstance(digest, str) else tuple(digest) \
            if isinstance(digest, list) and not complete else ()
        if (rel == NAME or not digests
                or not all(isinstance(d, str) and len(d) == 64 for d in digests)):
            raise ModelError(f"{where}: entry {rel!r} is not a file name with its sha256")
        listed[rel] = digests
    return Manifest(gen["content_hash"], gen["version"], listed, complete)


def verify(folder: Folder, source: str) -> Manifest:
    """The manifest of ``folder`` after checking every file it lists against its sha256.

    Raises :class:`ModelError` naming the manifest (missing, malformed) or the first file
    that is missing or differs: the folder is incomplete (a generation was interrupted),
    edited, or stale.
    """
    hint = f"regenerate it with `flexrail generate --out {source}`"
    try:
        text = folder.joinpath(NAME).read_bytes()
    except FileNotFoundError:
        raise ModelError(f"{source}: {NAME} not found: not a complete folder made by "
                         f"`flexrail generate`; {hint}") from None
    except OSError as exc:
        raise ModelError(f"{source}/{NAME}: {exc.strerror or exc}") from None
    manifest = parse(text, f"{source}/{NAME}")
    if not manifest.complete:
        raise ModelError(f"{source}: a generation into this folder did not finish (its "
                         f"{NAME} says so); {hint}")
    for rel, (digest,) in manifest.files.items():
        try:
            data = folder.joinpath(*rel.split("/")).read_bytes()
        except FileNotFoundError:
            raise ModelError(f"{source}/{rel}: missing, but listed in {NAME}; {hint}") from None
        except OSError as exc:
            raise ModelError(f"{source}/{rel}: {exc.strerror or exc}") from None
        if sha256(data) != digest:
            raise ModelError(f"{source}/{rel}: does not match {NAME} (edited, or its "
                             f"generation was interrupted); {hint}")
    return manifest
