"""The one writer: rendered files onto disk, each atomically, touching nothing else.

DESIGN.md "Writing files".  Each file is written to a temporary file in its own folder
(named ``.flexrail-tmp-<pid>-<name>-<random>``) and moved over its target with
``os.replace``, so a reader, or a run killed at any instant, sees each file old or new.
No folder is ever copied, renamed or deleted, and no file but the rendered ones (and
flexrail's own leftovers, below) is touched: symlinks, hard links, FIFOs and files of
other programs in the same folder stay as they are.

A set of files that includes a manifest (:mod:`flexrail.manifest`) is a model folder:
a record that the folder is incomplete (listing every file of the old and the new
generation, :func:`flexrail.manifest.render_pending`) takes the manifest's place, then
its files are written, then the files that the previous manifest listed and the new
output no longer has are removed (if they are as flexrail wrote them: an edited one is
left alone), then the new manifest is written, last.  Until that last step loaders
refuse the folder, and a run killed on the way leaves the next run a list of every file
that is flexrail's.

A file's content is text, bytes, or (for a table too big to hold, such as a sweep's
``results.csv``) an iterable of text or bytes chunks: streamed into the same temporary
file, moved over its target the same way, and left out (the old file kept) if it comes
out the same.  A model folder's files are whole.

Each write first removes the temporary files that a killed flexrail left in the folders
it writes to (those whose process is gone).  Files are not fsync'ed: a killed process
leaves each file old or new; a power failure is the file system's business.  Every OS fault becomes a
:class:`flexrail.errors.FileError` naming the path.
"""

from __future__ import annotations

import os
import stat
import tempfile
from collections.abc import Iterable
from pathlib import Path
from typing import Mapping, Union

from flexrail import manifest
from flexrail.errors import FileError, ModelError


Content = Union[str, bytes, Iterable[Union[str, bytes]]]    # whole, or streamed in chunks


def _bytes(data: str | bytes) -> bytes:
    return data.encode("utf-8") if isinstance(data, str) else data


def _whole(data: Content) -> bool:
    return isinstance(data, (str, bytes, bytearray))


def _content(data: Content) -> bytes | Iterable[bytes]:
    """Whole content as bytes; streamed content as an iterator of byte chunks."""
    if _whole(data):
        return _bytes(data)
    return (_bytes(chunk) for chunk in data)


def _same_content(a: Path, b: Path) -> bool:
    """Whether two files hold the same bytes, read a block at a time."""
    try:
        with open(a, "rb") as fa, open(b, "rb") as fb:
            while True:
                x, y = fa.read(1 << 20), fb.read(1 << 20)
                if x != y:
                    return False
                if not x:
                    return True
    except OSError:
        return False


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _fault(exc: OSError, path: Path) -> FileError:
    return FileError(path, exc.strerror or str(exc) or type(exc).__name__)


def check_output_folder(folder: str | Path) -> Path:
    """``folder`` as a Path if it is a folder or can be made one; else a one-line error."""
    folder = Path(folder)
    for parent in (folder, *folder.parents):
        if parent.exists() or parent.is_symlink():
            if not parent.is_dir():
                raise FileError(parent, "exists and is not a folder (an output folder was "
                                "expected)")
            if not os.access(parent, os.W_OK | os.X_OK):
                raise FileError(parent, "folder is not writable")
            return folder
    return folder


def check_output_file(path: str | Path) -> Path:
    """``path`` as a Path if it names a file that can be written; else a one-line error."""
    path = Path(path)
    if path.name in ("", ".", ".."):
        raise FileError(path, "is not a file name")
    if path.is_dir():
        raise FileError(path, "is a folder (a file name was expected)")
    check_output_folder(path.parent)
    return path


