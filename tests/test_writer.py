"""emit.write and write_file: each file atomic, nothing else touched, the manifest last.

DESIGN.md "Writing files".  The checks are against the file system itself (bytes, inode
numbers, modes, what a directory lists), never against the writer's own bookkeeping.
"""

from __future__ import annotations

import errno
import hashlib
import json
import os
import stat
from pathlib import Path

import pytest

from flexrail import manifest
from flexrail.emit import write, write_file
from flexrail.errors import FileError, ModelError

from conftest import sibling_with_links


def snapshot(folder: Path) -> dict[str, tuple]:
    """Everything about a folder's entries that a writer could disturb (no atime)."""
    out = {}
    for p in sorted(folder.rglob("*")):
        st = os.lstat(p)
        kind = stat.S_IFMT(st.st_mode)
        data = (os.readlink(p) if stat.S_ISLNK(st.st_mode) else
                hashlib.sha256(p.read_bytes()).hexdigest() if stat.S_ISREG(st.st_mode) else "")
        out[str(p.relative_to(folder))] = (kind, st.st_ino, st.st_nlink,
                                           stat.S_IMODE(st.st_mode), data)
    return out


def model_files(n: int, tag: str = "") -> dict[str, str]:
    """A small model-like output with a manifest (what render_all gives, in miniature)."""
    files = {f"f{i}.txt": f"file {i} {tag}\n" for i in range(n)}
    files["c/x.c"] = f"int x; /* {tag} */\n"
    files[manifest.NAME] = manifest.render(files, "header", "0", f"hash{tag}")
    return files




def test_files_are_replaced_in_place_and_other_entries_untouched(tmp_path):
    out = tmp_path / "gen"
    write(model_files(3, "a"), out)
    (out / "mine.txt").write_text("user file")
    os.symlink("f0.txt", out / "mylink")
    os.mkfifo(out / "myfifo")
    sib = sibling_with_links(tmp_path)
    before_sib, before_mine = snapshot(sib), snapshot(out)
    ino_folder = os.stat(out).st_ino
    write(model_files(3, "b"), out)
    assert os.stat(out).st_ino == ino_folder                   # the folder itself stays
    assert snapshot(sib) == before_sib
    after = snapshot(out)
    for name in ("mine.txt", "mylink", "myfifo"):
        assert after[name] == before_mine[name]
    assert (out / "f1.txt").read_text() == "file 1 b\n"
    assert sorted(os.listdir(tmp_path)) == ["gen", "sibling"]   # no staging folder
    assert not [p for p in out.rglob(manifest.TEMP_PREFIX + "*")]


def test_an_unchanged_file_is_not_rewritten_and_a_changed_one_keeps_its_mode(tmp_path):
    out = tmp_path / "gen"
    write(model_files(2, "a"), out)
    os.chmod(out / "f0.txt", 0o640)
    ino = os.stat(out / "f1.txt").st_ino
    files = model_files(2, "a")
    files["f0.txt"] = "changed\n"
    write(files, out)
    assert os.stat(out / "f1.txt").st_ino == ino
    assert stat.S_IMODE(os.stat(out / "f0.txt").st_mode) == 0o640
    assert (out / "f0.txt").read_text() == "changed\n"


def test_a_streamed_file_is_written_as_its_chunks_come_and_kept_if_unchanged(tmp_path):
    """A table too big to hold (a sweep's results.csv) comes as chunks: the same bytes
    as whole, the same file kept when nothing changed, and a producer that fails half way
    leaves the old file and no temporary."""
    chunks = [f"row {i}\n" for i in range(5000)]
    write({"t.csv": iter(chunks), "b.bin": (bytes([i]) * 3 for i in range(4))}, tmp_path)
    assert (tmp_path / "t.csv").read_text() == "".join(chunks)
    assert (tmp_path / "b.bin").read_bytes() == b"\0\0\0\1\1\1\2\2\2\3\3\3"
    before = os.stat(tmp_path / "t.csv")
    write({"t.csv": iter(chunks)}, tmp_path)
    after = os.stat(tmp_path / "t.csv")
    assert (after.st_ino, after.st_mtime_ns) == (before.st_ino, before.st_mtime_ns)

    def failing():
        yield "new first row\n"
        raise RuntimeError("the producer failed")
    with pytest.raises(RuntimeError):
        write({"t.csv": failing()}, tmp_path)
    assert (tmp_path / "t.csv").read_text() == "".join(chunks)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["b.bin", "t.csv"]
    with pytest.raises(TypeError):           # a model folder is written whole
        write({**model_files(1), "s.txt": iter(["x"])}, tmp_path / "m")


def test_new_files_get_the_umask_mode(tmp_path):
    mask = os.umask(0o027)
    try:
        write_file(tmp_path / "r.json", "{}\n")
        write({"a.png": b"\x89PNG"}, tmp_path / "fig")
    finally:
        os.umask(mask)
    assert stat.S_IMODE(os.stat(tmp_path / "r.json").st_mode) == 0o640
    assert stat.S_IMODE(os.stat(tmp_path / "fig" / "a.png").st_mode) == 0o640
    assert (tmp_path / "fig" / "a.png").read_bytes() == b"\x89PNG"


