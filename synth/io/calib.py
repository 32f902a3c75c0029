"""Middlebury 2014 ``calib.txt`` reader and writer.

One ``key=value`` per line, in the order of the 2014 release::

    cam0=[3997.684 0 1176.728; 0 3997.684 1011.728; 0 0 1]
    cam1=[3997.684 0 1307.839; 0 3997.684 1011.728; 0 0 1]
    doffs=131.111
    baseline=193.001
    width=2964
    height=1988
    ndisp=280
    isint=0
    vmin=31
    vmax=257
    dyavg=0
    dymax=0

``cam0``/``cam1`` are the rectified intrinsics of the left/right camera in pixels, ``doffs`` is
``cx1 - cx0`` in pixels, ``baseline`` is in **millimetres**, ``ndisp`` a conservative bound on the
disparity range, ``vmin``/``vmax`` the tight range used for visualisation. Depth follows as
``Z_mm = baseline * f / (d + doffs)`` for a disparity ``d`` in the left view.

Third-party readers parse this file with ``sscanf("cam0=[%f 0 %f; 0 %f %f; 0 0 1]")``, with
``parse("cam0=[{:f} 0 {:f}; ...")`` (which wants a decimal point in every ``{:f}``) or with a
``[\\d.]+`` regex, so the writer keeps the zeros and ones as the literal ``0``/``1``, writes the
other matrix entries, ``doffs`` and ``baseline`` as positional decimals that always carry a point
and never an exponent, and uses the shortest digits that round-trip a float64 exactly.
"""

from __future__ import annotations

import math
import os
import re
from typing import Any, Final

import numpy as np
import numpy.typing as npt

from synth.errors import InputFileError
from synth.io.files import write_bytes
from synth.io.text import read_text_file

__all__ = ["read_calib", "write_calib"]

_INT_KEYS: Final[frozenset[str]] = frozenset({"width", "height", "ndisp", "isint"})
_REQUIRED_KEYS: Final[tuple[str, ...]] = (
    "cam0", "cam1", "doffs", "baseline", "width", "height", "ndisp", "vmin", "vmax",
)
_NUMBER: Final[str] = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
_MATRIX_RE: Final[re.Pattern[str]] = re.compile(
    r"^\[\s*" + r"\s*;\s*".join([r"\s+".join([f"({_NUMBER})"] * 3)] * 3) + r"\s*\]$"
)


def _decimal(x: float, what: str) -> str:
    """Shortest exact positional decimal with a point: 1000.0 -> '1000.0', 0.1 -> '0.1'."""
    x = float(x)
    if not math.isfinite(x):
        raise ValueError(f"write_calib: {what} must be finite, got {x!r}")
    return np.format_float_positional(x, unique=True, trim="0")


def _number(x: float, what: str) -> str:
    """Like :func:`_decimal`, but integral values are written as integers ('31', not '31.0')."""
    x = float(x)
    if not math.isfinite(x):
        raise ValueError(f"write_calib: {what} must be finite, got {x!r}")
    return str(int(x)) if x.is_integer() and abs(x) < 2**53 else _decimal(x, what)


def _positive_int(x: int, what: str) -> int:
    if isinstance(x, bool) or not isinstance(x, (int, np.integer)) or int(x) <= 0:
        raise ValueError(f"write_calib: {what} must be a positive integer, got {x!r}")
    return int(x)


def _matrix(K: npt.ArrayLike, what: str) -> str:
    """Format a pinhole K as Middlebury's ``[fx 0 cx; 0 fy cy; 0 0 1]``."""
    k = np.asarray(K, dtype=np.float64)
    if k.shape != (3, 3):
        raise ValueError(f"write_calib: {what} must be 3x3, got shape {list(k.shape)}")
    if k[0, 1] != 0.0 or k[1, 0] != 0.0 or not np.array_equal(k[2], [0.0, 0.0, 1.0]):
        raise ValueError(
            f"write_calib: {what} must have the form [fx 0 cx; 0 fy cy; 0 0 1] (no skew), "
            f"got {k.tolist()}"
        )
    if not (k[0, 0] > 0 and k[1, 1] > 0):
        raise ValueError(
            f"write_calib: {what} focal lengths must be positive, "
            f"got fx={float(k[0, 0])!r} fy={float(k[1, 1])!r}"
        )
    fx, cx, fy, cy = (_decimal(v, what) for v in (k[0, 0], k[0, 2], k[1, 1], k[1, 2]))
    return f"[{fx} 0 {cx}; 0 {fy} {cy}; 0 0 1]"


