"""The user's files: written atomically, and never over something the program did not make.

Every file of user data (scenes, run folders, checkpoints, maps, reports, exports) goes
through :func:`write_atomic`: the bytes land in a temporary file beside the target, which is
then renamed over it (``os.replace``), so a killed process leaves the old file or the new
one, never half of one. Files get the normal permissions of the user's umask (``mkstemp``
would leave 0600, ``mkdtemp`` 0700).

Output folders are guarded by :func:`check_output_folder`: a folder given as an output must
be missing, empty, or an output of the same kind (recognised by its marker file, e.g. a
scene folder's ``scene.toml``), and even then it is replaced only when the user asked for it
(``--force``). :func:`replace_folder` swaps a finished temporary folder into place.

This module uses the standard library only, so every layer (``semial.model`` included) can
write through it.
"""

from __future__ import annotations

import errno
import fcntl
import os
import shutil
import tempfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import BinaryIO

from sim3d.errors import UserError

__all__ = [
    "DiskFullError",
    "FolderInUseError",
    "FolderLock",
    "OutputError",
    "check_output_file",
    "check_output_folder",
    "drop_temporaries",
    "locked",
    "new_folder",
    "replace_folder",
    "write_atomic",
]


class OutputError(UserError, ValueError):
    """An output path cannot be written as asked; the message says how to proceed."""


class FolderInUseError(OutputError):
    """Another live process holds the folder's lock."""


class DiskFullError(UserError, OSError):
    """A write ran out of space (or quota) on its file system; nothing half-written is left."""


_FULL = (errno.ENOSPC, errno.EDQUOT)
_NEARLY_FULL_BYTES = 1 << 20
"""A failed write with less than this free beside it ran out of space (torch.save reports a
full disk as a RuntimeError without an errno)."""


def _ran_out_of_space(err: BaseException, folder: Path) -> bool:
    while err is not None:
        if isinstance(err, OSError) and err.errno in _FULL:
            return True
        err = err.__cause__ or err.__context__
    try:
        return shutil.disk_usage(folder).free < _NEARLY_FULL_BYTES
    except OSError:
        return False


def disk_full_error(folder: Path, what: str, written: int = 0) -> DiskFullError:
    """The one-line error of a write into ``folder`` that found no space."""
    try:
        free = shutil.disk_usage(folder).free
    except OSError:
        free = 0
    return DiskFullError(
        f"no space left on the file system of {folder} while writing {what} ({written / 1e6:.1f} "
        f"MB of it written, {free / 1e6:.1f} MB free there); free at least that much space and "
        "run the command again (a campaign continues with --resume; nothing half-written was "
        "kept)"
    )


def _umask() -> int:
    """The process's umask, read without changing it where the system tells it (Linux's
    ``/proc/self/status``), so that no other thread ever creates a file under a umask of 0;
    elsewhere by setting and restoring it."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_atomic(path: str | os.PathLike, data: bytes | str | Callable[[BinaryIO], None]) -> Path:
    """Write ``data`` (bytes, text, or a function that writes into a binary file object) to
    ``path`` atomically, creating parent folders; returns the path. A full file system is a
    :class:`DiskFullError` (one line naming the folder and the space the file needed), and
    the temporary file is removed, so the old file (if any) is still there."""
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    except OSError as err:
        if err.errno in _FULL:
            raise disk_full_error(path.parent, path.name) from None
        raise
    try:
        with os.fdopen(fd, "wb") as f:
            if callable(data):
                data(f)
            else:
                f.write(data.encode() if isinstance(data, str) else data)
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException as err:
        full = isinstance(err, Exception) and _ran_out_of_space(err, path.parent)
        written = Path(tmp).stat().st_size if full and Path(tmp).exists() else 0
        Path(tmp).unlink(missing_ok=True)
        if full:
            raise disk_full_error(path.parent, path.name, written) from None
        raise
    return path


def check_output_folder(
    path: str | os.PathLike, *, marker: str, kind: str, force: bool, flag: str = "--force"
) -> bool:
    """Whether the output folder ``path`` already holds a ``kind`` (and may be replaced).

    Missing or empty: fine (False). A ``kind`` (it holds ``marker``): True with ``force``,
    else OutputError. Anything else (a file, a folder of other things): OutputError, with
    or without ``force``: the program never deletes what it did not make. The current
    directory, or a folder holding it, is refused too: outputs are written beside and
    renamed into place, which would leave the shell in a deleted folder."""
    path = Path(path)
    if not path.exists():
        return False
    if not path.is_dir():
        raise OutputError(f"{path} is a file, not a {kind}; choose another output folder")
    empty = not any(path.iterdir())
    if not empty and not (path / marker).is_file():
        raise OutputError(
            f"{path} is a folder that is not a {kind} (it has no {marker}); nothing was "
            f"changed. Choose another output folder, or empty this one yourself"
        )
    try:
        here = Path.cwd().resolve()
    except FileNotFoundError:  # the current directory is gone already: nothing to keep
        here = None
    if here is not None and (here == path.resolve() or path.resolve() in here.parents):
        raise OutputError(
            f"{path} is the current directory or holds it, which the {kind} would replace; "
            "give a folder inside it (e.g. --out out) or run from elsewhere"
        )
    if empty:
        return False
    if not force:
        raise OutputError(
            f"{path} already holds a {kind}; pass {flag} to replace it, or choose another "
            "output folder"
        )
    return True


def check_output_file(
    path: str | os.PathLike, *, suffix: str, kind: str, force: bool, flag: str = "--force"
) -> None:
    """An output file may be written at ``path``: missing, or an existing ``kind`` file
    (``suffix``) with ``force``; anything else raises OutputError."""
    path = Path(path)
    if path.suffix != suffix:
        raise OutputError(f"{path} should end in {suffix} (a {kind})")
    if path.is_dir():
        raise OutputError(f"{path} is a folder; give the path of a {kind} file ({suffix})")
    if path.exists() and not force:
        raise OutputError(f"{path} exists; pass {flag} to replace it, or choose another name")


def drop_temporaries(folder: str | os.PathLike) -> list[str]:
    """Delete what :func:`write_atomic` and :func:`new_folder` leave in ``folder`` when their
    process is killed mid-write: its ``.*.tmp`` files and folders -> their names. Call it only
    while holding the folder's lock (or knowing no writer of it runs): a live writer's
    temporary is indistinguishable from a dead one's."""
    names = []
    for tmp in sorted(Path(folder).glob(".*.tmp")):
        if tmp.is_dir() and not tmp.is_symlink():
            shutil.rmtree(tmp)
        else:
            tmp.unlink()
        names.append(tmp.name)
    return names


