r"""Phase pre-normalization (PPN, paper §3.2, eq. 4): RGB -> wrapped phase, modulation, encoding.

The projected pattern carries three phase-shifted copies in its colour channels (paper eqs. 1-3,
channel order (R, G, B) in arrays):

    B = a + b cos(φ - 2π/3),   G = a + b cos φ,   R = a + b cos(φ + 2π/3).

With I = ρ (a + b cos(...)) + o (reflectance ρ, ambient offset o, equal in the three channels),
the two zero-mean combinations

    X = 2G - R - B = 3 ρ b cos φ,      Y = √3 (B - R) = 3 ρ b sin φ

cancel the offset, and their ratio cancels the gain, so the decoded phase is invariant to
I -> ρ I + o·1. The modulation M = √(X² + Y²) / 3 = ρ b is the confidence.

Decoders (:data:`PHASE_DECODERS`)
---------------------------------
``standard`` (default)
    φ = atan2(√3 (B - R), 2G - R - B), wrapped to (-π, π]. Exact for the assignment above.
``paper``
    The formula as printed in eq. 4, φ_p = tan⁻¹[(2G - R - B) / (R - B)], evaluated with
    ``atan2(2G - R - B, R - B)`` to cover (-π, π]. Substituting the ideal signal,
    R - B = -√3 ρ b sin φ and 2G - R - B = 3 ρ b cos φ, so

        φ_p = atan2(√3 cos φ, -sin φ) = W(φ + π/2),   W(α) = atan2(√3 sin α, cos α),

    because cos(φ + π/2) = -sin φ and sin(φ + π/2) = cos φ. So the paper's phase is the
    standard phase advanced by π/2 and passed through the fixed, monotone, circular warp W (it
    lacks the √3 that balances the two components): W fixes multiples of π/2 and has slope
    dW/dα = √3 / (cos²α + 3 sin²α), between √3 (at α = 0, π) and 1/√3 (at α = ±π/2). Inverse:
    φ = atan2(sin φ_p / √3, cos φ_p) - π/2 (wrapped). It is just as invariant to ρ and o, but
    its phase noise is not uniform in φ (scaled by the local slope of W).

Encodings (:data:`ENCODINGS`)
-----------------------------
Stereo networks pretrained on RGB expect three channels in 0..255. Raw wrapped phase is a
circular quantity: mapped linearly to grey levels it jumps from 0 to 255 at the ±π wrap, which
creates false edges, and any interpolation (resizing, bilinear warping, augmentation) across the
wrap produces meaningless mid-grey values. ``cos_sin_mod`` (the default) stores
(128 + 127 cos φ, 128 + 127 sin φ, 255 M / modulation_full_scale): continuous across the wrap,
interpolation-safe, and the third channel tells the network where the phase is trustworthy;
masked (low-modulation) pixels become the neutral (128, 128, 0). Its third channel is ρ b: it
carries the albedo ρ, so a network fed it sees the surface texture as well as the code.
``cos_sin_visibility`` is phase-only in that sense: its third channel is the fringe visibility
V = M / Ī (Ī = (R + G + B) / 3 = ρ a + o, the mean of the three shifts), which for
I = ρ (a + b cos(...) + e) (e: the ambient light the surface reflects) is b / (a + e): the albedo
cancels, what is left is how strongly the pattern stands out of the ambient light.
``phase_gray`` maps φ linearly
to 0..255 in all three channels (masked -> 0): simple and compatible with the paper's figures,
but it has the wrap discontinuity described above.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np
import numpy.typing as npt

from synth.camera.config import PpnConfig
from synth.errors import ConfigError
from synth.registry import Registry

F32Array = npt.NDArray[np.float32]
U8Array = npt.NDArray[np.uint8]

_SQRT3 = math.sqrt(3.0)

# ------------------------------------------------------------------------------------------
# Decoders
# ------------------------------------------------------------------------------------------

#: ``fn(R, G, B) -> phase`` (float arrays, radians, any range of atan2).
PHASE_DECODERS: Registry[Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]] = Registry(
    "phase decoder"
)


@PHASE_DECODERS.register("standard")
def _decode_standard(r: np.ndarray, g: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.arctan2(_SQRT3 * (b - r), 2 * g - r - b)


@PHASE_DECODERS.register("paper")
def _decode_paper(r: np.ndarray, g: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.arctan2(2 * g - r - b, r - b)


def _wrap_pi(phase: np.ndarray) -> np.ndarray:
    """Map atan2's [-π, π] onto (-π, π] (−π -> π) in place."""
    phase[phase <= -np.pi] = np.pi
    return phase


