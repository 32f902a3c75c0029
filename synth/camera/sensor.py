"""Camera sensor: QE-weighted photon radiance passes -> electrons -> raw DN (EMVA 1288).

The renderer writes, per camera, two linear passes (projector and ambient), float32 [H, W, 3]
with channels (R, G, B) = ∫ L(λ) QE_k(λ) λ/(h c) dλ: the QE-weighted *photon radiance* in
photons s^-1 m^-2 sr^-1 (L in W m^-2 sr^-1 nm^-1 at the pixel). The spectral crosstalk of the
colour filter array (the overlap of the QE curves) is therefore already inside the passes; this
module adds, in order,

1. :func:`passes_to_electrons`: ``signal = projector_gain * P + ambient_level * A`` and the
   conversion to mean electrons with the etendue of one pixel behind the lens
   (:func:`pixel_etendue_m2_sr`; the optics stage, :mod:`synth.camera.optics`, forms the optical
   image in between: blur, aberrations, distortion, vignetting);
2. :func:`apply_crosstalk`: an extra 3x3 channel mixing (linear in the response, so a sweep needs
   no re-render);
3. :func:`bayer_mosaic`: one channel per pixel after the colour filter layout;
4. :func:`apply_spatial_crosstalk`: energy-preserving leakage to the 4-neighbours of the mosaic;
5. :func:`electrons_to_dn`: the EMVA 1288 linear camera model (shot noise, PRNU/DSNU, dark
   noise, saturation, gain, black level, quantisation).

Crosstalk (steps 2 and 4) is applied to the *mean* electron count, before shot noise. This is
exact and not an approximation: a random, independent redistribution of Poisson-distributed
photo-electrons (thinning and superposition) yields again independent Poisson counts whose means
are the redistributed means.

:func:`simulate_raw` chains all steps. Temporal noise comes from the ``rng`` the caller passes
(seeded from the sample seed and camera index); the fixed patterns (PRNU, DSNU) come from the
camera ``serial`` only, so a camera keeps its pattern across frames and runs.

Defaults are IMX249-like (Sony Pregius, 5.86 µm pixels, 1920x1200, 32.4 ke- full well, 7.2 e-
temporal dark noise, 12-bit ADC).
"""

from __future__ import annotations

import functools
import hashlib
import math
from collections.abc import Callable
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt

from synth.camera.config import SensorConfig
from synth.errors import ConfigError
from synth.registry import Registry

FloatArray = npt.NDArray[np.floating[Any]]
F32Array = npt.NDArray[np.float32]
U16Array = npt.NDArray[np.uint16]

#: Channel index (0=R, 1=G, 2=B) at the 2x2 positions ((0,0), (0,1), (1,0), (1,1)) of each
#: Bayer layout; the layout name lists the colours of the first row, then the second row.
BAYER_LAYOUTS: Registry[tuple[int, int, int, int]] = Registry("Bayer layout")
BAYER_LAYOUTS.add("RGGB", (0, 1, 1, 2))
BAYER_LAYOUTS.add("BGGR", (2, 1, 1, 0))
BAYER_LAYOUTS.add("GRBG", (1, 0, 2, 1))
BAYER_LAYOUTS.add("GBRG", (1, 2, 0, 1))


# ------------------------------------------------------------------------------------------
# Electrons
# ------------------------------------------------------------------------------------------


def pixel_etendue_m2_sr(pixel_pitch_um: float, f_number: float, transmittance: float = 1.0) -> float:
    """Etendue of one square pixel behind a lens, m² sr: ``A_pix · π / (4 N²) · τ``.

    ``N`` is the image-side (working) f-number (see :func:`synth.rig.lens.working_f_number`) and
    the formula is the on-axis irradiance ``E = L π τ / (4 N²)``; off-axis fall-off is the
    relative illumination of the optics stage (:mod:`synth.camera.optics`).

    >>> round(pixel_etendue_m2_sr(5.86, 4.0, 0.9) * 1e12, 4)
    1.5171
    """
    pixel_area_m2 = (pixel_pitch_um * 1e-6) ** 2
    return pixel_area_m2 * math.pi / (4.0 * f_number**2) * transmittance


def _check_pass(name: str, a: npt.ArrayLike) -> np.ndarray:
    arr = np.asarray(a)
    if arr.ndim != 3 or arr.shape[2] != 3:
        raise ConfigError(f"{name}: expected a [H, W, 3] pass, got shape {arr.shape}")
    if not np.issubdtype(arr.dtype, np.floating):
        raise ConfigError(f"{name}: expected a float pass, got dtype {arr.dtype}")
    if not np.isfinite(arr.sum(dtype=np.float64)):
        raise ConfigError(f"{name}: the pass contains NaN or inf")
    return arr


