"""The manifest of a model folder (flexrail.manifest): every file is checked, not the last.

The files are taken from the folder itself (every file in it but the manifest), not from
the manifest's own list, so a manifest or a verification that left a file out shows too.
Each file is edited in turn, by one byte in its middle (the size unchanged) and by one
byte appended, in a fresh copy of ``generated/``; each edit must be refused by the loader
(:func:`flexrail.runtime.model.load_model`) in a :class:`ModelError` that names that file.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from flexrail import manifest
from flexrail.errors import ModelError
from flexrail.runtime.model import load_model

ROOT = Path(__file__).resolve().parents[1]
GENERATED = ROOT / "generated"
FILES = sorted(str(p.relative_to(GENERATED)).replace("\\", "/")
               for p in GENERATED.rglob("*")
               if p.is_file() and "__pycache__" not in p.parts and p.name != manifest.NAME)


def _copy(tmp_path: Path) -> Path:
    folder = tmp_path / "model"
    shutil.copytree(GENERATED, folder, ignore=shutil.ignore_patterns("__pycache__"))
    return folder


def _flip_middle_byte(data: bytes) -> bytes:
    i = len(data) // 2
    return data[:i] + bytes([data[i] ^ 0x01]) + data[i + 1:]


def test_the_folder_holds_the_files_the_manifest_lists_and_the_unedited_copy_loads(tmp_path):
    folder = _copy(tmp_path)
    listed = manifest.verify(folder, str(folder))
    assert sorted(listed.files) == FILES
    assert len(FILES) >= 10 and "model.json" in FILES and "c/flexrail_model.h" in FILES
    load_model(folder)


@pytest.mark.parametrize("edit", [_flip_middle_byte, lambda data: data + b"\n"],
                         ids=["one-byte-changed", "one-byte-appended"])
@pytest.mark.parametrize("rel", FILES)
def test_an_edit_to_any_one_file_is_refused_naming_that_file(tmp_path, rel, edit):
    folder = _copy(tmp_path)
    path = folder / rel
    path.write_bytes(edit(path.read_bytes()))
    with pytest.raises(ModelError) as refused:
        load_model(folder)
    assert f"{folder}/{rel}: does not match {manifest.NAME}" in str(refused.value)


@pytest.mark.parametrize("rel", FILES)
def test_a_missing_file_is_refused_naming_that_file(tmp_path, rel):
    folder = _copy(tmp_path)
    (folder / rel).unlink()
    with pytest.raises(ModelError) as refused:
        load_model(folder)
    assert f"{folder}/{rel}: missing" in str(refused.value)