def _float_rgb(rgb: npt.ArrayLike) -> np.ndarray:
    a = np.asarray(rgb)
    if a.ndim < 1 or a.shape[-1] != 3:
        raise ConfigError(f"expected [..., 3] (R, G, B) input, got shape {a.shape}")
    if not np.issubdtype(a.dtype, np.floating):
        a = a.astype(np.float32)
    return a


def rgb_to_wrapped_phase(rgb: npt.ArrayLike, decoder: str = "standard") -> np.ndarray:
    """Wrapped phase of a three-step RGB signal, radians in (-π, π].

    Parameters
    ----------
    rgb
        [..., 3] (R, G, B), linear. Integer input is used as is (cast to float32).
    decoder
        A key of :data:`PHASE_DECODERS` (``"standard"`` or ``"paper"``).

    Returns
    -------
    [...], the input's float dtype (float32 for integer input).

    >>> p = np.array([0.25, 1.0, 0.25])  # φ = 0: G at its peak, R = B
    >>> float(rgb_to_wrapped_phase(p)), round(float(rgb_to_wrapped_phase(p, "paper")), 6)
    (0.0, 1.570796)
    """
    a = _float_rgb(rgb)
    fn = PHASE_DECODERS.get_method(decoder, key="ppn.decoder")
    phase = np.asarray(fn(a[..., 0], a[..., 1], a[..., 2]))
    if phase.ndim == 0:
        return phase if phase > -np.pi else np.asarray(np.pi, dtype=phase.dtype)
    return _wrap_pi(phase)


def rgb_to_modulation(rgb: npt.ArrayLike) -> np.ndarray:
    """Modulation M = √(3 (B - R)² + (2G - R - B)²) / 3, in the input's units.

    Equals ρ b for I = ρ (a + b cos(...)) + o; independent of the decoder.

    >>> round(float(rgb_to_modulation([0.25, 1.0, 0.25])), 6)
    0.5
    """
    a = _float_rgb(rgb)
    r, g, b = a[..., 0], a[..., 1], a[..., 2]
    return np.hypot(_SQRT3 * (b - r), 2 * g - r - b) / 3


def paper_to_standard_phase(phase_paper: npt.ArrayLike) -> np.ndarray:
    """Invert the paper decoder's warp: φ = atan2(sin φ_p / √3, cos φ_p) - π/2, in (-π, π]."""
    p = np.asarray(phase_paper, dtype=np.float64)
    out = np.arctan2(np.sin(p) / _SQRT3, np.cos(p)) - np.pi / 2
    out = np.angle(np.exp(1j * out))
    return _wrap_pi(np.atleast_1d(out)).reshape(p.shape)


# ------------------------------------------------------------------------------------------
# Config and result
# ------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class PpnResult:
    """Output of :func:`ppn`.

    Attributes
    ----------
    phase_rad
        float32 [H, W], wrapped phase in (-π, π] (set to 0 where masked).
    modulation
        float32 [H, W], M in the linear input's units (>= 0).
    mask
        bool [H, W], True where M >= the threshold (phase valid).
    decoder
        Name of the decoder that produced ``phase_rad``.
    threshold
        The absolute modulation threshold that was applied.
    mean
        float32 [H, W], Ī = (R + G + B) / 3 in the linear input's units (None when not computed).
    """

    phase_rad: F32Array
    modulation: F32Array
    mask: npt.NDArray[np.bool_]
    decoder: str
    threshold: float
    mean: F32Array | None = None

    def info(self) -> dict[str, Any]:
        return {
            "stage": "ppn",
            "decoder": self.decoder,
            "threshold_modulation": self.threshold,
            "valid_fraction": float(self.mask.mean()) if self.mask.size else 0.0,
        }


