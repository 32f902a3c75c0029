"""PNG writers and reader: 8-bit stereo images, 16-bit data, 0/255 masks.

Channel order in our arrays is (R, G, B); OpenCV's codec wants (B, G, R), so the flip happens
here and nowhere else. The stereo images a trainer reads must be **8-bit**: RAFT-Stereo's and
IGEV's ``read_gen`` open PNGs with PIL and cast with ``np.array(img).astype(np.uint8)``, which
wraps a 16-bit grey PNG modulo 256 (PIL mode ``I;16``), while a 16-bit RGB PNG is reduced by PIL
to its high byte. :func:`write_png_u16` is for our own data (e.g. raw DN), never for ``im0.png``.

Masks follow Middlebury's ``mask0nocc.png``, which their loaders read as ``imread(...) == 255``.

Compression is fixed (:data:`PNG_COMPRESSION_LEVEL`, :data:`PNG_STRATEGY`) so the bytes depend
only on the pixels (and the zlib build). zlib's run-length strategy at level 9 beats its default
string matching on our images and is faster (measured on a 1920x1200 sample: im0.png 2.41 MB
instead of 2.78 at level 3, ppn0.png 3.62 instead of 3.95, raw0.png 3.24 instead of 3.23, masks
8 kB instead of 20; about half the encoding time).
"""

from __future__ import annotations

import os
from typing import Final

import cv2
import numpy as np
import numpy.typing as npt

from synth.errors import InputFileError
from synth.io.native_output import captured_native_output
from synth.io.text import read_bytes_file

__all__ = [
    "PNG_COMPRESSION_LEVEL",
    "PNG_STRATEGY",
    "check_png_complete",
    "read_png",
    "write_mask_png",
    "write_png_u16",
    "write_png_u8",
]

#: zlib level for every PNG we write (0-9); fixed so output bytes are reproducible.
PNG_COMPRESSION_LEVEL: Final[int] = 9
#: zlib strategy for every PNG we write: run-length encoding (see the module docstring).
PNG_STRATEGY: Final[int] = cv2.IMWRITE_PNG_STRATEGY_RLE
_PNG_SIGNATURE: Final[bytes] = b"\x89PNG\r\n\x1a\n"
#: The last 12 bytes of every complete PNG: a zero-length IEND chunk and its CRC.
_PNG_IEND: Final[bytes] = b"\x00\x00\x00\x00IEND\xaeB`\x82"


def _encode(path: str | os.PathLike[str], image: np.ndarray) -> None:
    """Encode ``image`` (cv2 channel order) as PNG and write it to ``path``."""
    ok, buf = cv2.imencode(
        ".png",
        np.ascontiguousarray(image),
        [cv2.IMWRITE_PNG_COMPRESSION, PNG_COMPRESSION_LEVEL, cv2.IMWRITE_PNG_STRATEGY, PNG_STRATEGY],
    )
    if not ok:
        raise OSError(
            f"{os.fspath(path)}: OpenCV failed to encode a PNG of shape {list(image.shape)}"
        )
    with open(path, "wb") as f:
        f.write(buf.tobytes())


def _check(
    func: str,
    path: str | os.PathLike[str],
    arr: np.ndarray,
    dtype: type,
    shapes: str,
    ok: bool,
) -> None:
    """Raise TypeError for a dtype other than ``dtype``, ValueError for a bad or empty shape."""
    if arr.dtype != dtype:
        raise TypeError(
            f"{func}({os.fspath(path)!r}): expected dtype {np.dtype(dtype)}, got {arr.dtype}"
        )
    if not ok:
        raise ValueError(
            f"{func}({os.fspath(path)!r}): expected shape {shapes}, got {list(arr.shape)}"
        )
    if arr.shape[0] == 0 or arr.shape[1] == 0:
        raise ValueError(f"{func}({os.fspath(path)!r}): empty image of shape {list(arr.shape)}")


def write_png_u8(path: str | os.PathLike[str], rgb_u8: npt.NDArray[np.uint8]) -> None:
    """Write an 8-bit RGB image (a stereo view ``im0.png`` / ``im1.png``).

    Parameters
    ----------
    path
        Output file (any name; the format does not depend on the extension).
    rgb_u8
        uint8 ``[H, W, 3]``, channels (R, G, B), display-referred 0..255.

    Raises
    ------
    TypeError
        If the dtype is not uint8 (no silent casting or clipping).
    ValueError
        If the shape is not ``[H, W, 3]``.
    """
    arr = np.asarray(rgb_u8)
    _check("write_png_u8", path, arr, np.uint8, "[H, W, 3]", arr.ndim == 3 and arr.shape[2] == 3)
    _encode(path, arr[..., ::-1])


