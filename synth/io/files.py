"""Whole-file writes whose errors name the file, and the words for a storage error.

The operating system leaves ``OSError.filename`` unset when a *write* fails (only ``open``
sets it), numpy's ``tofile`` reports a short write as "921600 requested and 273376 written"
without an errno, and OpenEXR turns a full disk into a ``RuntimeError``. Every writer of synth
goes through :func:`write_bytes` (or names its file with :func:`naming_file`), so that a full
disk or a read-only folder always comes out as an ``OSError`` with its errno and the path of
the file being written; :func:`storage_hint` says what to do about it.
"""

from __future__ import annotations

import contextlib
import errno
import os
from collections.abc import Iterator

__all__ = ["FULL_DISK_ERRNOS", "NOT_WRITABLE_ERRNOS", "naming_file", "os_reason", "storage_hint", "with_filename",
           "write_bytes", "write_text"]

#: errno values of a storage that has no room left.
FULL_DISK_ERRNOS = frozenset(e for e in (errno.ENOSPC, getattr(errno, "EDQUOT", None)) if e is not None)
#: errno values of a folder that refuses writes (permissions, a read-only mount, an immutable folder).
NOT_WRITABLE_ERRNOS = frozenset((errno.EACCES, errno.EPERM, errno.EROFS))


def os_reason(exc: OSError) -> str:
    """``"Permission denied (EACCES)"``: the reason of an OS error with its errno name."""
    code = errno.errorcode.get(exc.errno, "") if exc.errno is not None else ""
    reason = exc.strerror or str(exc) or type(exc).__name__
    return reason + (f" ({code})" if code else "")


def storage_hint(exc: OSError) -> str:
    """What a full disk or an unwritable folder means for the user ('' for other errors)."""
    if exc.errno in FULL_DISK_ERRNOS:
        return "the disk is full"
    if exc.errno in NOT_WRITABLE_ERRNOS or isinstance(exc, PermissionError):
        return "the folder is not writable (check its permissions, or choose another output)"
    return ""


def with_filename(exc: OSError, path: str | os.PathLike[str]) -> OSError:
    """``exc`` with ``filename`` set to ``path`` when the OS left it unset (same errno and class)."""
    if exc.filename:
        return exc
    new = type(exc)(exc.errno, exc.strerror or str(exc) or type(exc).__name__, os.fspath(path))
    new.__traceback__ = exc.__traceback__
    return new


@contextlib.contextmanager
def naming_file(path: str | os.PathLike[str]) -> Iterator[None]:
    """Inside the block, an ``OSError`` without a file name gets ``path`` as its file name."""
    try:
        yield
    except OSError as exc:
        raise with_filename(exc, path) from None


def write_bytes(path: str | os.PathLike[str], data: bytes | bytearray | memoryview) -> None:
    """Write ``data`` as the whole content of ``path``; an ``OSError`` names ``path``."""
    with naming_file(path), open(path, "wb") as f:
        f.write(data)


def write_text(path: str | os.PathLike[str], text: str) -> None:
    """:func:`write_bytes` of ``text`` as UTF-8 with ``\\n`` line ends."""
    write_bytes(path, text.encode("utf-8"))