def ppn(rgb: npt.ArrayLike, cfg: PpnConfig | None = None) -> PpnResult:
    """Phase pre-normalization of one image.

    Parameters
    ----------
    rgb
        [H, W, 3] (R, G, B). Float: linear (or tone-mapped 0..1 with ``cfg.inverse_tone``);
        integer (uint8/uint16): scaled by the dtype max, then ``cfg.inverse_tone`` is undone.
    cfg
        PPN config (default :class:`PpnConfig`).

    Returns
    -------
    :class:`PpnResult`.
    """
    cfg = cfg or PpnConfig()
    a = np.asarray(rgb)
    if a.ndim != 3 or a.shape[2] != 3:
        raise ConfigError(f"ppn: expected an [H, W, 3] (R, G, B) image, got shape {a.shape}")
    if np.issubdtype(a.dtype, np.integer) or cfg.inverse_tone != "linear":
        from synth.camera.isp import u8_to_linear

        a = u8_to_linear(a, cfg.inverse_tone, cfg.gamma)
    elif a.dtype not in (np.float32, np.float64):
        a = a.astype(np.float32)
    r, g, b = a[..., 0], a[..., 1], a[..., 2]
    y = _SQRT3 * (b - r)
    x = 2 * g - r - b
    modulation = (np.hypot(x, y) / 3).astype(np.float32, copy=False)
    if cfg.decoder == "standard":  # reuse X, Y (fast path; same formula as the registry entry)
        phase = np.arctan2(y, x)
    else:
        phase = PHASE_DECODERS.get_method(cfg.decoder, key="ppn.decoder")(r, g, b)
    phase = _wrap_pi(phase.astype(np.float32, copy=False))
    if cfg.modulation_threshold == "relative":
        threshold = float(cfg.min_modulation * (modulation.max() if modulation.size else 0.0))
    else:
        threshold = float(cfg.min_modulation)
    mask = modulation >= np.float32(threshold)
    # NaN input gives NaN modulation and is masked by the comparison above.
    phase[~mask] = 0.0
    return PpnResult(phase, modulation, mask, cfg.decoder, threshold, np.mean(a, axis=2, dtype=np.float32))


# ------------------------------------------------------------------------------------------
# Encodings
# ------------------------------------------------------------------------------------------

#: ``fn(result, modulation_full_scale) -> uint8 [H, W, 3]``
ENCODINGS: Registry[Callable[[PpnResult, float], U8Array]] = Registry("PPN encoding")


def _mod_u8(result: PpnResult, full_scale: float) -> np.ndarray:
    m = result.modulation * np.float32(255.0 / full_scale)
    np.clip(m, 0, 255, out=m)
    return m


@ENCODINGS.register("cos_sin_mod")
def _enc_cos_sin_mod(result: PpnResult, modulation_full_scale: float) -> U8Array:
    h, w = result.phase_rad.shape
    out = np.empty((h, w, 3), dtype=np.float32)
    np.cos(result.phase_rad, out=out[..., 0])
    np.sin(result.phase_rad, out=out[..., 1])
    out[..., :2] *= np.float32(127.0)
    out[..., :2] += np.float32(128.0)
    out[..., 2] = _mod_u8(result, modulation_full_scale)
    out[~result.mask] = (128.0, 128.0, 0.0)
    np.rint(out, out=out)
    return out.astype(np.uint8)


@ENCODINGS.register("cos_sin_visibility")
def _enc_cos_sin_visibility(result: PpnResult, modulation_full_scale: float) -> U8Array:
    if result.mean is None:
        raise ConfigError("ppn.encoding cos_sin_visibility: the PPN result carries no mean intensity")
    out = _enc_cos_sin_mod(result, modulation_full_scale)
    with np.errstate(divide="ignore", invalid="ignore"):
        v = np.where(result.mean > 0, result.modulation / result.mean, 0.0).astype(np.float32)
    v = np.rint(np.clip(v, 0.0, 1.0) * np.float32(255.0))
    out[..., 2] = np.where(result.mask, v, 0.0).astype(np.uint8)
    return out


@ENCODINGS.register("phase_gray")
def _enc_phase_gray(result: PpnResult, modulation_full_scale: float) -> U8Array:
    v = (result.phase_rad + np.float32(np.pi)) * np.float32(255.0 / (2 * np.pi))
    np.clip(v, 0, 255, out=v)
    v = np.rint(v).astype(np.uint8)
    v[~result.mask] = 0
    return np.repeat(v[..., None], 3, axis=2)


def ppn_to_u8(
    result: PpnResult, encoding: str = "cos_sin_mod", modulation_full_scale: float = 0.5
) -> U8Array:
    """Network-ready uint8 [H, W, 3] encoding of a :class:`PpnResult` (see module docstring)."""
    fn = ENCODINGS.get_method(encoding, key="ppn.encoding")
    return fn(result, float(modulation_full_scale))
