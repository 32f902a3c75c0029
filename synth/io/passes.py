"""Linear light passes on disk (``proj{i}.exr``, ``amb{i}.exr``): encodings and the per-primary
split of the projector pass.

A pass file holds the camera-channel image ``RGB`` (QE-weighted photon radiance, photons s⁻¹ m⁻²
sr⁻¹) and, for the projector pass, the light of each primary (:data:`PRIMARY_SPLITS`,
``export.primary_split``): ``shares`` (the default) stores the red and green primaries' light
summed over the channels as the one-channel layers ``share_r``, ``share_g`` and splits each
channel by the primaries' channel shares on reading (exact where the reflectance is constant
across each LED line); ``channels`` stores them per channel as ``primary_r``, ``primary_g``. In
both the blue primary is the remainder, so the split always sums to ``RGB``. Sweeps re-scale the
primaries (DLP colour sequence, per-primary gains) without a render.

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

from synth.errors import InputFileError
from synth.io.exr import write_exr_file
from synth.registry import Registry

__all__ = ["PASS_ENCODINGS", "PRIMARY_SPLITS", "StoredPass", "primary_channel_shares", "read_pass", "stored_passes", "write_pass"]

F32Array = npt.NDArray[np.float32]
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


@dataclass(frozen=True)
class PrimarySplit:
    """How the per-primary split of a projector pass is stored: ``encode(primaries [3, H, W, 3])
    -> layers`` (name -> [H, W, 3] or [H, W]) and ``decode(total, layers, channel_shares) ->
    primaries``, with ``Σ_k primaries[k] == total`` in both."""

    layers: tuple[str, ...]
    encode: Callable[[np.ndarray], dict[str, np.ndarray]]
    decode: Callable[[F32Array, dict[str, F32Array], np.ndarray | None], F32Array]


def _channels_encode(primaries: np.ndarray) -> dict[str, np.ndarray]:
    return {CHANNEL_LAYERS[0]: primaries[0], CHANNEL_LAYERS[1]: primaries[1]}


def _channels_decode(total: F32Array, layers: dict[str, F32Array], _shares: np.ndarray | None) -> F32Array:
    r, g = layers[CHANNEL_LAYERS[0]], layers[CHANNEL_LAYERS[1]]
    return np.ascontiguousarray(np.stack([r, g, total - r - g]), dtype=np.float32)


def _shares_encode(primaries: np.ndarray) -> dict[str, np.ndarray]:
    p = np.asarray(primaries, dtype=np.float64)
    return {SHARE_LAYERS[0]: p[0].sum(axis=-1), SHARE_LAYERS[1]: p[1].sum(axis=-1)}


def _shares_decode(total: F32Array, layers: dict[str, F32Array], shares: np.ndarray | None) -> F32Array:
    """``P_kc = T_c · w_ck S_k / Σ_j w_cj S_j``: each camera channel's light split between the
    primaries in proportion to their light ``S_k`` (summed over channels; blue the remainder)
    and to the channel's share ``w_ck`` of primary k's light on a surface whose reflectance is
    constant across each LED line (exact there, and the split always sums to the total)."""
    if shares is None:
        raise ValueError("the 'shares' primary split needs the primaries' channel shares")
    t = np.asarray(total, dtype=np.float64)
    s_r, s_g = (np.asarray(layers[n], dtype=np.float64) for n in SHARE_LAYERS)
    s = np.stack([s_r, s_g, t.sum(axis=-1) - s_r - s_g]).clip(min=0.0)  # [3, H, W]
    w = np.asarray(shares, dtype=np.float64)  # [3 primaries, 3 channels]
    part = s[:, :, :, None] * w[:, None, None, :]  # [k, H, W, c]
    den = part.sum(axis=0)
    frac = np.divide(part, den, out=np.broadcast_to(w[:, None, None, :] / w.sum(axis=0), part.shape).copy(),
                     where=den > 0)
    return np.ascontiguousarray(frac * t[None], dtype=np.float32)


CHANNEL_LAYERS = ("primary_r", "primary_g")
SHARE_LAYERS = ("share_r", "share_g")
PRIMARY_LAYERS = CHANNEL_LAYERS  # round-two name

#: ``export.primary_split``: how proj*.exr stores the light of each primary.
PRIMARY_SPLITS: Registry[PrimarySplit] = Registry("primary split")
PRIMARY_SPLITS.add("channels", PrimarySplit(CHANNEL_LAYERS, _channels_encode, _channels_decode))
PRIMARY_SPLITS.add("shares", PrimarySplit(SHARE_LAYERS, _shares_encode, _shares_decode))


def primary_channel_shares(camera_qe_bands: np.ndarray, projector_spd: np.ndarray, wavelength_nm: np.ndarray) -> np.ndarray:
    """``w_ck`` [3 primaries, 3 channels]: the share of camera channel c in the (QE-weighted
    photon) light of primary k on a surface of constant reflectance; rows sum to 1."""
    m = np.array([[np.trapezoid(projector_spd[:, k] * camera_qe_bands[:, c], wavelength_nm) for c in range(3)]
                  for k in range(3)])
    return m / m.sum(axis=1, keepdims=True)


def _split_of(split: str, key: str) -> PrimarySplit:
    return PRIMARY_SPLITS.get_method(split, key=key)


def stored_passes(total: np.ndarray, primaries: np.ndarray | None, encoding: str, split: str = "channels",
                  channel_shares: np.ndarray | None = None) -> StoredPass:
    """What :func:`read_pass` returns for a file :func:`write_pass` writes from these arrays
    (the encoding's rounding, the split's reconstruction), without the file."""
    enc = PASS_ENCODINGS.get_method(encoding, key="export.pass_encoding")
    t = enc.decode(*enc.encode(total))
    if primaries is None:
        return StoredPass(t, None)
    sp = _split_of(split, "export.primary_split")
    layers = {n: enc.decode(*enc.encode(a)) for n, a in sp.encode(primaries).items()}
    return StoredPass(t, sp.decode(t, layers, channel_shares))


def write_pass(path: str | os.PathLike[str], total: np.ndarray, primaries: np.ndarray | None, encoding: str,
               split: str = "channels", channel_shares: np.ndarray | None = None) -> None:
    """Write a pass file (ZIP compression; identical input gives identical bytes). The header
    records the encoding, each layer's scale, the primary split and its channel shares."""
    from synth.io.exr import channel_names

    enc = PASS_ENCODINGS.get_method(encoding, key="export.pass_encoding")
    header: dict = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage,
                    "synth_pass_encoding": encoding}
    layers: dict[str, np.ndarray] = {"RGB": np.asarray(total)}
    if primaries is not None:
        sp = _split_of(split, "export.primary_split")
        layers.update(sp.encode(primaries))
        header["synth_primary_split"] = split
        if split == "shares":
            if channel_shares is None:
                raise ValueError("the 'shares' primary split needs the primaries' channel shares")
            header["synth_primary_channel_shares"] = " ".join(repr(float(x)) for x in np.ravel(channel_shares))
    channels: dict[str, np.ndarray] = {}
    for layer, a in layers.items():
        stored, scale = enc.encode(np.asarray(a))
        if scale is not None:
            header[f"synth_scale_{layer}"] = float(scale)
        if stored.ndim == 2:
            channels[layer] = np.ascontiguousarray(stored)
            continue
        for name, c in zip(channel_names(layer, 3), range(3)):
            channels[name] = np.ascontiguousarray(stored[..., c])
    write_exr_file(os.fspath(path), header, channels)


