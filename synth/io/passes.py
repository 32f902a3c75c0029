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

**Units.** Every pass of every dataset is stored in one unit, named in each file's header
(attribute ``units``): :data:`PASS_UNIT_NAME`, i.e. QE-weighted photon radiance in units of
:data:`PASS_UNIT_PHOTONS` = 10¹⁶ photons s⁻¹ m⁻² sr⁻¹. A plain OpenEXR reader gets the physical
values in that unit; there is no hidden scale (round two's files carried a power-of-two scale per
layer in ``synth_scale_*``; :func:`read_pass` still reads them). The unit puts the passes of the
presets at 1-10³ (a white plane at 1 m under the default projector: about 70), inside the range
of a half float (6·10⁻⁸ to 65 504, i.e. up to 6.5·10²⁰ photons s⁻¹ m⁻² sr⁻¹, which saturates a native
pixel at f/4 within 33 µs).

Encodings (:data:`PASS_ENCODINGS`, ``export.pass_encoding``):

* ``float32``: lossless to one float32 rounding of the division by the unit;
* ``half``: float16 in the pass unit, a relative precision of 2⁻¹¹ = 0.05 % (RMS 0.03 %), far
  below the shot noise of any pixel the sensor resolves (0.56 % at the 32 400 e⁻ full well, so
  ≤ 0.05x the temporal noise); half the bytes. Values beyond the half range are clamped to it
  (an exposure that short saturates every pixel there anyway);
* ``half_noise_matched``: ``half``, with each value rounded to the coarsest float16 step whose
  rounding error (RMS ``step/√12``) stays within :attr:`PassNoise.fraction` of the camera's
  temporal noise ``√(e + σ_d²)`` at the dataset's exposure (``e``: the mean electrons the value
  gives at the exposure cap ``camera.sensor.exposure_s`` through the camera's etendue): the low
  mantissa bits that only the shot noise would fill are zero, so the files compress by about a
  fifth, and they stay physical values in the pass unit that any EXR reader reads. A sweep to a
  longer exposure or a wider aperture than the dataset's raises the ratio as the square root of
  the extra light.