def new_folder(target: str | os.PathLike) -> Path:
    """A fresh temporary folder beside ``target`` (same file system, so that
    :func:`replace_folder` can rename it into place), with normal permissions."""
    target = Path(target).absolute()
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent))
    os.chmod(tmp, 0o777 & ~_umask())
    return tmp


def replace_folder(tmp: str | os.PathLike, target: str | os.PathLike) -> Path:
    """Move the finished folder ``tmp`` to ``target``; an existing ``target`` (checked by
    :func:`check_output_folder` first) is renamed aside, then deleted. Between the two
    renames a crash leaves the old folder under ``.NAME.old-*`` beside the target."""
    tmp, target = Path(tmp), Path(target).absolute()
    old = None
    if target.exists():
        if any(target.iterdir()):
            old = Path(tempfile.mkdtemp(prefix=f".{target.name}.old-", dir=target.parent))
            os.replace(target, old / "folder")
        else:
            target.rmdir()
    os.replace(tmp, target)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)
    return target


@contextmanager
def locked(path: str | os.PathLike) -> Iterator[None]:
    """Hold an exclusive lock on ``PATH.lock`` (blocking): processes building the same cache
    entry wait for each other. Check again for the entry after acquiring the lock."""
    lock = Path(path).with_name(Path(path).name + ".lock")
    lock.parent.mkdir(parents=True, exist_ok=True)
    with open(lock, "a") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


class FolderLock:
    """An exclusive lock on a folder itself (``flock`` on the directory), held by one writer.

    The lock is the folder's own inode, so nothing is left beside or inside it; the kernel
    releases it when the holder exits, however it dies, so a dead process's lock is taken
    over by the next one without any clean-up. ``wait`` False refuses a folder another
    process holds (:class:`FolderInUseError`); True blocks until it is free (a sweep's
    trial waits for a stray worker of an earlier driver). Use as a context manager, or
    :meth:`acquire` and :meth:`release`."""

    def __init__(self, folder: str | os.PathLike, *, kind: str = "folder", wait: bool = False):
        self.folder = Path(folder)
        self.kind = kind
        self.wait = wait
        self._fd: int | None = None

    @property
    def held(self) -> bool:
        return self._fd is not None

    def acquire(self) -> FolderLock:
        """Take the lock of the existing folder; refuses (or waits) while another holds it."""
        if self._fd is not None:
            return self
        fd = os.open(self.folder, os.O_RDONLY | os.O_DIRECTORY)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | (0 if self.wait else fcntl.LOCK_NB))
        except BlockingIOError:
            os.close(fd)
            raise FolderInUseError(
                f"{self.folder} is in use: another process is writing this {self.kind} right "
                "now. Wait for it to finish (or stop it), then run the command again"
            ) from None
        except BaseException:
            os.close(fd)
            raise
        self._fd = fd
        return self

    def release(self) -> None:
        if self._fd is not None:
            os.close(self._fd)  # closing the descriptor drops the flock
            self._fd = None

    def __enter__(self) -> FolderLock:
        return self.acquire()

    def __exit__(self, *exc: object) -> None:
        self.release()

    def __del__(self) -> None:  # a lock that is dropped unreleased must not outlive it
        self.release()