def test_write_file_writes_exactly_that_file(tmp_path, monkeypatch):
    """`--json r.json` in a folder full of other things: only r.json changes."""
    monkeypatch.chdir(tmp_path)
    sib = sibling_with_links(tmp_path)
    (tmp_path / "other.txt").write_text("x")
    before = snapshot(tmp_path)
    for forbidden in ("rename", "rmdir", "removedirs"):
        monkeypatch.setattr(os, forbidden, lambda *a, **k: pytest.fail(f"os.{forbidden}"))
    write_file("r.json", '{"a": 1}\n')
    write_file("r.json", '{"a": 2}\n')
    write_file(Path("sibling") / "r2.json", "{}\n")
    after = snapshot(tmp_path)
    assert {k: v for k, v in after.items() if k not in ("r.json", "sibling/r2.json")} \
        == {k: v for k, v in before.items()}
    assert json.loads((tmp_path / "r.json").read_text()) == {"a": 2}
    assert os.lstat(sib).st_ino == before["sibling"][1]


def test_a_full_disk_leaves_the_old_file_and_no_temporary(tmp_path, monkeypatch):
    out = tmp_path / "gen"
    write(model_files(3, "a"), out)
    before = snapshot(out)
    real_write, calls = os.write, []

    def full(fd, data):
        calls.append(fd)
        if len(calls) >= 2:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real_write(fd, data)

    monkeypatch.setattr(os, "write", full)
    with pytest.raises(FileError) as err:
        write(model_files(3, "b"), out)
    monkeypatch.undo()
    assert "No space left on device" in str(err.value) and str(out) in str(err.value)
    now = snapshot(out)
    # the record that a write is under way took the manifest's place; every file is old
    assert {k: v for k, v in now.items() if k != manifest.NAME} == \
        {k: v for k, v in before.items() if k != manifest.NAME}
    with pytest.raises(ModelError, match="did not finish"):
        manifest.verify(out, str(out))
    write(model_files(3, "b"), out)                  # the next run completes it
    assert manifest.verify(out, str(out)).content_hash == "hashb"


def test_a_read_only_folder_is_one_error_naming_it(tmp_path, monkeypatch):
    out = tmp_path / "ro"
    write(model_files(1, "a"), out)
    before = snapshot(out)
    if os.geteuid() != 0:             # root writes into read-only folders: mock it below
        os.chmod(out, 0o555)
        try:
            with pytest.raises(FileError, match="ro: folder is not writable"):
                write(model_files(1, "b"), out)
        finally:
            os.chmod(out, 0o755)
    import tempfile

    def read_only(*a, dir=None, **k):
        raise OSError(errno.EROFS, os.strerror(errno.EROFS), dir)

    monkeypatch.setattr(tempfile, "mkstemp", read_only)
    with pytest.raises(FileError) as err:
        write(model_files(1, "b"), out)
    assert str(err.value) == f"{out / manifest.NAME}: Read-only file system"
    assert snapshot(out) == before


def test_a_folder_where_a_file_is_wanted_and_the_reverse(tmp_path):
    (tmp_path / "afile").write_text("x")
    with pytest.raises(FileError, match="afile: exists and is not a folder"):
        write(model_files(1), tmp_path / "afile")
    with pytest.raises(FileError, match="afile: exists and is not a folder"):
        write(model_files(1), tmp_path / "afile" / "below")
    (tmp_path / "adir").mkdir()
    with pytest.raises(FileError, match="adir: is a folder"):
        write_file(tmp_path / "adir", "x")
    assert (tmp_path / "afile").read_text() == "x" and not os.listdir(tmp_path / "adir")


def test_regeneration_removes_its_own_stale_files_only(tmp_path):
    out = tmp_path / "gen"
    files = model_files(3, "a")
    files = {**files, "c/lqg.c": "old controller\n"}
    files[manifest.NAME] = manifest.render(files, "h", "0", "a")
    write(files, out)
    (out / "c" / "mine.c").write_text("user")
    (out / "f1.txt").write_text("edited by hand\n")      # not as flexrail wrote it
    write(model_files(1, "b"), out)           # no f1.txt, f2.txt, c/lqg.c any more
    assert not (out / "f2.txt").exists() and not (out / "c" / "lqg.c").exists()
    assert (out / "c" / "mine.c").read_text() == "user"
    assert (out / "f1.txt").read_text() == "edited by hand\n"
    manifest.verify(out, str(out))