def passes_to_electrons(
    proj: FloatArray | None, amb: FloatArray | None, cfg: SensorConfig, etendue_m2_sr: float
) -> F32Array:
    """Mean photo-electrons per pixel and channel.

    Parameters
    ----------
    proj, amb
        float [H, W, 3], QE-weighted photon radiance (R, G, B), photons s^-1 m^-2 sr^-1; either
        may be None (treated as zero), not both.
    cfg
        Uses ``projector_gain``, ``ambient_level`` and ``exposure_s``.
    etendue_m2_sr
        Of one pixel (:func:`pixel_etendue_m2_sr`).

    Returns
    -------
    float32 [H, W, 3], mean electrons ``(g_p P + g_a A) * etendue * exposure_s`` (no noise).
    """
    if proj is None and amb is None:
        raise ConfigError("passes_to_electrons: give at least one of proj, amb")
    scale = etendue_m2_sr * cfg.exposure_s
    out: np.ndarray | None = None
    for name, a, g in (("proj", proj, cfg.projector_gain), ("amb", amb, cfg.ambient_level)):
        if a is None:
            continue
        arr = _check_pass(name, a)
        k = np.float32(g * scale)
        if out is None:
            out = arr.astype(np.float32, copy=True)
            out *= k
        else:
            if arr.shape != out.shape:
                raise ConfigError(f"proj and amb shapes differ: {out.shape} vs {arr.shape}")
            out += k * arr.astype(np.float32, copy=False)
    assert out is not None
    return out


def exposure_for_fraction(
    signal_photon_radiance: float, cfg: SensorConfig, etendue_m2_sr: float, fraction: float = 0.6
) -> float:
    """Exposure (s) that puts a pixel of the given QE-weighted photon radiance (photons s^-1
    m^-2 sr^-1, already scaled by the gains) at ``fraction`` of the saturation capacity."""
    if not signal_photon_radiance > 0:
        raise ConfigError("signal_photon_radiance must be > 0")
    return fraction * cfg.saturation_e / (signal_photon_radiance * etendue_m2_sr)


# ------------------------------------------------------------------------------------------
# Crosstalk
# ------------------------------------------------------------------------------------------


def crosstalk_matrix(cfg: SensorConfig) -> np.ndarray:
    """The 3x3 channel mixing M (float64, row = output channel) of a config.

    The scalar knob gives M = (1 - 2c) I + c (1 1ᵀ - I): rows sum to 1, and the
    phase-carrying (zero-mean) part of a three-step signal is only scaled by 1 - 3c, so the
    decoded phase is unchanged.

    >>> crosstalk_matrix(SensorConfig(crosstalk=0.1)).round(3).tolist()
    [[0.8, 0.1, 0.1], [0.1, 0.8, 0.1], [0.1, 0.1, 0.8]]
    """
    if cfg.crosstalk_matrix is not None:
        return np.asarray(cfg.crosstalk_matrix, dtype=np.float64)
    c = 0.0 if cfg.crosstalk is None else float(cfg.crosstalk)
    return (1.0 - 3.0 * c) * np.eye(3) + c * np.ones((3, 3))


def apply_channel_matrix(rgb: FloatArray, m: npt.ArrayLike) -> np.ndarray:
    """``out[..., i] = Σ_j m[i, j] rgb[..., j]`` for [H, W, 3] arrays, keeping a float dtype."""
    m = np.asarray(m, dtype=np.float64)
    dtype = rgb.dtype if np.issubdtype(rgb.dtype, np.floating) else np.float32
    x = np.asarray(rgb, dtype=dtype)
    h, w, _ = x.shape
    # One BLAS call on a contiguous [H*W, 3] view is the fastest path for float32 and float64.
    out = np.ascontiguousarray(x).reshape(-1, 3) @ m.T.astype(dtype)
    return out.reshape(h, w, 3)


def apply_crosstalk(e: FloatArray, cfg: SensorConfig) -> np.ndarray:
    """Apply the extra 3x3 channel mixing of ``cfg`` to [H, W, 3] electrons (R, G, B).

    Returns the input unchanged (same object) when the mixing is the identity.
    """
    m = crosstalk_matrix(cfg)
    if np.array_equal(m, np.eye(3)):
        return e
    return apply_channel_matrix(e, m)


def apply_spatial_crosstalk(mosaic_e: FloatArray, fraction: float) -> np.ndarray:
    """Leak ``fraction`` of every pixel's electrons to its 4-neighbours (``fraction/4`` each).

    Kernel [[0, s/4, 0], [s/4, 1-s, s/4], [0, s/4, 0]]; with edge-replicating borders
    (``BORDER_REFLECT``) the total charge is preserved exactly (what leaks off the edge comes
    back to the edge pixel).
    """
    if fraction == 0:
        return mosaic_e
    s = float(fraction)
    k = np.array([[0, s / 4, 0], [s / 4, 1 - s, s / 4], [0, s / 4, 0]], dtype=np.float32)
    src = np.ascontiguousarray(mosaic_e, dtype=np.float32)
    return cv2.filter2D(src, -1, k, borderType=cv2.BORDER_REFLECT)


# ------------------------------------------------------------------------------------------
# Bayer
# ------------------------------------------------------------------------------------------


