"""Mitsuba/Dr.Jit backend selection: libLLVM discovery and the lazy variant choice.

Nothing here runs at import time. :func:`mitsuba` returns the ``mitsuba`` module with a variant
set, choosing it on first use: ``cuda_ad_spectral`` when a CUDA GPU is usable,
``llvm_ad_spectral`` when a libLLVM >= 16 is found, ``scalar_spectral`` otherwise (about 10x
slower). ``SYNTH_VARIANT`` forces a variant.

**One kernel cache per process.** Dr.Jit caches compiled kernels on disk (``~/.drjit`` by default),
and OptiX keeps its cache database there too; processes sharing one cache directory can fail
(``OPTIX_ERROR_DISK_CACHE_DATABASE_ERROR``, drjit issues #115 and #130). Before Dr.Jit starts,
:func:`claim_kernel_cache_dir` gives each process a cache directory of its own,
``<base>/<host>-<slot>``, where ``<slot>`` is the first slot whose lock file no other live process
holds (an ``flock`` kept for the process's life), so a pool worker or a Ray worker reuses a warm
cache of an earlier run but never shares one with a running process. ``DRJIT_CACHE_DIR`` set by
the user is kept as it is; ``SYNTH_KERNEL_CACHE`` sets the base (default
``$XDG_CACHE_HOME/synth/drjit``, i.e. ``~/.cache/synth/drjit``).
"""

from __future__ import annotations

import ctypes.util
import glob
import os
import re
import shutil
import subprocess
from functools import lru_cache
from pathlib import Path
from types import ModuleType

from synth.errors import SynthError

MIN_LLVM_MAJOR = 16
VARIANT_PREFERENCE = ("cuda_ad_spectral", "llvm_ad_spectral", "scalar_spectral")

LLVM_INSTALL_HINT = (
    "Dr.Jit's LLVM backend needs libLLVM >= 16 (LLVM 14/15 crash with 'Cannot select fminimum'). "
    "Install one with `apt-get install libllvm19` (Debian/Ubuntu) and, if it is not found "
    "automatically, point DRJIT_LIBLLVM_PATH at its libLLVM-19.so (`dpkg -L libllvm19`)."
)


class BackendError(SynthError):
    """No usable Mitsuba variant could be set up."""


def _llvm_major(path: str) -> int | None:
    m = re.search(r"LLVM[-.]?(\d+)", os.path.basename(path))
    return int(m.group(1)) if m else None


def find_libllvm(min_major: int = MIN_LLVM_MAJOR) -> str | None:
    """Return the path of the newest libLLVM with major version >= ``min_major``, or None.

    Looks at ``DRJIT_LIBLLVM_PATH`` first, then the usual Debian/Ubuntu/Homebrew locations and
    ``dpkg -L libllvmNN``.
    """
    env = os.environ.get("DRJIT_LIBLLVM_PATH")
    if env and Path(env).exists():
        major = _llvm_major(env)
        if major is None or major >= min_major:
            return env
    candidates: list[str] = []
    for pattern in (
        "/usr/lib/x86_64-linux-gnu/libLLVM-*.so*",
        "/usr/lib/aarch64-linux-gnu/libLLVM-*.so*",
        "/usr/lib/llvm-*/lib/libLLVM-*.so*",
        "/usr/lib/llvm-*/lib/libLLVM.so*",
        "/usr/lib64/libLLVM-*.so*",
        "/usr/local/lib/libLLVM-*.so*",
        "/opt/homebrew/opt/llvm/lib/libLLVM.dylib",
    ):
        candidates.extend(glob.glob(pattern))
    if shutil.which("dpkg"):
        for major in range(30, min_major - 1, -1):
            try:
                out = subprocess.run(
                    ["dpkg", "-L", f"libllvm{major}"], capture_output=True, text=True, timeout=5
                ).stdout
            except (OSError, subprocess.SubprocessError):
                break
            candidates.extend(line for line in out.splitlines() if re.search(r"libLLVM.*\.so", line))
    lib = ctypes.util.find_library("LLVM")
    if lib:
        candidates.append(lib)
    best: tuple[int, str] | None = None
    for c in candidates:
        major = _llvm_major(c)
        if major is None:
            m = re.search(r"llvm-(\d+)", c)
            major = int(m.group(1)) if m else None
        if major is None or major < min_major or not Path(c).exists():
            continue
        if best is None or major > best[0]:
            best = (major, c)
    return best[1] if best else None


