"""Portable Float Map (PFM) reader and writer for disparity ground truth.

The layout is the one SceneFlow and Middlebury ship and that RAFT-Stereo and IGEV read
(``core/utils/frame_utils.py::readPFM``): three ASCII header lines, then raw float32 samples.

* line 1: ``Pf`` (one channel) or ``PF`` (three channels, interleaved R, G, B);
* line 2: ``W H`` separated by one space, ended by one newline (their reader matches this line
  with ``^(\\d+)\\s(\\d+)\\s$``, so nothing else may be on it);
* line 3: the scale; its *sign* is the byte order (negative = little endian), its magnitude is
  unused by every stereo loader;
* samples, rows stored **bottom to top** (the first row in the file is the last image row).

Disparity is positive (left image, ``x_right = x_left - d``). Pixels without ground truth are
``+inf``: the dense loaders form ``valid = |d| < 512`` and Middlebury's ``disp0.pfm`` loader
``valid = d < 1e3``, so ``+inf`` is never valid, and it stays non-finite through the resizing in
their augmentors, where a finite sentinel would blend into real disparities. ``0`` would be read as
a valid zero disparity. NaN is refused: it has no meaning in these files.
"""

from __future__ import annotations

import math
import os
from typing import Final

import numpy as np
import numpy.typing as npt

from synth.errors import InputFileError
from synth.io.files import naming_file
from synth.io.text import read_bytes_file

__all__ = ["read_pfm", "write_pfm"]

_MAGIC_CHANNELS: Final[dict[bytes, int]] = {b"Pf": 1, b"PF": 3}
_WHITESPACE: Final[bytes] = b" \t\r\n"


def write_pfm(path: str | os.PathLike[str], array: npt.ArrayLike, scale: float = 1.0) -> None:
    """Write a float32 PFM in the little-endian, bottom-to-top layout the stereo loaders expect.

    Parameters
    ----------
    path
        Output file; the bytes are a pure function of ``array`` and ``scale``.
    array
        ``[H, W]`` (written as ``Pf``) or ``[H, W, 3]`` (written as ``PF``, channels in
        R, G, B order), any floating dtype, stored as float32. Rows are top to bottom, as in any
        image array. Disparity in pixels, ``+inf`` where there is no ground truth; ``+-inf`` is
        kept, NaN is refused.
    scale
        Positive, finite PFM scale factor. It is written negated (``-1.0`` for the default),
        which marks the data as little endian.

    Raises
    ------
    TypeError
        If ``array`` is not of a floating dtype.
    ValueError
        If the shape is not ``[H, W]`` / ``[H, W, 3]``, an axis is empty, the array holds NaN,
        or ``scale`` is not positive and finite.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> p = pathlib.Path(tempfile.mkdtemp()) / "d.pfm"
    >>> write_pfm(p, np.array([[1.0, np.inf]], dtype=np.float32))
    >>> p.read_bytes()[:12]
    b'Pf\\n2 1\\n-1.0\\n'
    """
    arr = np.asarray(array)
    if not np.issubdtype(arr.dtype, np.floating):
        raise TypeError(
            f"write_pfm({os.fspath(path)!r}): array dtype must be floating (float32 is stored), "
            f"got {arr.dtype}"
        )
    if not (arr.ndim == 2 or (arr.ndim == 3 and arr.shape[2] == 3)):
        raise ValueError(
            f"write_pfm({os.fspath(path)!r}): array shape must be [H, W] or [H, W, 3], "
            f"got {list(arr.shape)}"
        )
    if arr.shape[0] == 0 or arr.shape[1] == 0:
        raise ValueError(f"write_pfm({os.fspath(path)!r}): empty image of shape {list(arr.shape)}")
    scale = float(scale)
    if not (math.isfinite(scale) and scale > 0.0):
        raise ValueError(
            f"write_pfm({os.fspath(path)!r}): scale must be positive and finite, got {scale!r}"
        )
    data = arr.astype("<f4", copy=False)
    n_nan = int(np.count_nonzero(np.isnan(data)))
    if n_nan:
        raise ValueError(
            f"write_pfm({os.fspath(path)!r}): array holds {n_nan} NaN value(s) of {data.size}; "
            "use +inf for pixels without ground truth"
        )
    height, width = data.shape[:2]
    magic = b"Pf" if data.ndim == 2 else b"PF"
    # repr() is the shortest exact decimal; the leading '-' declares little-endian samples.
    header = magic + b"\n" + f"{width} {height}\n-{scale!r}\n".encode("ascii")
    # PFM stores the bottom image row first.
    payload = np.ascontiguousarray(data[::-1]).tobytes()
    with naming_file(path), open(path, "wb") as f:
        f.write(header)
        f.write(payload)


