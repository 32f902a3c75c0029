"""Storage faults that work as root: a folder that refuses writes, and a full disk.

The suite runs as root (CI does), and root ignores permissions: ``chmod 0555`` blocks nothing.
Each fault therefore uses the strongest technique this machine allows, found by trying it at
run time (never assumed), and falls back to injecting the same ``OSError`` in this process at
the write itself, as the kernel raises it:

* a folder that refuses writes: ``chattr +i`` (the kernel refuses to create, rename or remove
  an entry of an immutable folder, for root too: ``EPERM``; needs ``CAP_LINUX_IMMUTABLE`` and
  a file system with the attribute, e.g. ext4 or xfs, not tmpfs or overlayfs); else every
  ``mkdir``/create/rename/remove/link of an entry of the folder raises ``PermissionError(EPERM)``;
* a full disk: a small ``tmpfs`` mounted on the folder and filled to the byte count asked for
  (needs ``CAP_SYS_ADMIN``); else every write into a file under the folder fails with
  ``OSError(ENOSPC)`` (no file name, as the kernel's) once the bytes asked for are written, and
  OpenEXR's writer fails with the text it prints on a full tmpfs (measured:
  ``Failed to write pixel data to image file "x". No space left on device.``).

Both are context managers; ``.technique`` says which one ran (the tests print it).
"""

from __future__ import annotations

import builtins
import contextlib
import errno
import io
import os
import shutil
import subprocess
from pathlib import Path

_WRITE_FLAGS = os.O_WRONLY | os.O_RDWR | os.O_CREAT | os.O_TRUNC | os.O_APPEND


def _real(p) -> Path:
    return Path(os.path.realpath(os.fspath(p)))


def _in(p, folder: Path) -> bool:
    """``p`` (file or folder path) is an entry directly in ``folder``."""
    try:
        return _real(Path(os.fspath(p)).parent) == folder
    except (TypeError, ValueError):
        return False


def _under(p, folder: Path) -> bool:
    try:
        r = _real(p)
    except (TypeError, ValueError):
        return False
    return r == folder or folder in r.parents


def _try(cmd: list[str]) -> bool:
    try:
        return subprocess.run(cmd, capture_output=True, timeout=30).returncode == 0
    except (OSError, subprocess.SubprocessError):
        return False


def immutable_supported(probe_parent: Path) -> bool:
    """Whether ``chattr +i`` makes a folder under ``probe_parent`` refuse a new entry here."""
    probe = probe_parent / ".probe-immutable"
    probe.mkdir(exist_ok=True)
    try:
        if not shutil.which("chattr") or not _try(["chattr", "+i", str(probe)]):
            return False
        try:
            (probe / "x").write_text("x")
        except PermissionError:
            return True
        return False
    finally:
        _try(["chattr", "-i", str(probe)])
        shutil.rmtree(probe, ignore_errors=True)


#: ``SYNTH_TEST_FAULTS=inject`` makes every fault use the in-process injection (what a machine
#: without the capabilities runs), to exercise that path where the real one is available.
FORCE_INJECTION = os.environ.get("SYNTH_TEST_FAULTS", "") == "inject"


class ReadOnlyFolder:
    """``with ReadOnlyFolder(folder) as ro:`` no entry of ``folder`` can be made,
    renamed or removed while the block runs (see the module docstring)."""

    def __init__(self, folder: Path, inject: bool = FORCE_INJECTION) -> None:
        import pytest

        self.folder = _real(folder)
        self.mp = pytest.MonkeyPatch()
        real = not inject and immutable_supported(self.folder.parent)
        self.technique = "chattr +i" if real else "in-process EPERM injection"

    def __enter__(self) -> ReadOnlyFolder:
        if self.technique == "chattr +i":
            assert _try(["chattr", "+i", str(self.folder)]), "chattr +i worked on the probe but not here"
            return self
        folder = self.folder

        def deny(path) -> None:
            raise PermissionError(errno.EPERM, os.strerror(errno.EPERM), os.fspath(path))

        def guard(name: str, *, nargs: int = 1):
            real = getattr(os, name)

            def wrapped(*args, **kwargs):
                for p in args[:nargs]:
                    if _in(p, folder):
                        deny(p)
                return real(*args, **kwargs)

            self.mp.setattr(os, name, wrapped)

        for name in ("mkdir", "rmdir", "unlink", "remove"):
            guard(name)
        for name in ("replace", "rename", "symlink", "link"):
            guard(name, nargs=2)
        real_os_open = os.open

        def os_open(path, flags, *args, **kwargs):
            if flags & _WRITE_FLAGS and _in(path, folder):
                deny(path)
            return real_os_open(path, flags, *args, **kwargs)

        self.mp.setattr(os, "open", os_open)
        real_open = builtins.open

        def open_(file, mode="r", *args, **kwargs):
            if isinstance(file, (str, bytes, os.PathLike)) and any(c in mode for c in "wax+") and _in(file, folder):
                deny(file)
            return real_open(file, mode, *args, **kwargs)

        self.mp.setattr(builtins, "open", open_)
        self.mp.setattr(io, "open", open_)
        return self

    def __exit__(self, *exc) -> None:
        if self.technique == "chattr +i":
            _try(["chattr", "-i", str(self.folder)])
        else:
            self.mp.undo()