def read_pass(path: str | os.PathLike[str]) -> StoredPass:
    """Read a pass file of any encoding (round one's plain float32 ``RGB`` files included)."""
    from synth.io.exr import read_exr

    name = os.fspath(path)
    layers = read_exr(name)
    if "RGB" not in layers:
        raise InputFileError(f"{name}: a pass file holds an RGB layer, got {sorted(layers)}")
    header = OpenEXR.File(name).header()
    encoding = str(header.get("synth_pass_encoding", "float32"))
    enc = PASS_ENCODINGS.get_method(encoding, key=f"{name}: synth_pass_encoding")
    split = header.get("synth_primary_split")
    if split is None:  # round two's files: channels when the layers are there
        split = "channels" if all(n in layers for n in CHANNEL_LAYERS) else None
    sp = None if split is None else _split_of(str(split), f"{name}: synth_primary_split")
    wanted = ("RGB", *(sp.layers if sp is not None else ()))
    missing = [n for n in wanted if n not in layers]
    if missing:
        raise InputFileError(f"{name}: the pass file lacks its layers {missing}")
    decoded = {k: enc.decode(layers[k], header.get(f"synth_scale_{k}")) for k in wanted}
    total = decoded.pop("RGB")
    if sp is None:
        return StoredPass(total, None)
    shares = header.get("synth_primary_channel_shares")
    w = None if shares is None else np.array([float(x) for x in str(shares).split()]).reshape(3, 3)
    return StoredPass(total, sp.decode(total, decoded, w))
