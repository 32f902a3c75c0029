"""Outputs that appear whole or not at all: the one mechanism of every folder synth writes.

Every folder synth publishes goes through :func:`atomic_folder`: a dataset's sample
(``samples/NNNNNN``, see :func:`synth.dataset.writer.write_sample`), a sweep's variant sample
(:func:`synth.dataset.sweep.develop_variant_sample`) and a command's ``--out``
(:func:`atomic_output_dir`). The folder is written as a temporary sibling (``.tmp-...``, made
with the permissions of the umask, like any folder) and renamed into place when every file is
in it. When the block fails (a bad input found half-way, a full disk, Ctrl-C), the temporary
folder is removed; a ``kill -9`` leaves it, under a ``.tmp-`` name that never looks like a
finished output (``synth generate --resume`` removes a dataset's leftovers).

What happens when the final folder exists at the rename is the caller's choice
(:data:`ExistingPolicy`): refuse, replace it whole, merge into it, or, for a pure function of
its inputs such as a sample, keep it when it is already complete (two writers of the same
sample: an identical complete sample won the race).

:func:`atomic_output_dir` adds what a command's ``--out`` needs: an output that is not empty
is replaced only when it is an earlier output of the same command (its marker file, see
:mod:`synth.io.outputs`), missing parent folders are created and removed again on failure, and
an error of the storage becomes an :class:`~synth.errors.OutputError` naming the output and the
file. Single files go through a temporary name in their folder (:func:`atomic_output_files`).
"""

from __future__ import annotations

import contextlib
import errno
import os
import secrets
import shutil
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from synth.errors import ConfigError, OutputError
from synth.io.files import os_reason, storage_hint

__all__ = ["AtomicFolder", "ExistingPolicy", "FolderExistsError", "OutputFiles", "TMP_PREFIX", "atomic_folder", "atomic_output_dir",
           "atomic_output_files", "make_parents", "make_temp_dir", "storage_error"]

#: Prefix of every temporary folder and file synth writes before the rename.
TMP_PREFIX = ".tmp-"

#: What :func:`atomic_folder` does when the final folder exists at the rename:
#: ``refuse`` (only an empty folder is replaced), ``replace`` (swapped out whole, then removed),
#: ``merge`` (entries moved in one by one, replacing entries of the same name), ``keep_complete``
#: (a complete folder, by the caller's ``complete`` test, is kept and the new one discarded; an
#: incomplete one is refused).
ExistingPolicy = Literal["refuse", "replace", "merge", "keep_complete"]


class FolderExistsError(FileExistsError):
    """The final folder exists and the policy does not allow replacing it."""


def storage_error(exc: OSError, what: str, final: Path) -> OutputError:
    """``cannot write --out X: No space left on device (ENOSPC) (X/.tmp-.../a.png); the disk is full``."""
    where = f" ({exc.filename})" if exc.filename and os.fspath(exc.filename) != os.fspath(final) else ""
    hint = storage_hint(exc)
    return OutputError(f"cannot write {what} {final}: {os_reason(exc)}{where}" + (f"; {hint}" if hint else ""))


def make_parents(folder: Path, what: str, final: Path, *, raw: bool = False) -> list[Path]:
    """Create ``folder`` and its missing parents; returns the folders created (deepest last).
    Errors are :class:`~synth.errors.OutputError` naming ``what`` (``raw``: the ``OSError``)."""
    missing = []
    p = folder
    while not p.exists() and p != p.parent:
        if p.is_symlink():  # a dangling link: mkdir would fail with a confusing message
            break
        missing.append(p)
        p = p.parent
    if p.exists() and not p.is_dir():
        if raw:
            raise NotADirectoryError(errno.ENOTDIR, f"{p} is a file, not a folder", os.fspath(p))
        raise OutputError(f"cannot write {what} {final}: {p} is a file, not a folder")
    created = []
    try:
        for d in reversed(missing):
            try:
                d.mkdir()
            except FileExistsError:
                if d.is_dir():  # "a/.." exists once "a" is made
                    continue
                raise
            created.append(d)
    except OSError as exc:
        _remove_created(created)
        if raw:
            raise
        raise storage_error(exc, what, final) from None
    return created