class _FullFile(io.RawIOBase):
    """A write-only file whose writes fail with ENOSPC once the shared budget is spent."""

    def __init__(self, real, disk: FullDisk) -> None:
        self.real, self.disk = real, disk

    def writable(self) -> bool:
        return True

    def write(self, b) -> int:
        n = len(memoryview(b).cast("B"))
        room = self.disk.budget
        if n > room:
            if room > 0:
                self.real.write(bytes(memoryview(b).cast("B")[:room]))
                self.disk.budget = 0
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        self.disk.budget -= n
        return self.real.write(b)

    def close(self) -> None:
        with contextlib.suppress(Exception):
            self.real.close()
        super().close()


class FullDisk:
    """``with FullDisk(folder) as disk:`` ``folder`` (empty, made here) is a disk of
    its own; ``disk.fill(leave_bytes)`` fills it so that only ``leave_bytes`` more can be
    written (see the module docstring)."""

    SIZE = "64m"

    def __init__(self, folder: Path, inject: bool = FORCE_INJECTION) -> None:
        import pytest

        folder.mkdir(parents=True, exist_ok=True)
        self.folder = _real(folder)
        self.mp = pytest.MonkeyPatch()
        self.budget = 1 << 62
        self.mounted = not inject and _try(["mount", "-t", "tmpfs", "-o", f"size={self.SIZE}", "tmpfs",
                                            str(self.folder)])
        self.technique = "tmpfs" if self.mounted else "in-process ENOSPC injection"

    def __enter__(self) -> FullDisk:
        if self.mounted:
            return self
        disk, folder = self, self.folder
        real_open = builtins.open

        def open_(file, mode="r", *args, **kwargs):
            if not (isinstance(file, (str, bytes, os.PathLike)) and any(c in mode for c in "wax+")
                    and _under(file, folder)):
                return real_open(file, mode, *args, **kwargs)
            bmode = mode.replace("t", "") + ("" if "b" in mode else "b")
            raw = _FullFile(real_open(file, bmode), disk)
            if "b" in mode:
                return raw
            return io.TextIOWrapper(io.BufferedWriter(raw), encoding=kwargs.get("encoding") or "utf-8",
                                    newline=kwargs.get("newline"))

        self.mp.setattr(builtins, "open", open_)
        self.mp.setattr(io, "open", open_)
        import synth.io.exr as exr

        real_exr = exr.OpenEXR

        class _File:
            def __init__(self, *args, **kwargs) -> None:
                self._f = real_exr.File(*args, **kwargs)

            def write(self, path) -> None:
                self._f.write(path)
                if _under(path, folder):  # what the kernel would have let through
                    size = os.path.getsize(path)
                    if size > disk.budget:
                        os.truncate(path, disk.budget)
                        disk.budget = 0
                        raise RuntimeError(f'Failed to write pixel data to image file "{path}". '
                                           f'No space left on device.')
                    disk.budget -= size

            def __getattr__(self, name):
                return getattr(self._f, name)

        class _OpenEXR:
            File = _File

            def __getattr__(self, name):
                return getattr(real_exr, name)

        self.mp.setattr(exr, "OpenEXR", _OpenEXR())
        return self

    def fill(self, leave_bytes: int) -> None:
        """Leave room for only ``leave_bytes`` more bytes."""
        if not self.mounted:
            self.budget = int(leave_bytes)
            return
        free = shutil.disk_usage(self.folder).free
        with builtins.open(self.folder / ".filler", "wb") as f:
            f.write(b"\0" * max(0, free - int(leave_bytes)))

    def free(self) -> None:
        """Room again (the filler removed, the budget unbounded)."""
        self.budget = 1 << 62
        with contextlib.suppress(FileNotFoundError):
            (self.folder / ".filler").unlink()

    def __exit__(self, *exc) -> None:
        if self.mounted:
            _try(["umount", "-l", str(self.folder)])
        else:
            self.mp.undo()


def exit_after(seconds: float) -> float:
    """A pool task that returns at once for 0 and otherwise kills its worker process after
    ``seconds`` (a crash in native code, as the pool sees it)."""
    import time

    if seconds:
        time.sleep(seconds)
        os._exit(3)
    return seconds
