"""Files in and out: inputs opened with a clear error, outputs complete or absent, never half-written.

- :func:`open_input` / :func:`read_bytes`: a missing, unreadable or folder input is one
  :class:`~dbw_bridge.errors.FileError` naming the path (the one place inputs are opened);
- :func:`atomic_write`: one output file, written beside its target and renamed into place;
- :class:`OutputDir`: a set of output files (replay, bench, calibration report, calibration drive),
  written into a staging folder and moved into place together, so a failure or a signal leaves
  the target folder as it was (and creates no empty folder);
- :func:`output_error`: the :class:`FileError` an ``OSError`` of an output means (full disk,
  read-only, permission), naming the output rather than an anonymous file descriptor.
"""

from __future__ import annotations

import contextlib
import errno
import os
import secrets
import shutil
import tempfile
from collections.abc import Iterable, Iterator
from pathlib import Path
from types import TracebackType
from typing import IO

from dbw_bridge.errors import FileError

#: errno values of a write that failed because of the file system, not of the program.
WRITE_ERRNOS = frozenset({errno.ENOSPC, errno.EDQUOT, errno.EFBIG, errno.EIO, errno.EROFS,
                          errno.EACCES, errno.EPERM, errno.ENOENT, errno.ENOTDIR, errno.EISDIR,
                          errno.EEXIST, errno.ENOTEMPTY, errno.EBUSY, errno.EXDEV, errno.ENAMETOOLONG})


def describe(error: OSError) -> str:
    """An ``OSError`` in a few lower-case words (``no such file or directory``, ``permission denied``)."""
    text = error.strerror or str(error) or type(error).__name__
    return text[:1].lower() + text[1:]


def open_input(path: str | os.PathLike[str], mode: str = "rb") -> IO:
    """Open an input file for reading.

    :raises FileError: missing, a folder, no permission, or any other OS error (names the path).
    """
    path = Path(path)
    if path.is_dir():
        raise FileError(str(path), "cannot read: is a directory, not a file")
    try:
        return open(path, mode)
    except OSError as error:
        raise FileError(str(path), f"cannot read: {describe(error)}") from error


def read_bytes(path: str | os.PathLike[str]) -> bytes:
    """The whole file at ``path``. :raises FileError: as :func:`open_input`, or a read error."""
    with open_input(path) as handle:
        try:
            return handle.read()
        except OSError as error:
            raise FileError(str(path), f"cannot read: {describe(error)}") from error


def output_error(error: BaseException, target: str | os.PathLike[str],
                 own: Iterable[str | os.PathLike[str]] = ()) -> FileError | None:
    """The :class:`FileError` naming ``target`` that ``error`` means, or None when it is not about it.

    An ``OSError`` is about the output when it names ``target`` or one of ``own`` (its temporary
    files), or names no file at all and has a write errno (a full disk surfaces in ``write()``).
    """
    if not isinstance(error, OSError) or isinstance(error, (FileError, BrokenPipeError)):
        return None
    names = {os.fspath(target), *(os.fspath(p) for p in own)}
    filename = error.filename
    if filename is not None:
        filename = os.fspath(filename)
        inside = any(filename == n or filename.startswith(n.rstrip(os.sep) + os.sep) for n in names)
        if not inside:
            return None
    elif error.errno not in WRITE_ERRNOS:
        return None
    return FileError(os.fspath(target), f"cannot write: {describe(error)}")


def current_umask() -> int:
    """The process umask, read without changing it where the kernel reports it (Linux 4.7+).

    ``os.umask`` can only be read by setting it, which would briefly give files
    that another thread creates meanwhile the wrong mode; it is the fallback.
    """
    try:
        with open("/proc/self/status", encoding="ascii") as status:
            for line in status:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    umask = os.umask(0)
    os.umask(umask)
    return umask


def _mode_for(path: Path) -> int:
    """The replaced file's mode, or what ``open()`` would give a new file (0666 less the umask)."""
    try:
        return path.stat().st_mode & 0o7777
    except FileNotFoundError:
        return 0o666 & ~current_umask()


def sync_directory(directory: Path) -> None:
    """Make a rename in ``directory`` durable (best effort: not every platform can open a directory)."""
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


#: ``os.open`` flags of a new temporary file: ours alone (fails if the name exists), no symlink followed, not
#: inherited by child processes (what ``tempfile.mkstemp`` uses).
NEW_FILE_FLAGS = (os.O_RDWR | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_CLOEXEC", 0)
                  | getattr(os, "O_BINARY", 0))


def temporary_names(folder: str | os.PathLike[str], prefix: str) -> Iterator[Path]:
    """Fresh names ``folder/<prefix><12 random hex digits>.tmp`` for a temporary file or folder, to try in turn.

    The caller holds each name before it makes the file or folder (``os.open`` with :data:`NEW_FILE_FLAGS`,
    ``os.mkdir``; a ``FileExistsError`` means: take the next name), so an interrupt at any point leaves it a
    name to remove. ``tempfile.mkstemp`` and ``mkdtemp`` tell the name only once the file exists: a signal
    handled in between left it behind (seen in CI), whatever the signal mask, as another thread can take
    the signal for the process.
    """
    for _ in range(tempfile.TMP_MAX):
        yield Path(folder) / f"{prefix}{secrets.token_hex(6)}.tmp"
    raise FileExistsError(errno.EEXIST, "no free temporary name", os.fspath(folder))


