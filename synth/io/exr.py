"""OpenEXR reader and writer for linear passes (radiance, depth, normals, masks as floats).

Built on the ``OpenEXR`` Python package (>= 3.3, the ``OpenEXR.File`` API). What that package
does, and what we rely on or work around here:

* A channel dict maps a name to a ``[H, W]`` array (one EXR channel) or ``[H, W, C]``; for the
  latter it invents names (``RGB`` -> ``R, G, B``; ``foo`` -> ``foo.R, foo.G, foo.B``). We split
  multi-channel arrays ourselves with the same names, so the file layout is explicit here.
* It reads the memory of non-contiguous arrays as if they were contiguous (a strided slice is
  written as garbage, silently), so every channel is made C-contiguous before writing.
* The file stores channels sorted by name whatever the dict order, and two writes of the same
  data give identical bytes (no time stamp in the header).
* float32 -> ``FLOAT``, float16 -> ``HALF``, uint32 -> ``UINT``; float64 and signed ints are
  rejected by the package, so floating input is cast to float32 (or float16 with ``half=True``).
"""

from __future__ import annotations

import errno
import os
from collections.abc import Mapping
from typing import Final, Literal

import numpy as np
import numpy.typing as npt
import OpenEXR

from synth.errors import InputFileError
from synth.io.files import NOT_WRITABLE_ERRNOS, FULL_DISK_ERRNOS
from synth.io.native_output import captured_native_output
from synth.registry import Registry

__all__ = ["EXR_COMPRESSIONS", "ExrCompression", "read_exr", "write_exr"]

ExrCompression = Literal["none", "rle", "zips", "zip", "piz"]

#: Lossless EXR compressions by name (the lossy ones, pxr24/b44/dwa, would break exact round trips).
EXR_COMPRESSIONS: Registry[OpenEXR.Compression] = Registry("EXR compression")
EXR_COMPRESSIONS.add("none", OpenEXR.NO_COMPRESSION)
EXR_COMPRESSIONS.add("rle", OpenEXR.RLE_COMPRESSION)
EXR_COMPRESSIONS.add("zips", OpenEXR.ZIPS_COMPRESSION)
EXR_COMPRESSIONS.add("zip", OpenEXR.ZIP_COMPRESSION)
EXR_COMPRESSIONS.add("piz", OpenEXR.PIZ_COMPRESSION)

# Suffixes for the channels of an [H, W, C] array, in array order.
_SUFFIXES: Final[dict[int, tuple[str, ...]]] = {3: ("R", "G", "B"), 4: ("R", "G", "B", "A")}
# Layer names whose channels are stored without a prefix (the EXR convention for colour).
_BARE_LAYERS: Final[dict[str, int]] = {"RGB": 3, "RGBA": 4}


def channel_names(layer: str, n: int) -> tuple[str, ...]:
    """The EXR channel names of an [H, W, n] layer (bare R, G, B[, A] for "RGB"/"RGBA")."""
    suffixes = _SUFFIXES[n]
    if _BARE_LAYERS.get(layer) == n:
        return suffixes
    return tuple(f"{layer}.{s}" for s in suffixes)


def write_exr(
    path: str | os.PathLike[str],
    channels: Mapping[str, npt.ArrayLike],
    *,
    half: bool = False,
    compression: ExrCompression = "zip",
) -> None:
    """Write a single-part scanline EXR.

    Parameters
    ----------
    path
        Output file. Identical input gives identical bytes.
    channels
        Layer name -> array, all with the same ``H, W``:

        * ``[H, W]``: one channel called ``name``;
        * ``[H, W, 3]`` / ``[H, W, 4]``: channels ``name.R, name.G, name.B[, name.A]``, or bare
          ``R, G, B[, A]`` when the name is ``"RGB"`` / ``"RGBA"``.

        Floating dtypes are stored as float32 (``FLOAT``), uint32 as ``UINT``. Values are linear
        and unitless to this writer; the caller's names should carry units.
    half
        Store floating channels as float16 (``HALF``): relative error up to 2**-11, range
        about +-65504 (larger values become inf).
    compression
        One of :data:`EXR_COMPRESSIONS` (all lossless).

    Raises
    ------
    TypeError
        For a dtype other than floating or uint32.
    ValueError
        For no channels, mismatched or bad shapes, or two layers that map to the same EXR
        channel name.
    synth.errors.ConfigError
        For an unknown compression name.
    """
    name = os.fspath(path)
    comp = EXR_COMPRESSIONS.get_method(compression, key="compression")
    if not channels:
        raise ValueError(f"write_exr({name!r}): no channels given")
    out: dict[str, np.ndarray] = {}
    size: tuple[int, int] | None = None
    for layer, value in channels.items():
        arr = np.asarray(value)
        if not isinstance(layer, str) or not layer:
            raise ValueError(
                f"write_exr({name!r}): channel names must be non-empty strings, got {layer!r}"
            )
        if np.issubdtype(arr.dtype, np.floating):
            arr = arr.astype(np.float16 if half else np.float32, copy=False)
        elif arr.dtype != np.uint32:
            raise TypeError(
                f"write_exr({name!r}): channel {layer!r} has dtype {arr.dtype}; "
                "expected a floating dtype or uint32"
            )
        if arr.ndim == 2:
            names: tuple[str, ...] = (layer,)
            planes = [arr]
        elif arr.ndim == 3 and arr.shape[2] in _SUFFIXES:
            names = channel_names(layer, arr.shape[2])
            planes = [arr[..., i] for i in range(arr.shape[2])]
        else:
            raise ValueError(
                f"write_exr({name!r}): channel {layer!r} has shape {list(arr.shape)}; "
                "expected [H, W], [H, W, 3] or [H, W, 4]"
            )
        hw = (int(arr.shape[0]), int(arr.shape[1]))
        if hw[0] == 0 or hw[1] == 0:
            raise ValueError(
                f"write_exr({name!r}): channel {layer!r} is empty, shape {list(arr.shape)}"
            )
        if size is None:
            size = hw
        elif hw != size:
            raise ValueError(
                f"write_exr({name!r}): channel {layer!r} is {hw[0]}x{hw[1]} (HxW) "
                f"but earlier channels are {size[0]}x{size[1]}"
            )
        for channel_name, plane in zip(names, planes):
            if channel_name in out:
                raise ValueError(
                    f"write_exr({name!r}): EXR channel {channel_name!r} is given twice"
                )
            out[channel_name] = np.ascontiguousarray(plane)
    header = {"compression": comp, "type": OpenEXR.scanlineimage}
    write_exr_file(name, header, out)