def bayer_channel_index(pattern: str, shape: tuple[int, int]) -> np.ndarray:
    """uint8 [H, W] map of the colour channel (0=R, 1=G, 2=B) sampled at each pixel."""
    layout = _layout(pattern)
    h, w = shape
    tile = np.array(layout, dtype=np.uint8).reshape(2, 2)
    return np.tile(tile, ((h + 1) // 2, (w + 1) // 2))[:h, :w]


def _layout(pattern: str) -> tuple[int, int, int, int]:
    return BAYER_LAYOUTS.get_method(pattern, key="sensor.bayer_pattern")


def bayer_mosaic(rgb_e: FloatArray, pattern: str = "RGGB") -> np.ndarray:
    """Sample one channel per pixel after a Bayer colour filter layout.

    Parameters
    ----------
    rgb_e
        [H, W, 3] (R, G, B), any dtype (electrons in the sensor chain).
    pattern
        ``"RGGB"``, ``"BGGR"``, ``"GRBG"`` or ``"GBRG"``: the colours of the top-left 2x2 tile,
        first row then second row.

    Returns
    -------
    [H, W], same dtype as the input.

    >>> x = np.zeros((2, 2, 3)); x[..., 0], x[..., 1], x[..., 2] = 1, 2, 3
    >>> bayer_mosaic(x, "GRBG").tolist()
    [[2.0, 1.0], [3.0, 2.0]]
    """
    layout = _layout(pattern)
    if rgb_e.ndim != 3 or rgb_e.shape[2] != 3:
        raise ConfigError(f"bayer_mosaic: expected [H, W, 3], got shape {rgb_e.shape}")
    h, w, _ = rgb_e.shape
    out = np.empty((h, w), dtype=rgb_e.dtype)
    for k, (dy, dx) in enumerate(((0, 0), (0, 1), (1, 0), (1, 1))):
        out[dy::2, dx::2] = rgb_e[dy::2, dx::2, layout[k]]
    return out


# ------------------------------------------------------------------------------------------
# EMVA 1288
# ------------------------------------------------------------------------------------------


def _serial_seed(serial: int | str) -> int:
    # A stable hash (Python's hash() of str is salted per process). The key keeps its round-one
    # text ("synth.sensor"), so a camera serial keeps its fixed pattern across releases.
    digest = hashlib.sha256(f"synth.sensor.fixed_pattern:{serial}".encode()).digest()
    return int.from_bytes(digest[:8], "little")


@functools.lru_cache(maxsize=8)
def _unit_fixed_patterns(serial: int | str, shape: tuple[int, int]) -> tuple[F32Array, F32Array]:
    rng = np.random.default_rng(_serial_seed(serial))
    prnu = rng.standard_normal(shape, dtype=np.float32)
    dsnu = rng.standard_normal(shape, dtype=np.float32)
    prnu.setflags(write=False)
    dsnu.setflags(write=False)
    return prnu, dsnu


def fixed_pattern_maps(
    serial: int | str, shape: tuple[int, int], prnu_pct: float, dsnu_e: float
) -> tuple[F32Array, F32Array]:
    """The camera's fixed patterns: (PRNU gain map, DSNU offset map), float32 [H, W].

    The gain map is ``1 + prnu_pct/100 * n1`` (unitless) and the offset map ``dsnu_e * n2``
    (e-), with n1, n2 standard normal white noise drawn from a generator seeded by a stable
    hash of ``serial`` only: the same serial gives the same maps in every frame and run.
    """
    n1, n2 = _unit_fixed_patterns(serial, (int(shape[0]), int(shape[1])))
    return (1.0 + np.float32(prnu_pct / 100.0) * n1), np.float32(dsnu_e) * n2


@functools.lru_cache(maxsize=8)
def _unit_row_column_patterns(serial: int | str, shape: tuple[int, int]) -> tuple[F32Array, F32Array]:
    # a stream of its own (not the PRNU/DSNU one), so switching row/column noise on leaves those maps alone
    digest = hashlib.sha256(f"synth.sensor.row_column_pattern:{serial}".encode()).digest()
    rng = np.random.default_rng(int.from_bytes(digest[:8], "little"))
    rows = rng.standard_normal(shape[0], dtype=np.float32)
    cols = rng.standard_normal(shape[1], dtype=np.float32)
    rows.setflags(write=False)
    cols.setflags(write=False)
    return rows, cols


def row_column_offsets(serial: int | str, shape: tuple[int, int], row_noise_e: float, column_noise_e: float
                       ) -> F32Array:
    """The camera's row and column fixed-pattern offsets, float32 [H, W] e-: ``σ_row n_i + σ_col m_j``
    with n, m standard normal per row i and column j, drawn from a generator seeded by a stable
    hash of ``serial`` only (the same camera gives the same offsets in every frame and run).

    References
    ----------
    EMVA Standard 1288, Release 4.0 (2021), section 8.3: the non-uniformity split into row, column
    and pixel variances, and the spectrogram.
    """
    rows, cols = _unit_row_column_patterns(serial, (int(shape[0]), int(shape[1])))
    return np.float32(row_noise_e) * rows[:, None] + np.float32(column_noise_e) * cols[None, :]


def _shot_poisson(mean_e: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    return rng.poisson(mean_e).astype(np.float32)


def _shot_gaussian(mean_e: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    # N(μ, μ), kept non-negative; indistinguishable from Poisson above ~100 e-.
    out = rng.standard_normal(mean_e.shape, dtype=np.float32)
    out *= np.sqrt(mean_e)
    out += mean_e
    np.maximum(out, 0, out=out)
    return out


ShotNoiseFn = Callable[[np.ndarray, np.random.Generator], np.ndarray]
SHOT_NOISE_MODELS: Registry[ShotNoiseFn] = Registry("shot noise model")
SHOT_NOISE_MODELS.add("poisson", _shot_poisson)
SHOT_NOISE_MODELS.add("gaussian", _shot_gaussian)


def electrons_to_dn(
    mosaic_e: FloatArray, cfg: SensorConfig, rng: np.random.Generator | None
) -> U16Array:
    """EMVA 1288 linear camera model on a mosaic of mean photo-electrons.

    In order: (1) shot noise (Poisson) on signal plus mean dark charge
    ``dark_current_e_per_s * exposure_s``; (2) PRNU (multiplicative), DSNU and the row and column
    offsets (additive, e-, :func:`row_column_offsets`), fixed patterns of ``cfg.serial``; (3) temporal dark noise N(0, σ_d²); (4) clip at
    ``saturation_e``; (5) ``y = K e + black_level_dn``, rounded and clipped to
    [0, 2^bits - 1].

    Parameters
    ----------
    mosaic_e
        float [H, W], mean photo-electrons per pixel (>= 0).
    cfg
        The sensor config.
    rng
        Source of the temporal noise; may be None only when ``cfg.noise`` is False.

    Returns
    -------
    uint16 [H, W], raw DN.
    """
    if mosaic_e.ndim != 2:
        raise ConfigError(f"electrons_to_dn: expected a [H, W] mosaic, got {mosaic_e.shape}")
    mean = np.asarray(mosaic_e, dtype=np.float32)
    dark_e = np.float32(cfg.dark_current_e_per_s * cfg.exposure_s)
    if cfg.noise:
        if rng is None:
            raise ConfigError("electrons_to_dn: rng is required when noise is enabled")
        mu = np.maximum(mean, 0) + dark_e if dark_e else np.maximum(mean, 0)
        e = SHOT_NOISE_MODELS.get_method(cfg.shot_noise, key="sensor.shot_noise")(mu, rng)
        if cfg.prnu_pct or cfg.dsnu_e:
            gain_map, offset_map = fixed_pattern_maps(
                cfg.serial, e.shape, cfg.prnu_pct, cfg.dsnu_e
            )
            e *= gain_map
            e += offset_map
        if cfg.row_noise_e or cfg.column_noise_e:
            e += row_column_offsets(cfg.serial, e.shape, cfg.row_noise_e, cfg.column_noise_e)
        if cfg.dark_noise_e:
            noise = rng.standard_normal(e.shape, dtype=np.float32)
            noise *= np.float32(cfg.dark_noise_e)
            e += noise
    else:
        e = mean + dark_e
    np.minimum(e, np.float32(cfg.saturation_e), out=e)
    e *= np.float32(cfg.gain_dn_per_e)
    e += np.float32(cfg.black_level_dn)
    np.rint(e, out=e)
    np.clip(e, 0, cfg.full_scale_dn, out=e)
    return e.astype(np.uint16)


OpticsFn = Callable[[F32Array], F32Array]
"""The optical image formation of the lens (:func:`synth.camera.optics.optical_image`): mean
electron rate [H, W, 3] of the ideal rectified image -> of the raw sensor."""


class OpticalRates:
    """The lens's image of the two passes' mean electron rate (e-/s per pixel of the sensor,
    before the channel crosstalk), the projector's at LED current 1: what the auto exposure meters
    and the frame integrates. One optical image of ``P + A`` serves the metering and the frame at
    full LED current; the images of ``s·P + A`` (a dimmed LED), of the projector's light alone and
    of the ambient's alone are formed from the passes only where they are asked for (the LED
    current search, :func:`led_scale_for_rates`), each as one pass through the lens, so that every
    image is the one the lens gives for that light."""

    def __init__(self, total: F32Array, dimmed: Callable[[float], F32Array],
                 projector: Callable[[], F32Array | None], ambient: Callable[[], F32Array | None]):
        self._total = total
        self._dimmed = dimmed
        self._projector = projector
        self._ambient = ambient

    @functools.cached_property
    def proj(self) -> F32Array | None:
        """The projector's light alone (formed on first use; None without a projector pass)."""
        return self._projector()

    @functools.cached_property
    def amb(self) -> F32Array | None:
        """The ambient light alone (formed on first use; None without ambient light)."""
        return self._ambient()

    def total(self, led_scale: float = 1.0) -> F32Array:
        """The optical image of ``led_scale·P + A``."""
        return self._total if led_scale == 1.0 else self._dimmed(led_scale)


def optical_rates(proj: FloatArray | None, amb: FloatArray | None, cfg: SensorConfig, etendue_m2_sr: float,
                  optics: OpticsFn | None = None) -> OpticalRates:
    """:class:`OpticalRates` of the two passes through the lens ``optics`` (None: an ideal lens):
    one pass through the lens for ``P + A``, more only where asked for; a pass that is all zero
    (no ambient light) counts as none."""
    if proj is None and amb is None:
        raise ConfigError("optical_rates: give at least one of proj, amb")
    per_second = cfg.model_copy(update={"exposure_s": 1.0})
    lens = optics if optics is not None else (lambda r: r)
    if amb is not None and proj is not None and not np.any(amb):
        amb = None

    def image(p: FloatArray | None, a: FloatArray | None) -> F32Array | None:
        return None if p is None and a is None else lens(passes_to_electrons(p, a, per_second, etendue_m2_sr))

    def dimmed(s: float) -> F32Array:
        return image(None if proj is None else np.asarray(proj, np.float32) * np.float32(s), amb)

    total = image(proj, amb)
    return OpticalRates(total, dimmed, lambda: total if amb is None else image(proj, None),
                        lambda: total if proj is None else image(None, amb))


def simulate_raw(
    proj: FloatArray | None,
    amb: FloatArray | None,
    cfg: SensorConfig,
    rng: np.random.Generator | None,
    etendue_m2_sr: float,
    optics: OpticsFn | None = None,
    primaries: FloatArray | None = None,
    primary_gains: Callable[[float], np.ndarray] | None = None,
    exposure_quantum_s: float | None = None,
    meter_mask: np.ndarray | None = None,
    led_scale: float | None = None,
    output_clip: OutputClipFn | None = None,
    formed: OpticalRates | None = None,
) -> tuple[U16Array, dict[str, Any]]:
    """Linear passes -> raw Bayer DN for one camera and one frame.

    Parameters
    ----------
    proj, amb
        float [H, W, 3] QE-weighted photon radiance passes (see module docstring).
    cfg
        Sensor config.
    rng
        Temporal noise source (seed it from the sample seed and the camera index).
    etendue_m2_sr
        Of one pixel (:func:`pixel_etendue_m2_sr`: pixel area, working f-number, transmittance).
    optics
        The lens between the scene and the sensor, applied to the mean electron rate before the
        exposure is metered (blur, aberrations, distortion, vignetting); None = ideal lens (the
        electrons are computed exactly as without an optics stage).
    primaries, primary_gains
        The projector pass split by primary (float [3, H, W, 3], summing to ``proj``) and a
        function of the exposure time returning a gain per primary (the DLP colour sequence and
        the device's gains, :func:`synth.rig.projector.sequence_gains`): the exposure is metered
        on the average light (gains 1), as a camera's auto exposure settles over frames, then the
        frame integrates ``proj + Σ_k (g_k - 1) P_k``. None: no per-primary gains.
    exposure_quantum_s
        The anti-flicker quantum of auto exposure (a colour cycle or frame of the projector, see
        ``auto_exposure_sync``); None: any exposure.
    meter_mask
        bool [H, W]: the metering region (the projector-lit pixels); None or empty: the frame. The
        usability figures of ``info`` (median level, saturated fraction) are taken over it too.
    led_scale
        The projector's LED current (relative light, scales ``proj`` and ``primaries``); None:
        with auto exposure and a quantum, chosen here (:func:`led_scale_for_quantum`) so that one
        quantum is not longer than the metered exposure; else 1.
    output_clip
        Where the delivered 8-bit image clips (:func:`synth.camera.isp.isp_clip_matrix`, the ISP's
        white balance and CCM): with ``auto_exposure_highlight: output`` the highlight limit holds
        there as well as in the raw frame. None: the raw frame only.
    formed
        :func:`optical_rates` of ``proj`` and ``amb`` through ``optics`` when the caller has formed
        them already (:func:`synth.camera.pipeline.develop_pair` forms them once per camera for the
        LED current and the frame); None: formed here.

    Returns
    -------
    (raw uint16 [H, W] DN, info) where ``info`` records the parameters for meta.json.
    """
    metered: dict[str, Any] = {}
    lens = optics if optics is not None else (lambda r: r)
    per_second = cfg.model_copy(update={"exposure_s": 1.0})
    if optics is None and primary_gains is None:
        if led_scale is None:
            led_scale = 1.0
            if cfg.auto_exposure and exposure_quantum_s is not None:
                led_scale = led_scale_for_rates(optical_rates(proj, amb, cfg, etendue_m2_sr), cfg, exposure_quantum_s,
                                                meter_mask, output_clip)
        if led_scale != 1.0 and proj is not None:
            proj = np.asarray(proj, np.float32) * np.float32(led_scale)
        if cfg.auto_exposure:
            cfg, metered = auto_exposed(proj, amb, cfg, etendue_m2_sr, exposure_quantum_s, meter_mask, output_clip)
        e_rgb = passes_to_electrons(proj, amb, cfg, etendue_m2_sr)
    else:
        f = formed if formed is not None else optical_rates(proj, amb, cfg, etendue_m2_sr, optics)
        if led_scale is None:
            led_scale = 1.0
            if cfg.auto_exposure and exposure_quantum_s is not None:
                led_scale = led_scale_for_rates(f, cfg, exposure_quantum_s, meter_mask, output_clip)
        image = f.total(led_scale)
        if cfg.auto_exposure:
            cfg, metered = metered_exposure(image, cfg, exposure_quantum_s, meter_mask, output_clip)
        if primary_gains is not None:
            if primaries is None:
                raise ConfigError("simulate_raw: per-primary gains need the projector pass split by primary")
            g = np.asarray(primary_gains(cfg.exposure_s), dtype=np.float64)
            metered["projector_primary_gains"] = g.tolist()
            if np.any(g != 1.0):  # the frame's light, s·P + A + Σ_k (g_k - 1)·s·P_k, through the lens once more
                k = np.float32(led_scale)
                dim = None if proj is None else np.asarray(proj, np.float32) * k
                delta = np.tensordot((g - 1.0).astype(np.float32), np.asarray(primaries, np.float32) * k, axes=1)
                image = lens(passes_to_electrons(dim, amb, per_second, etendue_m2_sr)
                             + passes_to_electrons(delta, None, per_second, etendue_m2_sr))
        e_rgb = image * np.float32(cfg.exposure_s)
    e_rgb = apply_crosstalk(e_rgb, cfg)
    mosaic = bayer_mosaic(e_rgb, cfg.bayer_pattern)
    mosaic = apply_spatial_crosstalk(mosaic, cfg.spatial_crosstalk)
    raw = electrons_to_dn(mosaic, cfg, rng)
    info: dict[str, Any] = {
        "stage": "sensor",
        "model": "EMVA 1288 linear",
        "config": cfg.model_dump(mode="json"),
        "etendue_m2_sr": etendue_m2_sr,
        "crosstalk_matrix": crosstalk_matrix(cfg).tolist(),
        "full_scale_dn": cfg.full_scale_dn,
        "mean_signal_e": float(mosaic.mean(dtype=np.float64)),
        "saturated_fraction": float(np.count_nonzero(raw >= cfg.full_scale_dn) / raw.size),
        "exposure_s_used": cfg.exposure_s,
        "projector_led_scale": float(led_scale),
        "usability": raw_usability(raw, cfg, meter_mask),
        **metered,
    }
    return raw, info


def raw_usability(raw: np.ndarray, cfg: SensorConfig, region_mask: np.ndarray | None = None) -> dict[str, Any]:
    """How usable a raw frame is over a region (the lit pixels; None: the frame): the median pixel
    as a fraction of the range above the black level (``median_level``), the fraction at full scale
    (``saturated_fraction``) and the region's size. What ``synth stats`` reports per sample."""
    region = metering_region(region_mask, raw.shape[:2])
    v = raw[region].astype(np.float64)
    span = float(cfg.full_scale_dn - cfg.black_level_dn)
    return {"region": "lit" if region_mask is not None and np.any(region_mask) else "frame",
            "pixels": int(v.size),
            "median_level": float((np.median(v) - cfg.black_level_dn) / span) if v.size else float("nan"),
            "saturated_fraction": float(np.count_nonzero(v >= cfg.full_scale_dn) / v.size) if v.size else float("nan")}


# ------------------------------------------------------------------------------------------
# Auto exposure
# ------------------------------------------------------------------------------------------


def metering_region(mask: np.ndarray | None, shape: tuple[int, int]) -> np.ndarray:
    """bool [H, W] of the metered pixels: ``mask`` (nearest-resampled to ``shape`` when its grid
    differs), or every pixel when it is None or empty."""
    if mask is None or not np.any(mask):
        return np.ones(shape, dtype=bool)
    m = np.asarray(mask, dtype=bool)
    if m.shape != tuple(shape):
        rows = np.minimum((np.arange(shape[0]) + 0.5) * m.shape[0] / shape[0], m.shape[0] - 1).astype(np.intp)
        cols = np.minimum((np.arange(shape[1]) + 0.5) * m.shape[1] / shape[1], m.shape[1] - 1).astype(np.intp)
        m = m[np.ix_(rows, cols)]
    return m


MeteringFn = Callable[[np.ndarray, np.ndarray, SensorConfig, "np.ndarray | None"], float]
#: ``fn(rgb, channel, cfg, highlight) -> exposure_s``: the exposure (at the current gain, uncapped;
#: inf without signal) that the rule chooses for the metered pixels' mean electron rates ``rgb``
#: [N, 3] (e-/s, after the channel crosstalk) whose Bayer channel is ``channel`` [N]; full scale is
#: ``cfg.full_scale_e``. ``highlight`` [N] (or None: each pixel's own channel): the rate at which
#: each pixel first clips, its own raw channel or, for ``auto_exposure_highlight: output``, a channel
#: of the delivered 8-bit image (:func:`highlight_rates`), in e-/s of the full scale.
METERING_RULES: Registry[MeteringFn] = Registry("auto exposure metering rule")


def _time_for(fraction_e: float, rate: float) -> float:
    return fraction_e / rate if rate > 0 else math.inf


@METERING_RULES.register("percentile")
def _meter_percentile(rgb: np.ndarray, channel: np.ndarray, cfg: SensorConfig, highlight: np.ndarray | None = None) -> float:
    return _time_for(cfg.auto_exposure_target * cfg.full_scale_e, float(np.percentile(rgb, cfg.auto_exposure_percentile)))


@METERING_RULES.register("lit_median")
def _meter_lit_median(rgb: np.ndarray, channel: np.ndarray, cfg: SensorConfig, highlight: np.ndarray | None = None) -> float:
    """The median of the raw pixels (each its own Bayer channel) at ``auto_exposure_target`` of full
    scale, but no longer than puts the ``1 - auto_exposure_max_saturated`` quantile of the pixels'
    clipping rates (``highlight``; None: the raw pixels themselves) at full scale."""
    px = rgb[np.arange(rgb.shape[0]), channel].astype(np.float64)
    mid = _time_for(cfg.auto_exposure_target * cfg.full_scale_e, float(np.median(px)))
    hi = px if highlight is None else np.asarray(highlight, np.float64)
    high = _time_for(cfg.full_scale_e, float(np.quantile(hi, 1.0 - cfg.auto_exposure_max_saturated)))
    return min(mid, high)


#: ``rgb [N, 3] -> C`` (3x3): a pixel whose raw channels are ``r`` (fractions of the raw full scale)
#: reads 255 in the delivered 8-bit image where ``max_o (C r)_o >= 1``
#: (:func:`synth.camera.isp.isp_clip_matrix`).
OutputClipFn = Callable[[np.ndarray], np.ndarray]


def highlight_rates(rgb: np.ndarray, channel: np.ndarray, cfg: SensorConfig, output_clip: OutputClipFn | None) -> np.ndarray | None:
    """[N] the rate (e-/s, in units of ``cfg.full_scale_e``) at which each metered pixel first clips
    (None: its own raw channel alone, ``auto_exposure_highlight: raw`` or no ISP given): the larger
    of its own raw channel and, scaled to the raw full scale, the largest channel of its developed
    output ``C r`` (the ISP's white balance and CCM can clip the 8-bit image before the sensor)."""
    if output_clip is None or cfg.auto_exposure_highlight == "raw" or rgb.shape[0] == 0:
        return None
    own = rgb[np.arange(rgb.shape[0]), channel].astype(np.float64)
    c = np.asarray(output_clip(rgb), np.float64)
    # a raw channel at r e-/s is the fraction r·K / span of the ISP's full scale; in e-/s of full_scale_e
    to_fs = cfg.gain_dn_per_e / (cfg.full_scale_dn - round(cfg.black_level_dn)) * cfg.full_scale_e
    # (C r)_o for every pixel as one [3, 3] @ [3, N] product, then the largest of the three rows
    out = np.max(c * to_fs @ np.asarray(rgb, np.float64).T, axis=0)
    return np.maximum(own, out)


def _metered_pixels(rate: np.ndarray, cfg: SensorConfig, mask: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    region = metering_region(mask, rate.shape[:2])  # the crosstalk is per pixel: select, then mix
    return apply_crosstalk(rate[region][None], cfg)[0], bayer_channel_index(cfg.bayer_pattern, rate.shape[:2])[region]


def _rule(cfg: SensorConfig) -> MeteringFn:
    return METERING_RULES.get_method(cfg.auto_exposure_metering, key="camera.sensor.auto_exposure_metering")


def metered_exposure(rate: F32Array, cfg: SensorConfig, quantum_s: float | None = None,
                     meter_mask: np.ndarray | None = None,
                     output_clip: OutputClipFn | None = None) -> tuple[SensorConfig, dict[str, Any]]:
    """The config with the exposure (and gain) auto exposure chooses for a mean electron rate
    [H, W, 3] (e-/s, before the channel crosstalk) over the metering region ``meter_mask``:

    * ``t_m``: the ``auto_exposure_metering`` rule (:data:`METERING_RULES`);
    * the exposure is ``min(t_m, exposure_s)``; where ``t_m`` exceeds the cap, the gain rises by
      ``t_m / t`` up to ``auto_gain_max`` (the rule's full scale shrinks with it);
    * with ``quantum_s`` (anti-flicker, ``auto_exposure_sync``) rounded down to a whole number of
      quanta, never fewer than one: a metered exposure under one quantum is overexposed by
      ``q / t_m`` (recorded; the caller dims the projector first, :func:`led_scale_for_quantum`).
    """
    rgb, channel = _metered_pixels(rate, cfg, meter_mask)
    highlight = highlight_rates(rgb, channel, cfg, output_clip)
    t_m = _rule(cfg)(rgb, channel, cfg, highlight)
    t = min(cfg.exposure_s, t_m)
    info: dict[str, Any] = {"rule": cfg.auto_exposure_metering, "metered_exposure_s": t_m if math.isfinite(t_m) else None,
                            "highlight": "raw" if highlight is None else "output",
                            "exposure_s": t, "cap_s": cfg.exposure_s, "metered_px": int(channel.size)}
    if quantum_s is not None:
        n = max(1, math.floor(t / quantum_s + 1e-9))
        if n * quantum_s > cfg.exposure_s and quantum_s <= cfg.exposure_s:
            n = math.floor(cfg.exposure_s / quantum_s + 1e-9)
        t = n * quantum_s
        info.update({"exposure_s": t, "sync_quantum_s": quantum_s, "sync_quanta": n,
                     "overexposure_factor": max(1.0, t / t_m) if t_m > 0 else None})
    gain = 1.0
    if math.isfinite(t_m) and t_m > cfg.exposure_s and cfg.auto_gain_max > 1.0:
        gain = float(min(cfg.auto_gain_max, t_m / t))
    info["gain_factor"] = gain
    update: dict[str, Any] = {"exposure_s": t}
    if gain != 1.0:
        update["gain_dn_per_e"] = cfg.gain_dn_per_e * gain
    return cfg.model_copy(update=update), {"auto_exposure": info}


def led_scale_for_quantum(proj_rate: np.ndarray | None, amb_rate: np.ndarray | None, cfg: SensorConfig,
                          quantum_s: float, meter_mask: np.ndarray | None = None,
                          output_clip: OutputClipFn | None = None) -> float:
    """The LED current ``s`` (relative light of the projector, in [``auto_exposure_led_min``, 1])
    at which the metered exposure of ``s·P + A`` is one anti-flicker quantum: 1 where the full
    light already meters at least ``quantum_s``, else the largest ``s`` whose metered exposure is
    at least one quantum (bisection; the rule is monotone in the light), or the minimum current
    (the ambient alone is too bright for one quantum). ``proj_rate``, ``amb_rate``: mean electron
    rates [H, W, 3] behind the lens (either may be None). A DLP's LED current scales the emitted
    light of every primary alike, whatever the drive, so the pattern and its phase are unchanged."""
    ref = proj_rate if proj_rate is not None else amb_rate
    if ref is None:
        raise ConfigError("led_scale_for_quantum: give at least one of proj_rate, amb_rate")
    zero = np.zeros((1, 3))
    p, channel = _metered_pixels(proj_rate, cfg, meter_mask) if proj_rate is not None else (zero, None)
    a, channel_a = _metered_pixels(amb_rate, cfg, meter_mask) if amb_rate is not None else (zero, None)
    channel = channel if channel is not None else channel_a
    rule = _rule(cfg)

    def t_of(s: float) -> float:
        rgb = s * p + a
        return rule(rgb, channel, cfg, highlight_rates(rgb, channel, cfg, output_clip))

    if t_of(1.0) >= quantum_s or proj_rate is None:
        return 1.0
    lo = cfg.auto_exposure_led_min
    if t_of(lo) < quantum_s:
        return float(lo)
    hi = 1.0  # t_of(lo) >= q > t_of(hi)
    for _ in range(40):
        mid = math.sqrt(lo * hi)
        if t_of(mid) >= quantum_s:
            lo = mid
        else:
            hi = mid
        if hi / lo < 1.0 + 1e-6:
            break
    return float(lo)


def led_scale_for_rates(formed: OpticalRates, cfg: SensorConfig, quantum_s: float, meter_mask: np.ndarray | None = None,
                        output_clip: OutputClipFn | None = None) -> float:
    """:func:`led_scale_for_quantum` of :class:`OpticalRates`: 1 where the full light already
    meters at least one quantum (the projector's light alone is then never formed), else the
    search on the projector's and the ambient's images."""
    rgb, channel = _metered_pixels(formed.total(1.0), cfg, meter_mask)
    if _rule(cfg)(rgb, channel, cfg, highlight_rates(rgb, channel, cfg, output_clip)) >= quantum_s:
        return 1.0
    if formed.proj is None:
        return 1.0
    return led_scale_for_quantum(formed.proj, formed.amb, cfg, quantum_s, meter_mask, output_clip)


def auto_exposed(proj: FloatArray | None, amb: FloatArray | None, cfg: SensorConfig, etendue_m2_sr: float,
                 quantum_s: float | None = None, meter_mask: np.ndarray | None = None,
                 output_clip: OutputClipFn | None = None) -> tuple[SensorConfig, dict[str, Any]]:
    """:func:`metered_exposure` of the passes' mean electron rate (an ideal lens, no noise)."""
    return metered_exposure(passes_to_electrons(proj, amb, cfg.model_copy(update={"exposure_s": 1.0}), etendue_m2_sr), cfg,
                            quantum_s, meter_mask, output_clip)
