"""A command's outputs, checked and created before any work: ``reserve``.

Every command of the command line hands all its outputs (``--json``,
``--plot``, ``--html``, a gains file, a folder of results) to one call of
``reserve`` before it computes anything.  ``reserve`` refuses, in one line
(``OutputError``, a ``ValueError``), a path that cannot be written (a file
where a folder would have to be, a folder where the file would be, no
permission, a file system that takes no new file such as /proc), a plot
whose extension is no image format, and two outputs on one path (they
would overwrite each other); then it creates every file, empty, with any
folder it needs — as root the permission bits say nothing, so only
creating the file shows it can be written — and takes each output folder's
lock.

A folder's lock (``FOLDER_LOCK`` inside it) is an OS file lock
(``fcntl.flock``): a second command writing into a folder another one is
writing is refused, the first one's files untouched; the OS releases the
lock when its process ends, however it ends, so a killed command leaves no
stale lock (at most the empty lock file, which the next command takes).

``release`` (at the command's end, however it ends) removes the files and
folders ``reserve`` created that nothing was written to, removes the lock
files and releases the locks.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

from hybrid_drake.runs import close_in_workers, keep_in_workers

FOLDER_LOCK = ".hybrid-drake.lock"       # the lock file inside an output folder


class OutputError(ValueError):
    """An output that cannot be written; one line."""


@dataclass(frozen=True)
class Output:
    """One option's output.  ``path`` as given (None: not asked for);
    ``schemes``: with several, one file per scheme (``suffixed``);
    ``image``: a plot (its extension a format Matplotlib writes);
    ``names``: a folder output, the files written into it (its lock held)."""

    option: str
    path: str | os.PathLike | None
    schemes: Sequence[str] | None = None
    image: bool = False
    names: Sequence[str] | None = None

    @property
    def folder(self) -> bool:
        return self.names is not None

    def files(self) -> list[Path]:
        """The files this output writes (none without a path)."""
        if self.path is None:
            return []
        path = Path(self.path)
        if self.folder:
            return [path / name for name in self.names]
        if self.schemes is None or len(self.schemes) == 1:
            return [path]
        return [suffixed(path, scheme) for scheme in self.schemes]

    def result(self):
        """What ``reserve`` hands back for it: the folder (None without a
        path), or the list of files."""
        if not self.folder:
            return self.files()
        return None if self.path is None else Path(self.path)


def suffixed(path: Path, scheme: str) -> Path:
    """PATH_<scheme>.EXT: one file per scheme."""
    path = Path(path)
    return path.with_name(f"{path.stem}_{scheme}{path.suffix}")


def reserve(*outputs: Output) -> list:
    """Every output checked (plot formats, writability, no two on one path),
    then the folders made and locked and the files created (module doc);
    per output, its list of files (a folder output: the folder).
    OutputError, one line, before anything is created, for the first
    output refused."""
    named: dict[str, tuple[str, Path]] = {}
    for output in outputs:
        if output.image and output.path is not None:
            check_plot_format(output.path, output.option)
        for path in output.files():
            check_writable(path, output.option)
            where = _identity(path)
            if where in named:
                option, other = named[where]
                raise OutputError(f"{option} {other} and {output.option} {path} are the same file: give each "
                                  "output its own path")
            named[where] = (output.option, path)
    for output in outputs:
        if output.folder and output.path is not None:
            lock_folder(reserve_folder(output.path, output.option), output.option)
    for output in outputs:
        for path in output.files():
            reserve_output(path, output.option)
    return [output.result() for output in outputs]


def _identity(path: Path) -> str:
    """The file a path names, whatever way it is written (relative, through
    a link, ``a/../b``)."""
    return os.path.normcase(os.path.realpath(os.path.abspath(path)))


def check_plot_format(path, option: str = "--plot") -> Path:
    """``path``'s extension is an image format Matplotlib writes."""
    from matplotlib.backend_bases import FigureCanvasBase

    formats = FigureCanvasBase.get_supported_filetypes()
    suffix = Path(path).suffix.lower().lstrip(".")
    if suffix not in formats:
        shown = f"format {suffix!r}" if suffix else "no extension"
        raise OutputError(f"{option} {path}: {shown}; end the name with one of "
                          f"{', '.join('.' + f for f in sorted(formats))} (e.g. .png, .pdf, .svg)")
    return Path(path)