def write_calib(
    path: str | os.PathLike[str],
    K0: npt.ArrayLike,
    K1: npt.ArrayLike,
    baseline_mm: float,
    width: int,
    height: int,
    ndisp: int,
    vmin: float,
    vmax: float,
    doffs: float | None = None,
    *,
    dyavg: float = 0.0,
    dymax: float = 0.0,
) -> None:
    """Write a Middlebury 2014 ``calib.txt``.

    Parameters
    ----------
    path
        Output file (ASCII, ``\\n`` line ends).
    K0, K1
        3x3 rectified intrinsics of the left (``cam0``) and right (``cam1``) camera, pixels,
        ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]``.
    baseline_mm
        Camera baseline in millimetres (Middlebury's unit), positive.
    width, height
        Image size in pixels.
    ndisp
        Conservative bound on the disparity range, pixels.
    vmin, vmax
        Tight minimum / maximum disparity, pixels (``vmin <= vmax``).
    doffs
        x-difference of the principal points in pixels; default ``cx1 - cx0``.
    dyavg, dymax
        Average / maximum residual vertical disparity of the rectification, pixels; 0 for an
        ideal synthetic rig.

    Raises
    ------
    ValueError
        For a malformed K, a non-positive size / baseline / ndisp, a non-finite value or
        ``vmin > vmax``.
    """
    k0 = np.asarray(K0, dtype=np.float64)
    k1 = np.asarray(K1, dtype=np.float64)
    cam0 = _matrix(k0, "K0")
    cam1 = _matrix(k1, "K1")
    if not (math.isfinite(float(baseline_mm)) and float(baseline_mm) > 0):
        raise ValueError(
            f"write_calib: baseline_mm must be positive and finite, got {baseline_mm!r}"
        )
    if float(vmin) > float(vmax):
        raise ValueError(f"write_calib: vmin ({vmin!r}) must not exceed vmax ({vmax!r})")
    if doffs is None:
        doffs = float(k1[0, 2] - k0[0, 2])
    lines = [
        f"cam0={cam0}",
        f"cam1={cam1}",
        f"doffs={_decimal(doffs, 'doffs')}",
        f"baseline={_decimal(baseline_mm, 'baseline_mm')}",
        f"width={_positive_int(width, 'width')}",
        f"height={_positive_int(height, 'height')}",
        f"ndisp={_positive_int(ndisp, 'ndisp')}",
        "isint=0",
        f"vmin={_number(vmin, 'vmin')}",
        f"vmax={_number(vmax, 'vmax')}",
        f"dyavg={_number(dyavg, 'dyavg')}",
        f"dymax={_number(dymax, 'dymax')}",
    ]
    write_bytes(path, ("\n".join(lines) + "\n").encode("ascii"))


def read_calib(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Read a Middlebury ``calib.txt`` (2014 layout; 2005/2006-style extra keys are kept).

    Parameters
    ----------
    path
        A ``calib.txt``.

    Returns
    -------
    dict
        ``"K0"``, ``"K1"``: float64 ``[3, 3]`` (from ``cam0``/``cam1``), pixels;
        ``"width"``, ``"height"``, ``"ndisp"``, ``"isint"``: int; ``"doffs"``, ``"baseline"``
        (mm), ``"vmin"``, ``"vmax"``, ``"dyavg"``, ``"dymax"`` and any other key: float.
        Keys appear in file order.

    Raises
    ------
    InputFileError
        (a ``ValueError``) For a missing, unreadable, non-UTF-8 or empty file, a line that is not ``key=value``, a value that does not parse, a duplicate key or
        a missing required key; the message names the file and line.
    """
    name = os.fspath(path)
    text = read_text_file(path, "Middlebury calib.txt")
    if not text.strip():
        raise InputFileError(f"{name}: empty file, expected a Middlebury calib.txt")
    out: dict[str, Any] = {}
    seen: set[str] = set()
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line:
            continue
        key, eq, value = line.partition("=")
        key, value = key.strip(), value.strip()
        if not eq or not key:
            raise InputFileError(f"{name}:{lineno}: expected 'key=value', got {raw!r}")
        if key in seen:
            raise InputFileError(f"{name}:{lineno}: duplicate key {key!r}")
        seen.add(key)
        where = f"{name}:{lineno}: {key}"
        if key in ("cam0", "cam1"):
            m = _MATRIX_RE.match(value)
            if m is None:
                raise InputFileError(
                    f"{where}: expected a 3x3 matrix '[a b c; d e f; g h i]', got {value!r}"
                )
            entries = [float(g) for g in m.groups()]
            if not all(math.isfinite(e) for e in entries):
                raise InputFileError(f"{where}: matrix entries must be finite, got {value!r}")
            out["K0" if key == "cam0" else "K1"] = np.array(entries).reshape(3, 3)
        elif key in _INT_KEYS:
            try:
                number = float(value)
            except ValueError:
                raise InputFileError(f"{where}: expected an integer, got {value!r}") from None
            if not number.is_integer():
                raise InputFileError(f"{where}: expected an integer, got {value!r}")
            out[key] = int(number)
        else:
            try:
                out[key] = float(value)
            except ValueError:
                raise InputFileError(f"{where}: expected a number, got {value!r}") from None
            if not math.isfinite(out[key]):
                raise InputFileError(f"{where}: expected a finite number, got {value!r}")
    missing = [k for k in _REQUIRED_KEYS if k not in seen]
    if missing:
        raise InputFileError(f"{name}: missing calib key(s) {missing}")
    return out