def _make_folder(folder: Path) -> None:
    check_output_folder(folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise _fault(exc, folder) from None


def _pid_alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:          # EPERM: the process exists (another user's)
        return True
    return True


def clean_temporaries(folder: Path) -> list[Path]:
    """Remove flexrail's temporary files in ``folder`` left by processes that are gone."""
    removed = []
    try:
        names = os.listdir(folder)
    except FileNotFoundError:
        return removed
    except OSError as exc:
        raise _fault(exc, folder) from None
    for name in names:
        if not name.startswith(manifest.TEMP_PREFIX):
            continue
        pid_text = name[len(manifest.TEMP_PREFIX):].split("-", 1)[0]
        if pid_text.isdigit() and _pid_alive(int(pid_text)):
            continue
        path = folder / name
        try:
            if stat.S_ISREG(os.lstat(path).st_mode):
                os.unlink(path)
                removed.append(path)
        except FileNotFoundError:
            pass
        except OSError as exc:
            raise _fault(exc, path) from None
    return removed


def _atomic_write(path: Path, data: bytes | Iterable[bytes], mode: int) -> None:
    """``data`` (bytes, or an iterable of byte chunks streamed as they come) into
    ``path``: a temporary file beside it, then ``os.replace``.  An error raised by the
    chunks' producer leaves the old file as it was."""
    streamed = not isinstance(data, (bytes, bytearray))
    try:
        old = os.lstat(path)
    except FileNotFoundError:
        old = None
    except OSError as exc:
        raise _fault(exc, path) from None
    if old is not None and stat.S_ISDIR(old.st_mode):
        raise FileError(path, "is a folder (a file was expected)")
    regular = old is not None and stat.S_ISREG(old.st_mode)
    if regular:
        mode = stat.S_IMODE(old.st_mode)     # an existing file keeps its mode
    if regular and not streamed:
        try:
            with open(path, "rb") as fh:
                if old.st_size == len(data) and fh.read() == data:
                    return                   # unchanged: keep it (and its mtime)
        except OSError:
            pass
    prefix = f"{manifest.TEMP_PREFIX}{os.getpid()}-{path.name}-"
    try:
        fd, tmp = tempfile.mkstemp(prefix=prefix, dir=path.parent)
    except OSError as exc:
        raise _fault(exc, path) from None
    try:
        size = 0
        try:
            for chunk in (data,) if not streamed else data:
                view = memoryview(chunk)
                size += len(view)
                while view:
                    n = os.write(fd, view)
                    view = view[n:]
        finally:
            os.close(fd)
        if streamed and regular and old.st_size == size and _same_content(Path(tmp), path):
            os.unlink(tmp)                   # unchanged: keep it (and its mtime)
            return
        os.chmod(tmp, mode)
        os.replace(tmp, path)
    except BaseException as exc:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        if isinstance(exc, OSError):
            raise _fault(exc, path) from None
        raise


def write_file(path: str | Path, data: str | bytes) -> Path:
    """Write one file (text as UTF-8, or bytes) atomically; nothing else is touched."""
    path = check_output_file(path)
    _make_folder(path.parent)
    clean_temporaries(path.parent)
    _atomic_write(path, _bytes(data), 0o666 & ~_umask())
    return path


def _old_manifest(out: Path) -> manifest.Manifest | None:
    try:
        text = (out / manifest.NAME).read_bytes()
    except FileNotFoundError:
        return None
    except OSError as exc:
        raise _fault(exc, out / manifest.NAME) from None
    try:
        return manifest.parse(text, str(out / manifest.NAME))
    except ModelError:
        return None      # not a manifest flexrail can read: it lists nothing to remove


def _current(path: Path) -> bytes | None:
    try:
        with open(path, "rb") as fh:
            return fh.read()
    except OSError:
        return None


def _remove_if_unchanged(path: Path, digests: tuple[str, ...]) -> None:
    """Remove a file of an earlier generation, unless someone changed it since (then it
    is theirs now, and it stays)."""
    try:
        if not stat.S_ISREG(os.lstat(path).st_mode):
            return
        with open(path, "rb") as fh:
            if manifest.sha256(fh.read()) not in digests:
                return
        os.unlink(path)
    except FileNotFoundError:
        pass
    except OSError as exc:
        raise _fault(exc, path) from None


def write(files: Mapping[str, Content], out_dir: str | Path) -> list[Path]:
    """Write rendered files (text as UTF-8, or bytes such as PNG, or either streamed as an
    iterable of chunks) under ``out_dir``, in the order given.

    Each file atomically; a file whose content is unchanged is left as it is.  When
    ``files`` holds a manifest (:data:`flexrail.manifest.NAME`) the folder is a model
    folder: first a record that the folder is incomplete and of every file that is
    flexrail's takes the manifest's place, then the files are written, the files that the
    old manifest listed and ``files`` no longer has are removed, and the manifest is
    written last.  Returns the paths of ``files``.
    """
    out = Path(out_dir)
    rels = [manifest.check_relative_path(rel, "rendered file") for rel in files]
    has_manifest = manifest.NAME in files
    _make_folder(out)
    old = _old_manifest(out) if has_manifest else None
    stale = [rel for rel in (old.files if old else ()) if rel not in files]
    folders = sorted({(out / rel).parent for rel in rels} | {(out / rel).parent for rel in stale})
    for folder in folders:
        clean_temporaries(folder)
    mode = 0o666 & ~_umask()
    if has_manifest:
        if not all(_whole(files[rel]) for rel in rels):
            raise TypeError("a model folder's files are written whole, not streamed")
        data = {rel: _bytes(files[rel]) for rel in rels}
        changed = [rel for rel in rels if _current(out / rel) != data[rel]]
        if not changed and not stale:
            return [out / rel for rel in files]       # the folder is this output already
        new = manifest.parse(data[manifest.NAME], "rendered manifest")
        _atomic_write(out / manifest.NAME, _bytes(manifest.render_pending(
            files, old, new.version, new.content_hash)), mode)
    for rel in rels:
        if rel != manifest.NAME:
            if not (out / rel).parent.is_dir():
                _make_folder((out / rel).parent)
            _atomic_write(out / rel, _content(files[rel]), mode)
    for rel in stale:
        _remove_if_unchanged(out / rel, old.files[rel])
    if has_manifest:
        _atomic_write(out / manifest.NAME, _bytes(files[manifest.NAME]), mode)
    return [out / rel for rel in files]


__all__ = ["write", "write_file", "check_output_file", "check_output_folder",
           "clean_temporaries"]
