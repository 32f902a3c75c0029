"""Outputs that appear whole or not at all.

A command writes its output folder as a temporary sibling (``.tmp-<name>-<pid>-<random>``) and
renames it into place when every file is written (:func:`atomic_output_dir`); single files go
through a temporary name in their folder (:func:`atomic_output_files`). When the command fails
(a bad input found half-way, a full disk, Ctrl-C), the temporary is removed, and so is every
parent folder the command created: nothing is left that looks like a finished output. Errors of
the storage become :class:`~synth.errors.OutputError` naming the output as the user gave it.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path

from synth.errors import ConfigError, OutputError
from synth.io.text import os_reason

__all__ = ["OutputFiles", "atomic_output_dir", "atomic_output_files", "make_parents"]


def _storage_error(exc: OSError, what: str, final: Path) -> OutputError:
    where = f" ({exc.filename})" if exc.filename and os.fspath(exc.filename) != os.fspath(final) else ""
    return OutputError(f"cannot write {what} {final}: {os_reason(exc)}{where}")


def make_parents(folder: Path, what: str, final: Path) -> list[Path]:
    """Create ``folder`` and its missing parents; returns the folders created (deepest last)."""
    missing = []
    p = folder
    while not p.exists() and p != p.parent:
        if p.is_symlink():  # a dangling link: mkdir would fail with a confusing message
            break
        missing.append(p)
        p = p.parent
    if p.exists() and not p.is_dir():
        raise OutputError(f"cannot write {what} {final}: {p} is a file, not a folder")
    created = []
    try:
        for d in reversed(missing):
            d.mkdir()
            created.append(d)
    except OSError as exc:
        _remove_created(created)
        raise _storage_error(exc, what, final) from None
    return created


def _remove_created(created: list[Path]) -> None:
    for d in reversed(created):
        try:
            d.rmdir()
        except OSError:
            break


@contextlib.contextmanager
def atomic_output_dir(final: str | os.PathLike[str], what: str = "--out", *, replace: bool = False,
                      merge: bool = False) -> Iterator[Path]:
    """Yield an empty temporary folder beside ``final``; on success it becomes ``final``.

    Parameters
    ----------
    final
        The output folder. It must not exist or be an empty folder, unless ``replace`` (an
        existing folder is swapped out whole and then removed) or ``merge`` (the new files are
        moved into it one by one, replacing files of the same name).
    what
        How the user named it (``--out``), for the messages.

    Raises
    ------
    ConfigError
        ``final`` is a file, or a folder that is not empty (without ``replace``/``merge``).
    OutputError
        The storage refused a write (the temporary folder is removed first).
    """
    final = Path(final)
    if final.exists() and not final.is_dir():
        raise ConfigError(f"{what} {final}: exists and is a file, expected a folder")
    if final.is_dir() and not (replace or merge) and any(final.iterdir()):
        raise ConfigError(f"{what} {final}: exists and is not empty; choose a new folder")
    created = make_parents(final.parent, what, final)
    try:
        tmp = Path(tempfile.mkdtemp(prefix=f".tmp-{final.name}-{os.getpid()}-", dir=final.parent))
    except OSError as exc:
        _remove_created(created)
        raise _storage_error(exc, what, final) from None
    try:
        yield tmp
        if merge and final.is_dir():
            for src in sorted(tmp.iterdir()):
                dst = final / src.name
                if dst.is_dir() and not dst.is_symlink():
                    shutil.rmtree(dst)
                os.replace(src, dst)
            tmp.rmdir()
        elif final.is_dir() and (replace or not any(final.iterdir())):
            old = final.with_name(f".old-{final.name}-{os.getpid()}")
            os.replace(final, old)
            os.replace(tmp, final)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, final)
    except OSError as exc:
        shutil.rmtree(tmp, ignore_errors=True)
        _remove_created(created)
        raise _storage_error(exc, what, final) from None
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        _remove_created(created)
        raise


class OutputFiles:
    """Files written under temporary names and renamed together (see :func:`atomic_output_files`)."""

    def __init__(self, what: str) -> None:
        self.what = what
        self._pending: list[tuple[Path, Path]] = []
        self._created: list[Path] = []

    def path(self, final: str | os.PathLike[str]) -> Path:
        """Where to write ``final`` (a temporary name in its folder, created when missing)."""
        final = Path(final)
        if final.is_dir():
            raise ConfigError(f"{self.what} {final}: is a folder, expected a file name")
        self._created += make_parents(final.parent, self.what, final)
        tmp = final.with_name(f".tmp-{os.getpid()}-{len(self._pending)}-{final.name}")
        self._pending.append((tmp, final))
        return tmp

    def _commit(self) -> None:
        for tmp, final in self._pending:
            os.replace(tmp, final)

    def _discard(self) -> None:
        for tmp, _ in self._pending:
            with contextlib.suppress(OSError):
                tmp.unlink()
        _remove_created(self._created)


@contextlib.contextmanager
def atomic_output_files(what: str = "--out") -> Iterator[OutputFiles]:
    """Write several output files so that they appear together or not at all::

        with atomic_output_files("--out") as out:
            write_ply(out.path(ply_path), xyz, rgb)
            write_png(out.path(png_path), image)
    """
    files = OutputFiles(what)
    try:
        yield files
        files._commit()
    except OSError as exc:
        files._discard()
        final = files._pending[0][1] if files._pending else Path(".")
        raise _storage_error(exc, what, final) from None
    except BaseException:
        files._discard()
        raise