def _remove_created(created: list[Path]) -> None:
    for d in reversed(created):
        try:
            d.rmdir()
        except OSError:
            break


def make_temp_dir(parent: Path, prefix: str) -> Path:
    """A new empty folder ``parent/<prefix><random>``, with the permissions of the umask (as
    ``mkdir`` makes any folder; ``tempfile.mkdtemp`` would make it 0700)."""
    for _ in range(100):
        p = parent / f"{prefix}{secrets.token_hex(4)}"
        try:
            os.mkdir(p)
            return p
        except FileExistsError:
            continue
    raise FileExistsError(errno.EEXIST, "no free temporary name", os.fspath(parent / prefix))


@dataclass
class AtomicFolder:
    """The folder being written (:attr:`tmp`) and where it goes (:attr:`final`). After the block,
    :attr:`kept_existing` says that ``keep_complete`` found a complete folder and kept it."""

    final: Path
    tmp: Path
    kept_existing: bool = False


def _is_empty_dir(p: Path) -> bool:
    return p.is_dir() and not p.is_symlink() and not any(p.iterdir())


def _publish(folder: AtomicFolder, policy: ExistingPolicy, complete: Callable[[Path], bool] | None) -> None:
    tmp, final = folder.tmp, folder.final
    if policy == "keep_complete" and complete is not None and complete(final):
        shutil.rmtree(tmp, ignore_errors=True)
        folder.kept_existing = True
        return
    exists = final.exists() or final.is_symlink()
    if exists and not _is_empty_dir(final):
        if policy == "merge" and final.is_dir():
            for src in sorted(tmp.iterdir()):
                dst = final / src.name
                if dst.is_dir() and not dst.is_symlink():
                    shutil.rmtree(dst)
                os.replace(src, dst)
            tmp.rmdir()
            return
        if policy == "replace" and final.is_dir():
            old = final.with_name(f".old-{final.name}-{os.getpid()}-{secrets.token_hex(2)}")
            os.replace(final, old)
            os.replace(tmp, final)
            shutil.rmtree(old, ignore_errors=True)
            return
        raise FolderExistsError(errno.EEXIST, "exists and is not empty", os.fspath(final))
    try:
        os.replace(tmp, final)  # onto nothing, or onto an empty folder
    except OSError as exc:
        # another writer got there between the test and the rename: the same rules again
        if exc.errno in (errno.ENOTEMPTY, errno.EEXIST) and policy == "keep_complete" and complete is not None \
                and complete(final):
            shutil.rmtree(tmp, ignore_errors=True)
            folder.kept_existing = True
            return
        if exc.errno in (errno.ENOTEMPTY, errno.EEXIST):
            raise FolderExistsError(errno.EEXIST, "exists and is not empty", os.fspath(final)) from None
        raise


@contextlib.contextmanager
def atomic_folder(final: str | os.PathLike[str], *, tmp_name: str | None = None, policy: ExistingPolicy = "refuse",
                  complete: Callable[[Path], bool] | None = None) -> Iterator[AtomicFolder]:
    """Yield an :class:`AtomicFolder` whose ``tmp`` becomes ``final`` when the block succeeds.

    Parameters
    ----------
    final
        The folder to publish. Its parent must exist.
    tmp_name
        The temporary folder's name in the same parent (a leftover of that name is removed
        first), e.g. ``.tmp-000042-<pid>`` for a sample, which ``--resume`` knows to clean up.
        Default: ``.tmp-<name>-<pid>-<random>``.
    policy, complete
        What to do when ``final`` exists at the rename (:data:`ExistingPolicy`); ``complete``
        tells a complete folder for ``keep_complete``.

    Raises
    ------
    FolderExistsError
        ``final`` exists and ``policy`` does not allow replacing it (the new folder is removed).
    OSError
        From the storage (the temporary folder is removed first).
    """
    final = Path(final)
    if tmp_name is not None:
        tmp = final.with_name(tmp_name)
        if tmp.exists() or tmp.is_symlink():  # a leftover of an earlier process with the same pid
            shutil.rmtree(tmp) if tmp.is_dir() and not tmp.is_symlink() else tmp.unlink()
        os.mkdir(tmp)
    else:
        tmp = make_temp_dir(final.parent, f"{TMP_PREFIX}{final.name}-{os.getpid()}-")
    folder = AtomicFolder(final, tmp)
    try:
        yield folder
        _publish(folder, policy, complete)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