def check_writable(path, option: str) -> Path:
    """``path`` if a file can be written there (its folder existing or
    creatable); OutputError otherwise.  Creates nothing."""
    path = Path(path)
    if str(path) in ("", "."):
        raise OutputError(f"{option} needs a file name")
    if path.is_dir():
        raise OutputError(f"cannot write {option} {path}: it is a directory")
    if path.exists() and not os.access(path, os.W_OK):
        raise OutputError(f"cannot write {option} {path}: permission denied")
    folder = path.parent
    while not folder.exists() and folder != folder.parent:
        folder = folder.parent
    if not folder.is_dir():
        raise OutputError(f"cannot write {option} {path}: {folder} is not a directory")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise OutputError(f"cannot write {option} {path}: permission denied in {folder}")
    return path


# What ``reserve`` created (removed by ``release`` if still empty) and the locks it holds.
_PLACEHOLDERS: list[Path] = []
_LOCKS: list[tuple[int, Path]] = []


def reserve_output(path, option: str) -> Path:
    """``path`` checked (``check_writable``) and created, empty, with any
    folder it needs.  An existing file is opened for appending (not
    changed)."""
    path = check_writable(path, option)
    reserve_folder(path.parent, option, path)
    try:
        if path.exists():
            open(path, "a").close()
        else:
            open(path, "x").close()
            _PLACEHOLDERS.append(path)
    except OSError as error:
        raise OutputError(f"cannot write {option} {path}: {error.strerror or error}") from None
    return path


def reserve_folder(folder, option: str, named=None) -> Path:
    """``folder`` made (with its parents) if missing; OutputError (one line,
    naming ``named``, default the folder) if it cannot be."""
    folder = Path(folder)
    missing = []
    parent = folder
    while not parent.exists() and parent != parent.parent:
        missing.append(parent)
        parent = parent.parent
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise OutputError(f"cannot write {option} {named or folder}: {error.strerror or error}") from None
    _PLACEHOLDERS.extend(reversed(missing))
    return folder


def lock_folder(folder, option: str) -> None:
    """This process the only writer of ``folder`` until ``release`` (or its
    end): an exclusive OS lock on ``FOLDER_LOCK`` inside it, the holder's
    pid written there; OutputError, one line, naming the holder, when
    another process holds it."""
    path = Path(folder) / FOLDER_LOCK
    while True:
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as error:
            raise OutputError(f"cannot write {option} {folder}: {error.strerror or error}") from None
        try:
            locked = _try_lock(fd)
        except OSError as error:            # a file system without locks
            os.close(fd)
            raise OutputError(f"cannot lock {option} {folder}: {error.strerror or error}") from None
        if not locked:
            holder = _read_pid(fd)
            os.close(fd)
            raise OutputError(f"cannot write {option} {folder}: another hybrid-drake command"
                              f"{f' (pid {holder})' if holder else ''} is writing there; wait for it to end or "
                              f"choose another {option}")
        try:                                # the file locked is still the one at the path (not one released
            same = os.path.samestat(os.fstat(fd), os.stat(path))    # and removed meanwhile)
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)
    os.ftruncate(fd, 0)
    os.write(fd, f"{os.getpid()}\n".encode())
    close_in_workers(fd)                    # a forked worker's copy would hold it past this process
    _LOCKS.append((fd, path))


def _try_lock(fd: int) -> bool:
    try:
        import fcntl
    except ImportError:                     # Windows
        import msvcrt

        try:
            msvcrt.locking(fd, msvcrt.LK_NBLCK, 1)
        except OSError:
            return False
        return True
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        return False
    return True


def _read_pid(fd: int) -> str:
    try:
        return os.pread(fd, 32, 0).decode().strip() if hasattr(os, "pread") else ""
    except OSError:
        return ""


def release() -> None:
    """Removes what ``reserve`` created and nothing was written to (an empty
    file, then an empty folder) and each lock file, and releases the locks."""
    for fd, path in reversed(_LOCKS):
        try:
            path.unlink()                   # before unlocking: a waiting writer then finds the path gone
        except OSError:
            pass
        keep_in_workers(fd)
        os.close(fd)
    _LOCKS.clear()
    for path in reversed(_PLACEHOLDERS):
        try:
            if path.is_dir():
                if not any(path.iterdir()):
                    path.rmdir()
            elif path.exists() and path.stat().st_size == 0:
                path.unlink()
        except OSError:
            pass
    _PLACEHOLDERS.clear()
