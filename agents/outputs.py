"""Where a command writes: its output folder or file, checked before any work, and one run at a
time per output folder.

A command that plays for minutes must not find at the end that it cannot write: so
:func:`output_folder` and :func:`output_file` check (and create) the output before the first
encounter, and raise a :class:`agents.errors.UsageError` that names the path and the option.

Two runs resuming into one folder would each play every missing record and append it twice, so
:func:`folder_lock` takes the folder for the run: a file ``.lock`` holding the process id,
created atomically. While that process lives another run is refused, naming it; a lock left by a
process that is gone (killed, crashed) is taken over with a warning, so a killed run resumes as
before.
"""

from __future__ import annotations

import errno
import os
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from agents.errors import UsageError

LOCK_NAME = ".lock"


def output_folder(path: str | Path, option: str = "--out") -> Path:
    """``path`` as a folder this process can write into, created if it is missing; a UsageError
    naming ``option`` and the path when it is a file or cannot be created or written."""
    folder = Path(path)
    if folder.exists() and not folder.is_dir():
        raise UsageError(f"{option} {folder} is a file; give a folder (it is created if it is missing)")
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise UsageError(f"{option} {folder}: cannot create the folder ({error.strerror})") from None
    if not os.access(folder, os.W_OK | os.X_OK):
        raise UsageError(f"{option} {folder}: the folder is not writable")
    return folder


def output_file(path: str | Path, suffixes: tuple[str, ...], option: str = "--out") -> Path:
    """``path`` as a file this process can write: its suffix one of ``suffixes`` (lower case, with
    the dot), not a folder, in an existing writable folder; a UsageError naming ``option``, the
    path and what is allowed otherwise."""
    file = Path(path)
    if file.suffix.lower() not in suffixes:
        raise UsageError(
            f"{option} {file}: the file must end in {', '.join(suffixes)}, got {file.suffix or 'no suffix'!r}"
        )
    if file.is_dir():
        raise UsageError(f"{option} {file} is a folder; give a file name ending in {', '.join(suffixes)}")
    folder = file.parent
    if not folder.is_dir():
        raise UsageError(f"{option} {file}: the folder {folder} does not exist")
    if not os.access(folder, os.W_OK | os.X_OK) or (file.exists() and not os.access(file, os.W_OK)):
        raise UsageError(f"{option} {file}: not writable")
    return file


def _alive(pid: int) -> bool:
    """Whether a process with this id exists (one of another user counts as alive)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


@contextmanager
def folder_lock(folder: str | Path, option: str = "--out") -> Iterator[Path]:
    """Hold ``folder/.lock`` (with this process id) for the block, and remove it after; a
    UsageError naming the other process while a live one holds it; a lock of a process that is
    gone, or unreadable, is taken over with a warning (see the module docstring)."""
    lock = output_folder(folder, option) / LOCK_NAME
    while True:
        try:
            handle = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            try:
                holder = int(lock.read_text().strip())
            except (OSError, ValueError):
                holder = None
            if holder is not None and holder != os.getpid() and _alive(holder):
                raise UsageError(
                    f"{option} {folder} is in use by another run (process {holder}, {lock}); wait for it to "
                    "finish, or give another folder"
                ) from None
            warnings.warn(
                f"{lock}: taking over the lock of process {holder}, which is no longer running", stacklevel=3
            )
            try:
                lock.unlink()
            except OSError as error:
                if error.errno != errno.ENOENT:
                    raise
            continue
        with os.fdopen(handle, "w") as file:
            file.write(f"{os.getpid()}\n")
        break
    try:
        yield lock
    finally:
        lock.unlink(missing_ok=True)