@contextlib.contextmanager
def atomic_output_dir(final: str | os.PathLike[str], what: str = "--out", *, command: str | None = None,
                      replace: bool = False, merge: bool = False) -> Iterator[Path]:
    """Yield an empty temporary folder beside ``final``; on success it becomes ``final``.

    Parameters
    ----------
    final
        The output folder. It must not exist, or be an empty folder, or (with ``command``) hold
        an earlier output of that command (its marker, :func:`synth.io.outputs.is_output_of`),
        which is then replaced whole (``merge``: the new files are moved into it one by one).
    what
        How the user named it (``--out``), for the messages.
    command
        The command writing it (``"pattern"``); its marker is written into the new folder.
    replace, merge
        The caller has decided that a non-empty ``final`` may be replaced whole or merged into
        (e.g. ``export --force`` over another dataset's export); without ``command`` nothing
        else allows it.

    Raises
    ------
    ConfigError
        ``final`` is a file, or a folder that is not empty and not an earlier output of
        ``command``.
    OutputError
        The storage refused a write (the temporary folder is removed first).
    """
    from synth.io.outputs import is_output_of, refuse_special, write_marker

    final = Path(final)
    refuse_special(final, what)
    if (final.exists() or final.is_symlink()) and not final.is_dir():
        raise ConfigError(f"{what} {final}: exists and is a file, expected a folder")
    own = command is not None and final.is_dir() and is_output_of(final, command)
    if final.is_dir() and not (replace or merge or own) and any(final.iterdir()):
        owner = f"an earlier output of synth {command}" if command else "an output of this command"
        raise ConfigError(f"{what} {final}: exists and is not empty, and is not {owner}; choose a new or empty folder "
                          f"(synth never deletes or overwrites what it did not write)")
    policy: ExistingPolicy = "merge" if merge else ("replace" if (replace or own) else "refuse")
    created = make_parents(final.parent, what, final)
    try:
        with atomic_folder(final, policy=policy) as folder:
            if command is not None:
                write_marker(folder.tmp, command)
            yield folder.tmp
    except FolderExistsError:
        _remove_created(created)
        raise ConfigError(f"{what} {final}: appeared and is not empty while this command was writing (another "
                          f"process?); nothing was written") from None
    except OSError as exc:
        _remove_created(created)
        raise storage_error(exc, what, final) from None
    except BaseException:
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
        from synth.io.outputs import refuse_special

        final = Path(final)
        refuse_special(final, self.what)
        if final.is_dir():
            raise ConfigError(f"{self.what} {final}: is a folder, expected a file name")
        self._created += make_parents(final.parent, self.what, final)
        tmp = final.with_name(f"{TMP_PREFIX}{os.getpid()}-{len(self._pending)}-{final.name}")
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

    The caller checks first that an existing file of that name may be replaced
    (:func:`synth.io.outputs.check_file_output`).
    """
    files = OutputFiles(what)
    try:
        yield files
        files._commit()
    except OSError as exc:
        files._discard()
        final = files._pending[0][1] if files._pending else Path(".")
        for tmp, fin in files._pending:  # name the file the user asked for, not its temporary name
            if exc.filename and os.fspath(exc.filename) == os.fspath(tmp):
                final = fin
                exc = type(exc)(exc.errno, exc.strerror or str(exc), os.fspath(fin))
        raise storage_error(exc, what, final) from None
    except BaseException:
        files._discard()
        raise