#: how many cache slots one host may hold (more processes than this render without a disk cache)
MAX_CACHE_SLOTS = 256
_CLAIMED: list = []  # [(path, open lock file)] of this process


def kernel_cache_base() -> Path:
    """Where the per-process kernel caches live (``$SYNTH_KERNEL_CACHE``, else the XDG cache)."""
    env = os.environ.get("SYNTH_KERNEL_CACHE", "").strip()
    if env:
        return Path(env).expanduser()
    xdg = os.environ.get("XDG_CACHE_HOME", "").strip()
    return (Path(xdg).expanduser() if xdg else Path.home() / ".cache") / "synth" / "drjit"


def claim_kernel_cache_dir() -> str | None:
    """Set ``DRJIT_CACHE_DIR`` to a kernel-cache directory no other live process uses (see the
    module docstring) and return it; the user's own ``DRJIT_CACHE_DIR`` is kept. Idempotent;
    call it before Dr.Jit is imported. None (Dr.Jit's default) when no slot can be claimed."""
    import fcntl
    import socket

    if _CLAIMED:
        return str(_CLAIMED[0][0])
    if os.environ.get("DRJIT_CACHE_DIR"):
        return os.environ["DRJIT_CACHE_DIR"]
    host = re.sub(r"[^A-Za-z0-9_.-]", "_", socket.gethostname()) or "host"
    base = kernel_cache_base()
    try:
        base.mkdir(parents=True, exist_ok=True)
    except OSError:
        return None
    for slot in range(MAX_CACHE_SLOTS):
        lock = base / f"{host}-{slot}.lock"
        try:
            fh = open(lock, "a")  # noqa: SIM115 - held open for the process's life
        except OSError:
            return None
        try:
            fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            fh.close()
            continue
        path = base / f"{host}-{slot}"
        path.mkdir(exist_ok=True)
        _CLAIMED.append((path, fh))
        os.environ["DRJIT_CACHE_DIR"] = str(path)
        return str(path)
    return None


def _cuda_available() -> bool:
    if os.environ.get("SYNTH_NO_CUDA"):
        return False
    return ctypes.util.find_library("cuda") is not None or Path("/dev/nvidia0").exists()


@lru_cache(maxsize=1)
def mitsuba() -> ModuleType:
    """Import Mitsuba with a spectral variant set (chosen once per process), with a kernel cache
    of this process's own (:func:`claim_kernel_cache_dir`)."""
    claim_kernel_cache_dir()
    forced = os.environ.get("SYNTH_VARIANT")
    llvm = find_libllvm()
    if llvm:
        os.environ["DRJIT_LIBLLVM_PATH"] = llvm
    import mitsuba as mi

    available = set(mi.variants())
    order = [forced] if forced else list(VARIANT_PREFERENCE)
    errors: list[str] = []
    for variant in order:
        if variant not in available:
            errors.append(f"{variant}: not built into this Mitsuba")
            continue
        if variant.startswith("cuda") and not (forced or _cuda_available()):
            continue
        if variant.startswith("llvm") and not llvm:
            errors.append(f"{variant}: no libLLVM >= {MIN_LLVM_MAJOR} found. {LLVM_INSTALL_HINT}")
            continue
        try:
            mi.set_variant(variant)
            return mi
        except Exception as exc:  # noqa: BLE001 - report every failed variant together
            errors.append(f"{variant}: {exc}")
    raise BackendError("no usable Mitsuba variant:\n  " + "\n  ".join(errors))


def variant_name() -> str:
    """The Mitsuba variant in use (sets one up on first call)."""
    return mitsuba().variant()
