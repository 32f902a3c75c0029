"""Linear light passes on disk (``proj{i}.exr``, ``amb{i}.exr``): encodings and the per-primary
split of the projector pass.

A pass file holds the camera-channel image ``RGB`` (QE-weighted photon radiance, photons s⁻¹ m⁻²
sr⁻¹) and, for the projector pass, the light of the red and green primaries as the layers
``primary_r`` and ``primary_g`` (the blue primary's is ``RGB - primary_r - primary_g``: three
layers carry the three primaries without storing their sum twice). Sweeps re-scale the primaries
(DLP colour sequence, per-primary gains) without a render.

Encodings (:data:`PASS_ENCODINGS`, ``export.pass_encoding``):

* ``float32``: exact (round one's files);
* ``half``: float16 with a power-of-two scale per layer (stored in the header, so exact), i.e.
  a relative precision of 2⁻¹¹ = 0.05 %, far below the shot noise of any pixel the sensor can
  resolve (1 % at 10 000 e⁻); about half the bytes.

``synth generate`` develops its images from exactly what these functions give back
(:func:`stored_passes`), so a sweep of the files reproduces them bit for bit.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import OpenEXR

from synth.registry import Registry

__all__ = ["PASS_ENCODINGS", "StoredPass", "read_pass", "stored_passes", "write_pass"]

F32Array = npt.NDArray[np.float32]
PRIMARY_LAYERS = ("primary_r", "primary_g")
_HALF_MAX = 60000.0  # below float16's 65504, with room for rounding up


@dataclass(frozen=True)
class StoredPass:
    """One pass as stored: the camera-channel image and, for the projector, the per-primary split
    (float32 [3, H, W, 3], primaries R, G, B) or None."""

    total: F32Array
    primaries: F32Array | None = None


@dataclass(frozen=True)
class PassEncoding:
    """``encode(layer float32 [H, W, 3]) -> (stored array, header attributes)`` and its inverse."""

    encode: Callable[[np.ndarray], tuple[np.ndarray, float | None]]
    decode: Callable[[np.ndarray, float | None], F32Array]


def _f32_encode(a: np.ndarray) -> tuple[np.ndarray, None]:
    return np.ascontiguousarray(a, dtype=np.float32), None


def _f32_decode(a: np.ndarray, scale: float | None) -> F32Array:
    return np.ascontiguousarray(a, dtype=np.float32)


def _half_scale(a: np.ndarray) -> float:
    m = float(np.max(np.abs(a))) if a.size else 0.0
    if not math.isfinite(m) or m == 0.0:
        return 1.0
    return float(2.0 ** math.ceil(math.log2(m / _HALF_MAX)))  # a power of two: exact in the header


def _half_encode(a: np.ndarray) -> tuple[np.ndarray, float]:
    s = _half_scale(a)
    return (np.asarray(a, dtype=np.float64) / s).astype(np.float16), s


def _half_decode(a: np.ndarray, scale: float | None) -> F32Array:
    return (a.astype(np.float32) * np.float32(1.0 if scale is None else scale)).astype(np.float32)


PASS_ENCODINGS: Registry[PassEncoding] = Registry("pass encoding")
PASS_ENCODINGS.add("float32", PassEncoding(_f32_encode, _f32_decode))
PASS_ENCODINGS.add("half", PassEncoding(_half_encode, _half_decode))


def _split(primaries: np.ndarray | None) -> dict[str, np.ndarray]:
    if primaries is None:
        return {}
    return {PRIMARY_LAYERS[0]: primaries[0], PRIMARY_LAYERS[1]: primaries[1]}


def _join(total: F32Array, layers: dict[str, F32Array]) -> F32Array | None:
    if not all(n in layers for n in PRIMARY_LAYERS):
        return None
    r, g = layers[PRIMARY_LAYERS[0]], layers[PRIMARY_LAYERS[1]]
    b = total - r - g
    return np.ascontiguousarray(np.stack([r, g, b]), dtype=np.float32)


def stored_passes(total: np.ndarray, primaries: np.ndarray | None, encoding: str) -> StoredPass:
    """What :func:`read_pass` returns for a file :func:`write_pass` writes from these arrays
    (the encoding's rounding, the blue primary taken as the remainder), without the file."""
    enc = PASS_ENCODINGS.get_method(encoding, key="export.pass_encoding")
    t = enc.decode(*enc.encode(total))
    layers = {n: enc.decode(*enc.encode(a)) for n, a in _split(primaries).items()}
    return StoredPass(t, _join(t, layers))


def write_pass(path: str | os.PathLike[str], total: np.ndarray, primaries: np.ndarray | None, encoding: str) -> None:
    """Write a pass file (ZIP compression; identical input gives identical bytes)."""
    from synth.io.exr import channel_names

    enc = PASS_ENCODINGS.get_method(encoding, key="export.pass_encoding")
    header: dict = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage,
                    "synth_pass_encoding": encoding}
    channels: dict[str, np.ndarray] = {}
    for layer, a in {"RGB": total, **_split(primaries)}.items():
        stored, scale = enc.encode(np.asarray(a))
        if scale is not None:
            header[f"synth_scale_{layer}"] = float(scale)
        for name, c in zip(channel_names(layer, 3), range(3)):
            channels[name] = np.ascontiguousarray(stored[..., c])
    OpenEXR.File(header, channels).write(os.fspath(path))


def read_pass(path: str | os.PathLike[str]) -> StoredPass:
    """Read a pass file of any encoding (round one's plain float32 ``RGB`` files included)."""
    from synth.io.exr import read_exr

    name = os.fspath(path)
    layers = read_exr(name)
    if "RGB" not in layers:
        raise ValueError(f"{name}: a pass file holds an RGB layer, got {sorted(layers)}")
    header = OpenEXR.File(name).header()
    encoding = str(header.get("synth_pass_encoding", "float32"))
    enc = PASS_ENCODINGS.get_method(encoding, key=f"{name}: synth_pass_encoding")
    decoded = {k: enc.decode(v, header.get(f"synth_scale_{k}")) for k, v in layers.items()
               if k == "RGB" or k in PRIMARY_LAYERS}
    total = decoded.pop("RGB")
    return StoredPass(total, _join(total, decoded))
