"""One writer per output folder: an advisory lock on ``FOLDER/.synth-lock``.

``synth generate`` and ``synth sweep`` hold the lock of their dataset (sweep) folder for the
whole run, so that a second run into the same ``--out`` (a second ``--resume`` included) is
refused at once with the process that holds it, instead of rendering the same samples twice or
failing later with a misleading message. The lock is ``fcntl.flock`` on the lock file: the
kernel releases it when the process ends in any way (``kill -9`` included), so a stale lock
never blocks a resume. The file itself stays (it names the last holder); it is part of the
dataset layout. On a storage without ``flock`` support the run goes on unlocked.
"""

from __future__ import annotations

import contextlib
import datetime
import errno
import json
import os
import socket
import sys
from collections.abc import Callable, Iterator
from pathlib import Path

from synth.errors import SynthError

__all__ = ["LOCK_FILE", "FolderLockedError", "folder_lock", "lock_holder", "new_locked_folder", "refuse_if_locked"]

#: The lock file in a dataset or sweep folder.
LOCK_FILE = ".synth-lock"


class FolderLockedError(SynthError):
    """Another process holds the folder's lock (exit code 1)."""


def lock_holder(folder: Path) -> str:
    """``"pid 1234 on host x, synth generate, since 2025-01-01 12:00:00"`` from the lock file."""
    try:
        info = json.loads((Path(folder) / LOCK_FILE).read_text(encoding="utf-8"))
        return (f"pid {info['pid']} on {info.get('host', '?')}, `{info.get('command', 'synth')}`, "
                f"since {info.get('since', '?')}")
    except (OSError, ValueError, KeyError, TypeError):
        return "a process that has not written its name yet"


def refuse_if_locked(folder: str | os.PathLike[str], what: str) -> None:
    """Raise :class:`FolderLockedError` naming the holder when another process holds
    ``folder``'s lock (checked without keeping it: what a run or a ``--dry-run`` says first)."""
    import fcntl

    path = Path(folder) / LOCK_FILE
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except BlockingIOError:
        raise FolderLockedError(
            f"{what} {folder}: another synth run is writing it ({lock_holder(Path(folder))}); wait for it to "
            f"finish or stop it, then rerun (with --resume to finish it)") from None
    except OSError:
        pass
    finally:
        os.close(fd)


@contextlib.contextmanager
def folder_lock(folder: str | os.PathLike[str], what: str, command: str) -> Iterator[None]:
    """Hold ``folder``'s lock for the block; another holder is a :class:`FolderLockedError`
    naming it.

    Parameters
    ----------
    folder
        An existing folder (a dataset, a sweep, or the temporary folder that becomes one: the
        lock follows the file through the rename).
    what
        How the user named the folder (``--out``), for the message.
    command
        What the holder runs, recorded for the next one (``synth generate``).
    """
    import fcntl

    path = Path(folder) / LOCK_FILE
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise FolderLockedError(
                f"{what} {folder}: another synth run is writing it ({lock_holder(Path(folder))}); wait for it to "
                f"finish or stop it, then rerun (with --resume to finish it)") from None
        except OSError as exc:
            if exc.errno not in (errno.ENOLCK, errno.EOPNOTSUPP, errno.ENOSYS, errno.EINVAL):
                raise
        info = {"pid": os.getpid(), "host": socket.gethostname(), "command": command,
                "argv": sys.argv[1:], "since": datetime.datetime.now().isoformat(timespec="seconds")}
        os.ftruncate(fd, 0)
        os.pwrite(fd, (json.dumps(info, allow_nan=False) + "\n").encode("utf-8"), 0)
        yield
    finally:
        os.close(fd)  # releases the lock


@contextlib.contextmanager
def new_locked_folder(final: str | os.PathLike[str], what: str, command: str,
                      write_root: Callable[[Path], None]) -> Iterator[None]:
    """Make the new folder ``final`` whole and hold its lock for the block.

    ``write_root(tmp)`` writes the folder's own files into a temporary sibling, which already
    holds the lock; the rename then publishes a complete, locked folder, so a second run that
    finds it is refused by the lock (:class:`FolderLockedError`), and one that raced it to the
    rename is refused naming the winner. Missing parent folders are created (and removed again
    when the folder cannot be made).

    Raises
    ------
    FolderLockedError
        ``final`` appeared meanwhile (another run made it).
    OSError
        From the storage (the temporary folder and the parents made are removed first).
    """
    from synth.io.atomic import FolderExistsError, atomic_folder, make_parents

    final = Path(final)
    created = make_parents(final.parent, what, final, raw=True)
    stack = contextlib.ExitStack()
    try:
        with atomic_folder(final, policy="refuse") as folder:
            stack.enter_context(folder_lock(folder.tmp, what, command))
            write_root(folder.tmp)
    except FolderExistsError:
        stack.close()
        raise FolderLockedError(f"{what} {final}: another run made it meanwhile ({lock_holder(final)}); choose "
                                f"another {what} or wait for that run and use --resume") from None
    except BaseException:
        stack.close()
        for d in reversed(created):
            with contextlib.suppress(OSError):
                d.rmdir()
        raise
    with stack:
        yield