#: errno values whose ``strerror`` OpenEXR puts into the message of a failed write.
_EXR_WRITE_ERRNOS = (*sorted(FULL_DISK_ERRNOS), *sorted(NOT_WRITABLE_ERRNOS), errno.ENOENT, errno.ENOTDIR, errno.EIO)


def write_exr_file(path: str, header: dict, channels: dict[str, np.ndarray]) -> None:
    """``OpenEXR.File(header, channels).write(path)``, with the library's failure turned into an
    ``OSError`` naming ``path``.

    OpenEXR raises a ``RuntimeError`` whose text ends in the C library's ``strerror`` (measured:
    'Failed to write pixel data to image file "x.exr". No space left on device.' on a full
    tmpfs); the errno is recovered from that text, so that a full disk stops a run as every
    other full-disk write does.
    """
    try:
        OpenEXR.File(header, channels).write(path)
    except RuntimeError as exc:
        text = " ".join(str(exc).split())
        code = next((e for e in _EXR_WRITE_ERRNOS if os.strerror(e) in text), None)
        if code is None:
            raise OSError(errno.EIO, f"OpenEXR could not write the file: {text}", path) from None
        raise OSError(code, os.strerror(code), path) from None


def read_exr(path: str | os.PathLike[str]) -> dict[str, np.ndarray]:
    """Read a single-part EXR into layers, inverting :func:`write_exr`'s channel naming.

    Parameters
    ----------
    path
        An EXR file.

    Returns
    -------
    dict[str, numpy.ndarray]
        Sorted by EXR channel name. Channels ``R, G, B[, A]`` become ``"RGB"`` / ``"RGBA"`` of
        shape ``[H, W, 3|4]``; ``p.R, p.G, p.B[, p.A]`` become ``"p"``; any other channel is
        returned alone as ``[H, W]`` under its full name. Dtypes are as stored: float32,
        float16 or uint32.

    Raises
    ------
    InputFileError
        (a ``ValueError``) If the path is missing, a folder or unreadable, or the file is empty,
        not an OpenEXR file, truncated or corrupt; the message names it (and OpenEXR's reason,
        which the library would otherwise print on the terminal).

    Notes
    -----
    Grouping is by name only, so a ``"RGB"`` layer written next to a separate ``"A"`` channel
    reads back as one ``"RGBA"`` layer. Avoid single-letter names ``R, G, B, A`` for scalars.
    """
    name = os.fspath(path)
    if os.path.isdir(name):
        raise InputFileError(f"{name}: is a folder, expected an OpenEXR file")
    if not os.path.isfile(name):
        raise InputFileError(f"{name}: no such OpenEXR file")
    try:
        size = os.path.getsize(name)
        readable = OpenEXR.isOpenExrFile(name)
    except OSError as exc:
        raise InputFileError(f"{name}: cannot read: {exc.strerror or exc}") from None
    if size == 0:
        raise InputFileError(f"{name}: empty file, expected an OpenEXR file")
    if not readable:
        raise InputFileError(f"{name}: not an OpenEXR file")
    try:
        with captured_native_output() as native:
            flat = {
                ch_name: np.array(ch.pixels)
                for ch_name, ch in OpenEXR.File(name, separate_channels=True).channels().items()
            }
    except (ValueError, RuntimeError, OSError, TypeError) as exc:
        lines = [ln for ln in native.text.splitlines() if "EXR_ERR" in ln] or [native.first_line() or str(exc)]
        why = " ".join(lines[-1].split()).removeprefix(f"{name}: ")[:200]
        raise InputFileError(f"{name}: truncated or corrupt OpenEXR file ({why})") from None
    # Group p.R/p.G/p.B[/p.A] (and bare R/G/B[/A]) back into one [H, W, C] layer.
    prefixes: dict[str, set[str]] = {}
    for ch_name in flat:
        prefix, dot, suffix = ch_name.rpartition(".")
        prefixes.setdefault(prefix if dot else "", set()).add(suffix)
    layers: dict[str, np.ndarray] = {}
    used: set[str] = set()
    for prefix, suffixes in prefixes.items():
        for n, wanted in sorted(_SUFFIXES.items(), reverse=True):
            if set(wanted) <= suffixes:
                layer = ("RGBA" if n == 4 else "RGB") if prefix == "" else prefix
                names = channel_names(layer, n)
                if len({flat[c].dtype for c in names}) != 1:
                    continue
                layers[layer] = np.stack([flat[c] for c in names], axis=-1)
                used.update(names)
                break
    for ch_name, arr in flat.items():
        if ch_name not in used:
            if ch_name in layers:
                raise InputFileError(
                    f"{name}: channel {ch_name!r} clashes with a grouped layer of the same name"
                )
            layers[ch_name] = arr
    return dict(sorted(layers.items()))