def test_a_manifest_never_makes_the_writer_leave_its_folder(tmp_path):
    """A hand-edited manifest listing ../x must not make regeneration delete ../x."""
    out = tmp_path / "gen"
    write(model_files(1, "a"), out)
    victim = tmp_path / "victim.txt"
    victim.write_text("keep")
    doc = json.loads((out / manifest.NAME).read_text())
    doc["files"]["../victim.txt"] = "0" * 64
    (out / manifest.NAME).write_text(json.dumps(doc))
    write(model_files(1, "b"), out)
    assert victim.read_text() == "keep"
    with pytest.raises(ModelError, match="not a file name inside the folder"):
        manifest.parse(json.dumps(doc), "m")


def test_the_next_run_removes_temporaries_of_a_dead_process_only(tmp_path):
    out = tmp_path / "gen"
    write(model_files(1, "a"), out)
    dead = 2 ** 22 + 12345                            # above pid_max: no such process
    stale = out / f"{manifest.TEMP_PREFIX}{dead}-f0.txt-abc"
    stale_c = out / "c" / f"{manifest.TEMP_PREFIX}{dead}-x.c-def"
    live = out / f"{manifest.TEMP_PREFIX}{os.getppid()}-f0.txt-ghi"
    for p in (stale, stale_c, live):
        p.write_text("half")
    write(model_files(1, "b"), out)
    assert not stale.exists() and not stale_c.exists() and live.exists()


def test_interrupt_while_writing_leaves_each_file_old_or_new(tmp_path, monkeypatch):
    out = tmp_path / "gen"
    old, new = model_files(4, "a"), model_files(4, "b")
    write(old, out)
    real_replace, calls = os.replace, []

    def interrupted(src, dst):
        calls.append(dst)
        if len(calls) == 3:
            raise KeyboardInterrupt
        return real_replace(src, dst)

    monkeypatch.setattr(os, "replace", interrupted)
    with pytest.raises(KeyboardInterrupt):
        write(new, out)
    monkeypatch.undo()
    for rel in old:
        if rel != manifest.NAME:
            assert (out / rel).read_text() in (old[rel], new[rel])
    assert not manifest.parse((out / manifest.NAME).read_text(), "m").complete
    assert not list(out.rglob(manifest.TEMP_PREFIX + "*"))


def test_check_reports_missing_changed_and_extra_files(tmp_path):
    """`flexrail generate --check` over a folder with one file deleted, one edited, one
    left from an earlier generation (listed in its manifest) and a killed run's temporary."""
    from conftest import generated_with_controller
    from flexrail.emit.check import differences
    files = generated_with_controller()[1]
    out = tmp_path / "gen"
    write(files, out)
    assert differences(files, out) == []
    (out / "derivation.md").unlink()
    (out / "c" / "Makefile").write_text("all:\n")
    (out / "c" / "flexrail_old.c").write_text("/* an earlier generation */\n")
    doc = json.loads((out / manifest.NAME).read_text())
    doc["files"]["c/flexrail_old.c"] = manifest.sha256("/* an earlier generation */\n")
    (out / manifest.NAME).write_text(json.dumps(doc, indent=1) + "\n")
    temp = f"{manifest.TEMP_PREFIX}{2 ** 22 + 12345}-x.c-abc"       # its process is gone
    (out / "c" / temp).write_text("half")
    (out / "c" / "user_notes.txt").write_text("not flexrail's")
    summary = [line for line in differences(files, out)
               if line.split(":")[0] in ("missing", "changed", "extra")]
    assert summary == [
        f"changed: {out / 'c' / 'Makefile'}\n",
        f"missing: {out / 'derivation.md'}\n",
        f"changed: {out / manifest.NAME}\n",
        f"extra: {out / 'c' / 'flexrail_old.c'} (made by an earlier generation)\n",
        f"extra: {out / 'c' / temp} (a temporary file of a killed run)\n"]
    write(files, out)                    # regeneration repairs all of it, and keeps the notes
    assert differences(files, out) == []
    assert (out / "c" / "user_notes.txt").read_text() == "not flexrail's"


def test_files_of_an_interrupted_generation_are_removed_by_the_next(tmp_path, monkeypatch):
    """Killed after it wrote a file the folder's manifest never listed: the next run,
    whose output lacks that file, still removes it (the incomplete record lists it)."""
    out = tmp_path / "gen"
    with_extra = {**model_files(1, "a"), "c/lqg.c": "controller\n"}
    with_extra[manifest.NAME] = manifest.render(with_extra, "h", "0", "a")
    without = model_files(1, "b")
    write(without, out)
    real_replace, calls = os.replace, []

    def killed_before_the_manifest(src, dst):
        if Path(dst).name == manifest.NAME and calls:
            raise KeyboardInterrupt
        calls.append(dst)
        return real_replace(src, dst)

    monkeypatch.setattr(os, "replace", killed_before_the_manifest)
    with pytest.raises(KeyboardInterrupt):
        write(with_extra, out)
    monkeypatch.undo()
    assert (out / "c" / "lqg.c").exists()
    with pytest.raises(ModelError, match="did not finish"):
        manifest.verify(out, str(out))
    write(without, out)
    assert not (out / "c" / "lqg.c").exists()
    assert manifest.verify(out, str(out)).content_hash == "hashb"