def write_png_u16(path: str | os.PathLike[str], array: npt.NDArray[np.uint16]) -> None:
    """Write a 16-bit PNG, grey ``[H, W]`` or colour ``[H, W, 3]`` in (R, G, B) order.

    Not for images a trainer reads (see the module docstring): their loader truncates it.

    Raises
    ------
    TypeError
        If the dtype is not uint16.
    ValueError
        If the shape is not ``[H, W]`` or ``[H, W, 3]``.
    """
    arr = np.asarray(array)
    _check(
        "write_png_u16",
        path,
        arr,
        np.uint16,
        "[H, W] or [H, W, 3]",
        arr.ndim == 2 or (arr.ndim == 3 and arr.shape[2] == 3),
    )
    _encode(path, arr if arr.ndim == 2 else arr[..., ::-1])


def write_mask_png(path: str | os.PathLike[str], mask: npt.NDArray[np.bool_]) -> None:
    """Write a boolean mask as an 8-bit single-channel PNG: True -> 255, False -> 0.

    Parameters
    ----------
    mask
        bool ``[H, W]``, e.g. the non-occluded pixels (Middlebury ``mask0nocc.png``).

    Raises
    ------
    TypeError
        If the dtype is not bool (a 0/1 uint8 array would be ambiguous with 0/255).
    ValueError
        If the shape is not ``[H, W]``.
    """
    arr = np.asarray(mask)
    _check("write_mask_png", path, arr, np.bool_, "[H, W]", arr.ndim == 2)
    _encode(path, np.where(arr, np.uint8(255), np.uint8(0)))


def read_png(path: str | os.PathLike[str]) -> np.ndarray:
    """Read a PNG, keeping its bit depth and giving colour in (R, G, B[, A]) order.

    Parameters
    ----------
    path
        A PNG file.

    Returns
    -------
    numpy.ndarray
        ``[H, W]`` for grey, ``[H, W, 3]`` RGB or ``[H, W, 4]`` RGBA; uint8 or uint16 as
        stored.

    Raises
    ------
    InputFileError
        (a ``ValueError``) If the path is missing, a folder or unreadable, or the file is empty,
        not a PNG, truncated or corrupt; the message names it (and libpng's reason).
    """
    name = os.fspath(path)
    data = read_bytes_file(path, "PNG file")
    if not data:
        raise InputFileError(f"{name}: empty file, expected a PNG file")
    if not data.startswith(_PNG_SIGNATURE):
        raise InputFileError(f"{name}: not a PNG file (bad signature {data[:8]!r})")
    with captured_native_output(pass_on=False) as native:
        img = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_UNCHANGED)
    if img is None:
        why = native.first_line()
        raise InputFileError(f"{name}: truncated or corrupt PNG, OpenCV could not decode it" + (f" ({why})" if why else ""))
    if img.ndim == 3:
        if img.shape[2] == 3:
            img = cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
        elif img.shape[2] == 4:
            img = cv2.cvtColor(img, cv2.COLOR_BGRA2RGBA)
    return np.ascontiguousarray(img)


def check_png_complete(path: str | os.PathLike[str]) -> None:
    """Cheap check, without decoding, that ``path`` is a whole PNG: the signature at the start
    and the IEND chunk at the end (what a truncated or half-copied file lacks).

    Raises
    ------
    InputFileError
        Missing, a folder, unreadable, empty, not a PNG, or truncated; the message names it.
    """
    name = os.fspath(path)
    if os.path.isdir(name):
        raise InputFileError(f"{name}: is a folder, expected a PNG file")
    try:
        with open(name, "rb") as f:
            head = f.read(8)
            f.seek(0, os.SEEK_END)
            size = f.tell()
            f.seek(max(0, size - len(_PNG_IEND)))
            tail = f.read()
    except FileNotFoundError:
        raise InputFileError(f"{name}: no such PNG file") from None
    except OSError as exc:
        raise InputFileError(f"{name}: cannot read: {exc.strerror or exc}") from None
    if size == 0:
        raise InputFileError(f"{name}: empty file, expected a PNG file")
    if head != _PNG_SIGNATURE:
        raise InputFileError(f"{name}: not a PNG file (bad signature {head!r})")
    if tail != _PNG_IEND:
        raise InputFileError(f"{name}: truncated PNG (no IEND chunk at its end)")