@contextlib.contextmanager
def atomic_write(path: str | Path, mode: str = "w", newline: str | None = "") -> Iterator[IO]:
    """Open a temporary file beside ``path``; on success rename it onto ``path``.

    On an exception the temporary file is removed and ``path`` is left as it
    was, so a reader never sees a partial result. The file and the rename are
    synced to disk, so a power cut right after does not lose either.
    A file-system failure of the output (full disk, read-only, missing folder, ``path`` a
    folder) is a :class:`FileError` naming ``path``.
    """
    path = Path(path)
    if not path.name:
        raise FileError(str(path), "cannot write: not a file name")
    tmp: Path | None = None
    try:
        for tmp in temporary_names(path.parent, f".{path.name}."):
            with contextlib.suppress(FileExistsError):
                fd = os.open(tmp, NEW_FILE_FLAGS, 0o600)
                break
        os.fchmod(fd, _mode_for(path))
        kwargs = {} if "b" in mode else {"encoding": "utf-8", "newline": newline}
        with os.fdopen(fd, mode, **kwargs) as handle:
            yield handle
            handle.flush()
            os.fsync(handle.fileno())
        if path.is_dir():
            raise IsADirectoryError(errno.EISDIR, os.strerror(errno.EISDIR), str(path))
        os.replace(tmp, path)
        sync_directory(path.parent)
    except BaseException as error:
        if tmp is not None:
            with contextlib.suppress(OSError):  # not made yet, or already gone
                os.unlink(tmp)
        mapped = output_error(error, path, [path.parent] if tmp is None else [tmp])
        if mapped is not None:
            raise mapped from error
        raise


class OutputDir:
    """A set of output files that appears in ``target`` complete, or not at all.

    Use as a context manager and write the files into :attr:`path`, a staging folder: inside
    ``target`` when it exists (``target/.staging.*.tmp``: same file system), otherwise beside
    it (``.<name>.*.tmp``), with any missing parent folders created. Leaving the block normally
    moves every staged file into ``target`` (renames: no copy, nothing that can run out of
    space) and removes the files named in ``stale`` that this run did not produce (an earlier
    run's outputs); an exception, including KeyboardInterrupt, removes the staging folder and
    the parent folders it created, leaving ``target`` as it was. A file-system failure is a
    :class:`FileError` naming ``target``.
    """

    def __init__(self, target: str | os.PathLike[str], stale: Iterable[str] = ()) -> None:
        self.target = Path(target)
        self.stale = tuple(stale)
        self.path: Path = self.target
        self.moved: list[Path] = []
        self._created: list[Path] = []
        self._into_existing = False

    def final(self, name: str) -> Path:
        """Where the staged file ``name`` ends up."""
        return self.target / name

    def __enter__(self) -> OutputDir:
        target = self.target
        try:
            if target.exists() or target.is_symlink():
                if not target.is_dir():
                    raise FileError(str(target), "cannot write: exists and is not a directory")
                self._into_existing = True
                folder, prefix = target, ".staging."
            else:
                self._make_parents(target.parent)
                folder, prefix = target.parent, f".{target.name}."
            for self.path in temporary_names(folder, prefix):  # held before the folder exists
                with contextlib.suppress(FileExistsError):
                    os.mkdir(self.path, 0o700)
                    break
        except BaseException as error:
            if self.path != target:  # an interrupt as the staging folder was being made
                shutil.rmtree(self.path, ignore_errors=True)
                self.path = target
            self._remove_created()
            mapped = output_error(error, target, [target.parent])
            if mapped is not None:
                raise mapped from error
            raise
        return self

    def _make_parents(self, folder: Path) -> None:
        missing = []
        while not folder.exists() and folder != folder.parent:
            missing.append(folder)
            folder = folder.parent
        if folder.exists() and not folder.is_dir():
            raise FileError(str(folder), "cannot write: exists and is not a directory")
        for path in reversed(missing):
            path.mkdir()
            self._created.append(path)

    def _remove_created(self) -> None:
        for path in reversed(self._created):
            with contextlib.suppress(OSError):
                path.rmdir()  # only if still empty
        self._created.clear()

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        if exc is None:
            try:
                self._commit()
                return
            except BaseException as error:
                self._discard()
                mapped = self._named(error)
                if mapped is not None:
                    raise mapped from error
                raise
        self._discard()
        mapped = self._named(exc)
        if mapped is not None:
            raise mapped from exc

    def _named(self, error: BaseException) -> FileError | None:
        """The FileError naming where in ``target`` a failure of ``error`` would have gone."""
        if isinstance(error, FileError):
            staging = str(self.path)
            if self.path != self.target and error.path.startswith(staging):
                return FileError(str(self.target) + error.path[len(staging):], error.problem)
            return None
        return output_error(error, self.target, [self.path])

    def _commit(self) -> None:
        staged = sorted(p for p in self.path.iterdir())
        if not self._into_existing:
            os.rename(self.path, self.target)
            self.moved = [self.target / p.name for p in staged]
            sync_directory(self.target.parent)
            return
        for path in staged:
            os.replace(path, self.target / path.name)
            self.moved.append(self.target / path.name)
        produced = {p.name for p in staged}
        for name in self.stale:
            if name not in produced:
                with contextlib.suppress(FileNotFoundError):
                    (self.target / name).unlink()
        os.rmdir(self.path)
        sync_directory(self.target)

    def _discard(self) -> None:
        if self.path != self.target:
            shutil.rmtree(self.path, ignore_errors=True)
        self._remove_created()