``synth generate`` develops its images from exactly what these functions give back
(:func:`stored_passes`), so a sweep of the files reproduces them bit for bit.
"""

from __future__ import annotations

import functools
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

__all__ = ["PASS_ENCODINGS", "PRIMARY_SPLITS", "PassNoise", "StoredPass", "round_to_noise", "primary_channel_shares", "read_pass", "stored_passes", "write_pass"]

F32Array = npt.NDArray[np.float32]
_HALF_MAX = 65504.0  # the largest finite float16

#: The unit of every stored pass, in photons s^-1 m^-2 sr^-1, and its name in the files' headers.
PASS_UNIT_PHOTONS = 1e16
PASS_UNIT_NAME = "1e16 photons s^-1 m^-2 sr^-1 (QE-weighted photon radiance per camera channel R, G, B)"


@dataclass(frozen=True)
class StoredPass:
    """One pass as stored: the camera-channel image and, for the projector, the per-primary split
    (float32 [3, H, W, 3], primaries R, G, B) or None."""

    total: F32Array
    primaries: F32Array | None = None


@dataclass(frozen=True)
class PassNoise:
    """The camera noise a ``half_noise_matched`` pass is matched to: ``e_per_unit`` mean electrons
    per stored unit (etendue x exposure cap x :data:`PASS_UNIT_PHOTONS`), the temporal dark noise
    ``dark_noise_e`` (e- rms) and the allowed RMS rounding error as a ``fraction`` of the temporal
    noise."""

    e_per_unit: float
    dark_noise_e: float
    fraction: float = 0.1


@dataclass(frozen=True)
class PassEncoding:
    """``encode(layer float32 [H, W, 3] in photons s^-1 m^-2 sr^-1, noise) -> stored array in the
    pass unit`` and ``decode(stored) -> float32 photons s^-1 m^-2 sr^-1``."""

    encode: Callable[[np.ndarray, PassNoise | None], np.ndarray]
    decode: Callable[[np.ndarray], F32Array]
    needs_noise: bool = False


def _to_unit(a: np.ndarray) -> np.ndarray:
    return np.asarray(a, dtype=np.float64) / PASS_UNIT_PHOTONS


def _from_unit(a: np.ndarray) -> F32Array:
    return (np.asarray(a, dtype=np.float64) * PASS_UNIT_PHOTONS).astype(np.float32)


def _f32_encode(a: np.ndarray, noise: PassNoise | None = None) -> np.ndarray:
    return np.ascontiguousarray(_to_unit(a), dtype=np.float32)


def _half_encode(a: np.ndarray, noise: PassNoise | None = None) -> np.ndarray:
    return np.clip(_to_unit(a), -_HALF_MAX, _HALF_MAX).astype(np.float16)


def round_to_noise(h: np.ndarray, noise: PassNoise) -> np.ndarray:
    """Round float16 values ``h`` (pass units) to the coarsest binary step ``2^n x`` their float16
    spacing that is at most ``fraction · √12 · √(e + σ_d²) / e_per_unit``, nearest, ties away
    from zero; the result is float16 with the dropped mantissa bits zero. Each value's rounding
    depends on that value alone, so it is a table over the 65,536 float16 bit patterns
    (:func:`_rounding_table`, built once per noise) looked up per pixel.

    >>> h = np.array([0.0, 1.0, 70.0, 3000.0], np.float16)
    >>> r = round_to_noise(h, PassNoise(e_per_unit=100.0, dark_noise_e=7.2))
    >>> bool(r[0] == 0 and abs(float(r[2]) - 70.0) <= 0.1 * 12**0.5 * (7000 + 7.2**2) ** 0.5 / 100)
    True
    """
    bits = np.ascontiguousarray(h, dtype=np.float16).view(np.uint16)
    return _rounding_table(noise)[bits].view(np.float16)


@functools.lru_cache(maxsize=16)
def _rounding_table(noise: PassNoise) -> np.ndarray:
    """uint16 [65536]: :func:`_round_to_noise_values` of every float16 bit pattern (read-only)."""
    with np.errstate(invalid="ignore", over="ignore"):  # the NaN and inf patterns: never stored values
        table = _round_to_noise_values(np.arange(1 << 16, dtype=np.uint16).view(np.float16), noise).view(np.uint16)
    table.setflags(write=False)
    return table


def _round_to_noise_values(h: np.ndarray, noise: PassNoise) -> np.ndarray:
    """The rounding of :func:`round_to_noise`, value by value."""
    x = h.astype(np.float64)
    e = np.maximum(x, 0.0) * noise.e_per_unit
    allowed = noise.fraction * math.sqrt(12.0) * np.sqrt(e + noise.dark_noise_e**2) / noise.e_per_unit
    bits = h.view(np.uint16).astype(np.int64)
    exponent = (bits >> 10) & 0x1F
    spacing = np.where(exponent > 0, np.ldexp(1.0, exponent - 25), 2.0**-24)  # float16 ulp at x
    with np.errstate(divide="ignore"):
        drop = np.clip(np.floor(np.log2(np.maximum(allowed / spacing, 1e-300))), 0, 10).astype(np.int64)
    magnitude, sign = bits & 0x7FFF, bits & 0x8000
    half_step = np.where(drop > 0, np.left_shift(1, np.maximum(drop - 1, 0)), 0)
    rounded = np.minimum(((magnitude + half_step) >> drop) << drop, 0x7BFF)  # never past the largest finite
    return (sign | rounded).astype(np.uint16).view(np.float16)


def _noise_matched_encode(a: np.ndarray, noise: PassNoise | None) -> np.ndarray:
    if noise is None:
        raise ValueError("the half_noise_matched pass encoding needs the camera's noise (PassNoise)")
    return round_to_noise(_half_encode(a), noise)


PASS_ENCODINGS: Registry[PassEncoding] = Registry("pass encoding")
PASS_ENCODINGS.add("float32", PassEncoding(_f32_encode, _from_unit))
PASS_ENCODINGS.add("half", PassEncoding(_half_encode, _from_unit))
PASS_ENCODINGS.add("half_noise_matched", PassEncoding(_noise_matched_encode, _from_unit, needs_noise=True))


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
                  channel_shares: np.ndarray | None = None, noise: PassNoise | None = None) -> StoredPass:
    """What :func:`read_pass` returns for a file :func:`write_pass` writes from these arrays
    (the encoding's rounding, the split's reconstruction), without the file."""
    enc = PASS_ENCODINGS.get_method(encoding, key="export.pass_encoding")
    t = enc.decode(enc.encode(total, noise))
    if primaries is None:
        return StoredPass(t, None)
    sp = _split_of(split, "export.primary_split")
    layers = {n: enc.decode(enc.encode(a, noise)) for n, a in sp.encode(primaries).items()}
    return StoredPass(t, sp.decode(t, layers, channel_shares))


def write_pass(path: str | os.PathLike[str], total: np.ndarray, primaries: np.ndarray | None, encoding: str,
               split: str = "channels", channel_shares: np.ndarray | None = None,
               noise: PassNoise | None = None) -> None:
    """Write a pass file (PIZ compression: lossless, 9-10 % smaller than ZIP on the noisy half-float
    passes and faster to write; identical input gives identical bytes). The header
    records the unit, the encoding (and the noise it is matched to), the primary split and its
    channel shares."""
    from synth.io.exr import channel_names

    enc = PASS_ENCODINGS.get_method(encoding, key="export.pass_encoding")
    header: dict = {"compression": OpenEXR.PIZ_COMPRESSION, "type": OpenEXR.scanlineimage,
                    "synth_pass_encoding": encoding, "units": PASS_UNIT_NAME}
    if enc.needs_noise and noise is not None:
        header["synth_pass_noise"] = (f"rounding RMS <= {noise.fraction:g} x sqrt(e + {noise.dark_noise_e:g}^2) "
                                      f"at {noise.e_per_unit!r} e- per unit")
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
        stored = enc.encode(np.asarray(a), noise)
        if stored.ndim == 2:
            channels[layer] = np.ascontiguousarray(stored)
            continue
        for name, c in zip(channel_names(layer, 3), range(3)):
            channels[name] = np.ascontiguousarray(stored[..., c])
    write_exr_file(os.fspath(path), header, channels)


def _decode_layer(stored: np.ndarray, header: dict, layer: str) -> F32Array:
    """A stored layer in photons s^-1 m^-2 sr^-1: in the unit its header names (``units``, whose
    first word is the unit in photons s^-1 m^-2 sr^-1: exact in the text, where an EXR float
    attribute would round it to 32 bits); round two's files: times their per-layer power-of-two
    ``synth_scale_<layer>``; round one's plain float32 files: already in photons."""
    units = header.get("units")
    if units is not None:
        try:
            unit = float(str(units).split()[0])
        except (ValueError, IndexError):
            raise InputFileError(f"pass layer {layer}: the header's units {units!r} do not start with a number") from None
        return (np.asarray(stored, dtype=np.float64) * unit).astype(np.float32)
    scale = header.get(f"synth_scale_{layer}")
    return (stored.astype(np.float32) * np.float32(1.0 if scale is None else scale)).astype(np.float32)