def _next_token(buf: bytes, pos: int, path: str, what: str) -> tuple[bytes, int]:
    """Return the next whitespace-delimited header token and the index just after it."""
    n = len(buf)
    while pos < n and buf[pos] in _WHITESPACE:
        pos += 1
    start = pos
    while pos < n and buf[pos] not in _WHITESPACE:
        pos += 1
    if start == pos:
        raise InputFileError(f"{path}: malformed PFM header: missing {what}")
    return buf[start:pos], pos


def read_pfm(path: str | os.PathLike[str]) -> npt.NDArray[np.float32]:
    """Read a PFM file into a top-to-bottom float32 array.

    Either byte order (the sign of the scale) and either kind (``Pf`` / ``PF``) is accepted, and
    the header fields may be separated by any whitespace, as the format allows.

    Parameters
    ----------
    path
        A ``.pfm`` file.

    Returns
    -------
    numpy.ndarray
        float32, native byte order, ``[H, W]`` for ``Pf`` or ``[H, W, 3]`` (R, G, B) for ``PF``;
        row 0 is the top image row. Values are returned as stored (the scale magnitude is not
        applied, as in every stereo loader).

    Raises
    ------
    InputFileError
        (a ``ValueError``) If the path is missing, a folder or unreadable, the file is empty,
        the header is malformed or the sample count does not match ``W * H * channels``;
        the message names the file.
    """
    name = os.fspath(path)
    buf = read_bytes_file(path, "PFM file")
    if not buf:
        raise InputFileError(f"{name}: empty file, expected a PFM file")
    magic, pos = _next_token(buf, 0, name, "the 'Pf'/'PF' identifier")
    if magic not in _MAGIC_CHANNELS:
        raise InputFileError(
            f"{name}: not a PFM file: identifier {magic[:16]!r}, expected b'Pf' or b'PF'"
        )
    channels = _MAGIC_CHANNELS[magic]
    fields: list[int] = []
    for what in ("width", "height"):
        tok, pos = _next_token(buf, pos, name, what)
        if not tok.isdigit() or int(tok) == 0:
            raise InputFileError(
                f"{name}: malformed PFM header: {what} {tok[:32]!r} is not a positive integer"
            )
        fields.append(int(tok))
    width, height = fields
    tok, pos = _next_token(buf, pos, name, "scale")
    try:
        scale = float(tok)
    except ValueError:
        raise InputFileError(
            f"{name}: malformed PFM header: scale {tok[:32]!r} is not a number"
        ) from None
    if scale == 0.0 or not math.isfinite(scale):
        raise InputFileError(
            f"{name}: malformed PFM header: "
            f"scale {tok.decode('ascii', 'replace')} must be non-zero and finite"
        )
    # Exactly one whitespace byte separates the scale from the binary samples.
    if pos >= len(buf) or buf[pos] not in _WHITESPACE:
        raise InputFileError(f"{name}: malformed PFM header: no whitespace after the scale")
    pos += 1
    dtype = np.dtype("<f4" if scale < 0 else ">f4")
    expected = width * height * channels * dtype.itemsize
    got = len(buf) - pos
    if got != expected:
        raise InputFileError(
            f"{name}: PFM data is {got} bytes, expected {expected} "
            f"for {width}x{height}x{channels} float32"
        )
    data = np.frombuffer(buf, dtype=dtype, offset=pos)
    shape = (height, width) if channels == 1 else (height, width, 3)
    # Bottom-to-top in the file -> top-to-bottom in memory; native float32, writable, contiguous.
    return np.ascontiguousarray(data.reshape(shape)[::-1], dtype=np.float32)