def read_pass(path: str | os.PathLike[str]) -> StoredPass:
    """Read a pass file of any encoding (round one's plain float32 ``RGB`` files included)."""
    from synth.io.exr import read_exr

    name = os.fspath(path)
    layers = read_exr(name)
    if "RGB" not in layers:
        raise InputFileError(f"{name}: a pass file holds an RGB layer, got {sorted(layers)}")
    header = OpenEXR.File(name).header()
    encoding = str(header.get("synth_pass_encoding", "float32"))
    PASS_ENCODINGS.get_method(encoding, key=f"{name}: synth_pass_encoding")
    split = header.get("synth_primary_split")
    if split is None:  # round two's files: channels when the layers are there
        split = "channels" if all(n in layers for n in CHANNEL_LAYERS) else None
    sp = None if split is None else _split_of(str(split), f"{name}: synth_primary_split")
    wanted = ("RGB", *(sp.layers if sp is not None else ()))
    missing = [n for n in wanted if n not in layers]
    if missing:
        raise InputFileError(f"{name}: the pass file lacks its layers {missing}")
    decoded = {k: _decode_layer(layers[k], header, k) for k in wanted}
    total = decoded.pop("RGB")
    if sp is None:
        return StoredPass(total, None)
    shares = header.get("synth_primary_channel_shares")
    w = None if shares is None else np.array([float(x) for x in str(shares).split()]).reshape(3, 3)
    return StoredPass(total, sp.decode(total, decoded, w))
