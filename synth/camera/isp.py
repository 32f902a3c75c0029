"""Image signal processing, per camera: raw Bayer DN -> linear RGB -> 8-bit display RGB.

Stages, each chosen from a registry and recorded in the returned ``info`` dict:

1. black level subtraction and normalisation to the raw full scale (``2^bits - 1 - black``);
2. demosaicing (:data:`DEMOSAICERS`: OpenCV ``bilinear``, ``ea``, ``vng``; colour-demosaicing
   ``malvar2004``, ``menon2007``);
3. white balance (:data:`WHITE_BALANCES`: ``illuminant``, ``grey_world``, ``fixed``, ``none``);
4. colour correction matrix (:data:`CCMS`: ``fitted`` with colour-science on the ColorChecker,
   ``identity``);
5. digital exposure scale, tone curve (:data:`TONE_CURVES`: ``srgb``, ``gamma``, ``linear``) and
   quantisation to 8 bit.

White balance and CCM are both 3x3 linear maps, so they are folded into one matrix and applied
in one pass. Note for phase work: that product (like the sensor's crosstalk) mixes the colour
channels, so the phase decoded from the ISP output is the phase of the mixed signal; with the
same ISP on both cameras the deviation is the same in both views (paper §3.1).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any, Callable

import cv2
import numpy as np
import numpy.typing as npt

from synth.camera.config import IspConfig
from synth.errors import ConfigError
from synth.registry import Registry
from synth.camera.config import SensorConfig

F32Array = npt.NDArray[np.float32]
U8Array = npt.NDArray[np.uint8]
U16Array = npt.NDArray[np.uint16]

# ------------------------------------------------------------------------------------------
# Demosaicing
# ------------------------------------------------------------------------------------------

#: OpenCV names a Bayer code after the colours of the 2nd and 3rd pixel of the *second* row
#: (equivalently the 2x2 tile starting at (1, 1)), so an RGGB mosaic is ``BayerBG``. Verified
#: for all four layouts in tests/test_isp.py.
OPENCV_BAYER_CODES: dict[str, dict[str, int]] = {
    "bilinear": {
        "RGGB": cv2.COLOR_BayerBG2RGB,
        "BGGR": cv2.COLOR_BayerRG2RGB,
        "GRBG": cv2.COLOR_BayerGB2RGB,
        "GBRG": cv2.COLOR_BayerGR2RGB,
    },
    "ea": {
        "RGGB": cv2.COLOR_BayerBG2RGB_EA,
        "BGGR": cv2.COLOR_BayerRG2RGB_EA,
        "GRBG": cv2.COLOR_BayerGB2RGB_EA,
        "GBRG": cv2.COLOR_BayerGR2RGB_EA,
    },
    "vng": {
        "RGGB": cv2.COLOR_BayerBG2RGB_VNG,
        "BGGR": cv2.COLOR_BayerRG2RGB_VNG,
        "GRBG": cv2.COLOR_BayerGB2RGB_VNG,
        "GBRG": cv2.COLOR_BayerGR2RGB_VNG,
    },
}

#: ``fn(raw, pattern, full_scale) -> (rgb float32 [H, W, 3] in 0..1 of full scale, info)``;
#: ``raw`` is the black-subtracted uint16 mosaic.
DEMOSAICERS: Registry[Callable[[U16Array, str, int], tuple[F32Array, dict[str, Any]]]] = Registry(
    "demosaicing method"
)


def _opencv_demosaic(method: str) -> Callable[[U16Array, str, int], tuple[F32Array, dict]]:
    def fn(raw: U16Array, pattern: str, full_scale: int) -> tuple[F32Array, dict[str, Any]]:
        code = OPENCV_BAYER_CODES[method][pattern]
        info: dict[str, Any] = {"library": f"opencv {cv2.__version__}", "opencv_code": int(code)}
        if method == "vng":
            # OpenCV's VNG accepts 8-bit input only (assertion in demosaicing.cpp): the raw is
            # rescaled to 0..255 first, which quantises it to 8 bit (recorded in info).
            raw8 = cv2.convertScaleAbs(raw, alpha=255.0 / full_scale)
            rgb = cv2.cvtColor(raw8, code).astype(np.float32)
            rgb *= np.float32(1.0 / 255.0)
            info["input_quantised_to_bits"] = 8
        else:
            rgb = cv2.cvtColor(raw, code).astype(np.float32)
            rgb *= np.float32(1.0 / full_scale)
        return rgb, info

    return fn


for _m in ("bilinear", "ea", "vng"):
    DEMOSAICERS.add(_m, _opencv_demosaic(_m))


def _colour_demosaic(fn_name: str) -> Callable[[U16Array, str, int], tuple[F32Array, dict]]:
    def fn(raw: U16Array, pattern: str, full_scale: int) -> tuple[F32Array, dict[str, Any]]:
        try:
            import warnings

            with warnings.catch_warnings():  # matplotlib and scipy.ndimage.filters notices
                warnings.simplefilter("ignore")
                import colour_demosaicing  # lazy: optional dependency, slow import
        except ImportError as exc:  # pragma: no cover - depends on the environment
            raise ConfigError(
                f"isp.demosaic: {fn_name} needs the optional package colour-demosaicing "
                "(pip install colour-demosaicing); or use 'bilinear', 'ea' or 'vng'"
            ) from exc
        cfa = raw.astype(np.float64) / full_scale
        rgb = getattr(colour_demosaicing, fn_name)(cfa, pattern)
        return rgb.astype(np.float32), {
            "library": f"colour-demosaicing {colour_demosaicing.__version__}",
            "function": fn_name,
        }

    return fn


DEMOSAICERS.add("malvar2004", _colour_demosaic("demosaicing_CFA_Bayer_Malvar2004"))
DEMOSAICERS.add("menon2007", _colour_demosaic("demosaicing_CFA_Bayer_Menon2007"))


def demosaic(
    raw: U16Array, pattern: str, full_scale: int, method: str = "ea"
) -> tuple[F32Array, dict[str, Any]]:
    """Demosaic a black-subtracted uint16 mosaic to float32 [H, W, 3] (R, G, B), 0..1 of
    ``full_scale``."""
    fn = DEMOSAICERS.get_method(method, key="isp.demosaic")
    return fn(np.ascontiguousarray(raw, dtype=np.uint16), pattern, full_scale)


# ------------------------------------------------------------------------------------------
# Spectral characterisation: white balance gains and CCM from the camera QE
# ------------------------------------------------------------------------------------------


def _colour():
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        import colour
    return colour


@dataclass(frozen=True)
class ProjectorWhite:
    """The projector's full white as an illuminant: ``Σ_k w_k SPD_k(λ)``, with ``SPD_k`` the
    primaries of the table ``spds`` (each integrating to 1) and ``w_k`` the radiant power each
    primary actually emits at full drive (``rig.projector.power_w`` times the device's gains), W.
    This is the light a neutral surface under the projector reflects, so the ``illuminant`` white
    balance and the fitted CCM made for it keep that surface neutral."""

    spds: str
    power_w: tuple[float, float, float]

    def __str__(self) -> str:
        return f"projector white ({self.spds}, power_w {[round(p, 6) for p in self.power_w]})"


Illuminant = str | ProjectorWhite
"""A colour-science illuminant name (``"D65"``, ``"A"``, ...) or the projector's white."""


def illuminant_spectrum(illuminant: Illuminant) -> tuple[np.ndarray, np.ndarray]:
    """Relative SPD on the 5 nm grid: a colour-science illuminant (``"D65"``, ``"A"``, ...) or a
    :class:`ProjectorWhite`. The bare name ``"projector"`` (no powers known) is the shipped
    primaries at the default rig's powers."""
    from synth.rig import spectra

    if illuminant == "projector":
        illuminant = ProjectorWhite("projector_led_approx", DEFAULT_PROJECTOR_POWER_W)
    if isinstance(illuminant, ProjectorWhite):
        t = spectra.projector_spds(illuminant.spds)
        return t.wavelength_nm, t.values @ np.asarray(illuminant.power_w, dtype=np.float64)
    return spectra.illuminant_sd(illuminant)


#: rig.projector.power_w of the default rig (W), for the bare illuminant name "projector"
DEFAULT_PROJECTOR_POWER_W = (0.35, 0.45, 0.30)


@dataclass(frozen=True)
class CcmFit:
    """A colour characterisation of one camera under one illuminant.

    Attributes
    ----------
    matrix
        3x3, white-balanced camera RGB (white = 1) -> linear sRGB (D65, white = 1).
    wb_gains
        (g_R, g_G, g_B) with g_G = 1: make the perfect diffuser's camera response neutral.
    delta_e00_mean, delta_e00_max
        CIE 2000 colour difference on the 24 ColorChecker patches after the fit.
    """

    qe_name: str
    illuminant: str
    chart: str
    method: str
    white_preserving: bool
    matrix: tuple[tuple[float, float, float], ...]
    wb_gains: tuple[float, float, float]
    delta_e00_mean: float
    delta_e00_max: float

    def as_dict(self) -> dict[str, Any]:
        return {
            "qe": self.qe_name,
            "illuminant": self.illuminant,
            "chart": self.chart,
            "method": self.method,
            "white_preserving": self.white_preserving,
            "matrix": [list(r) for r in self.matrix],
            "wb_gains": list(self.wb_gains),
            "delta_e00_mean": self.delta_e00_mean,
            "delta_e00_max": self.delta_e00_max,
        }


@functools.lru_cache(maxsize=64)
def illuminant_wb_gains(qe_name: str, illuminant: Illuminant) -> tuple[float, float, float]:
    """WB gains (g_R, 1, g_B) that make the camera's response to a perfect white diffuser
    under ``illuminant`` neutral. Camera response k = Σ E(λ) QE_k(λ) λ Δλ (photon counting)."""
    from synth.rig import spectra

    qe = spectra.camera_qe(qe_name)
    wl, e = illuminant_spectrum(illuminant)
    e = spectra.resample(wl, e, qe.wavelength_nm)
    white = (e[:, None] * qe.values * qe.wavelength_nm[:, None]).sum(axis=0)
    g = white[1] / white
    return float(g[0]), 1.0, float(g[2])


@functools.lru_cache(maxsize=64)
def fit_ccm(
    qe_name: str = "camera_qe_imx249_approx",
    illuminant: Illuminant = "D65",
    chart: str = "BabelColor Average",
    white_preserving: bool = True,
) -> CcmFit:
    """Fit a 3x3 CCM from the camera QE on the ColorChecker under ``illuminant`` (cached).

    Camera RGB of patch i: ``Σ E ρ_i QE_k λ`` (photon counting), white balanced with
    :func:`illuminant_wb_gains` and scaled so the perfect white is (1, 1, 1). Target: CIE 1931
    2° XYZ under the same illuminant (white Y = 1), chromatically adapted (von Kries, CAT02) to
    D65 and converted to linear sRGB. Least squares fit with
    ``colour.characterisation.matrix_colour_correction`` (Cheung 2004, 3 terms); with
    ``white_preserving`` the rows are renormalised to sum to 1
    (``whitepoint_preserving_matrix``), so neutrals stay neutral. ΔE00 is computed in CIE Lab
    (D65 white) between the corrected and the target colours.
    """
    from synth.rig import spectra

    colour = _colour()
    qe = spectra.camera_qe(qe_name)
    wl = qe.wavelength_nm
    wl_e, e = illuminant_spectrum(illuminant)
    e = spectra.resample(wl_e, e, wl)
    names = spectra.patch_names(chart)
    refl = np.stack([spectra.colorchecker_reflectance(n, chart)[1] for n in names])  # [24, N]

    # Camera side (the λ factor turns radiance into photon counts; constants cancel).
    w_cam = e * wl
    cam = refl @ (w_cam[:, None] * qe.values)  # [24, 3]
    cam_white = w_cam @ qe.values
    gains = np.array(illuminant_wb_gains(qe_name, illuminant))
    cam_wb = cam * gains / (cam_white * gains)[1]

    # Observer side.
    cmfs = colour.MSDS_CMFS["CIE 1931 2 Degree Standard Observer"]
    cmf = spectra.resample(cmfs.wavelengths, cmfs.values, wl)  # [N, 3]
    norm = float(e @ cmf[:, 1])
    xyz = refl @ (e[:, None] * cmf) / norm
    xyz_w = (e @ cmf) / norm
    srgb = colour.RGB_COLOURSPACES["sRGB"]
    xy_d65 = np.asarray(srgb.whitepoint)
    xyz_d65 = colour.xy_to_XYZ(xy_d65)
    xyz_a = colour.chromatic_adaptation(xyz, xyz_w, xyz_d65, method="Von Kries", transform="CAT02")
    target = xyz_a @ np.asarray(srgb.matrix_XYZ_to_RGB).T

    method = "Cheung 2004"
    m = colour.characterisation.matrix_colour_correction(cam_wb, target, method=method, terms=3)
    if white_preserving:
        m = colour.characterisation.whitepoint_preserving_matrix(m)
    pred_xyz = (cam_wb @ m.T) @ np.asarray(srgb.matrix_RGB_to_XYZ).T
    de = colour.delta_E(
        colour.XYZ_to_Lab(pred_xyz, xy_d65), colour.XYZ_to_Lab(xyz_a, xy_d65), method="CIE 2000"
    )
    return CcmFit(
        qe_name=qe_name,
        illuminant=str(illuminant),
        chart=chart,
        method=f"{method}, 3 terms" + (", white-preserving" if white_preserving else ""),
        white_preserving=white_preserving,
        matrix=tuple(tuple(float(v) for v in row) for row in m),
        wb_gains=tuple(float(g) for g in gains),  # type: ignore[arg-type]
        delta_e00_mean=float(np.mean(de)),
        delta_e00_max=float(np.max(de)),
    )


# ------------------------------------------------------------------------------------------
# Config
# ------------------------------------------------------------------------------------------


# ------------------------------------------------------------------------------------------
# White balance, CCM, tone registries
# ------------------------------------------------------------------------------------------

#: ``fn(rgb [H, W, 3] linear, isp_cfg, illuminant) -> gains (3,)``
WHITE_BALANCES: Registry[Callable[[F32Array, IspConfig, Illuminant], np.ndarray]] = Registry(
    "white balance method"
)


@WHITE_BALANCES.register("none")
def _wb_none(rgb: F32Array, cfg: IspConfig, illuminant: Illuminant) -> np.ndarray:
    return np.ones(3)


@WHITE_BALANCES.register("fixed")
def _wb_fixed(rgb: F32Array, cfg: IspConfig, illuminant: Illuminant) -> np.ndarray:
    assert cfg.wb_gains is not None  # guaranteed by IspConfig validation
    return np.asarray(cfg.wb_gains, dtype=np.float64)


@WHITE_BALANCES.register("grey_world")
def _wb_grey_world(rgb: F32Array, cfg: IspConfig, illuminant: Illuminant) -> np.ndarray:
    # Unsaturated pixels only would be better on clipped highlights; the mean is cheap and
    # standard. Gains normalise G to 1.
    means = rgb.reshape(-1, 3).mean(axis=0, dtype=np.float64)
    if not np.all(means > 0):
        return np.ones(3)
    return means[1] / means


@WHITE_BALANCES.register("illuminant")
def _wb_illuminant(rgb: F32Array, cfg: IspConfig, illuminant: Illuminant) -> np.ndarray:
    return np.asarray(illuminant_wb_gains(cfg.camera_qe, illuminant))


#: ``fn(isp_cfg, illuminant) -> (matrix 3x3, info)``
CCMS: Registry[Callable[[IspConfig, Illuminant], tuple[np.ndarray, dict[str, Any]]]] = Registry("CCM")


@CCMS.register("identity")
def _ccm_identity(cfg: IspConfig, illuminant: Illuminant) -> tuple[np.ndarray, dict[str, Any]]:
    return np.eye(3), {"method": "identity", "matrix": np.eye(3).tolist()}


@CCMS.register("fitted")
def _ccm_fitted(cfg: IspConfig, illuminant: Illuminant) -> tuple[np.ndarray, dict[str, Any]]:
    fit = fit_ccm(cfg.camera_qe, illuminant, cfg.ccm_chart, cfg.ccm_white_preserving)
    return np.asarray(fit.matrix), fit.as_dict()


@dataclass(frozen=True)
class ToneCurve:
    """Display encoding: ``forward`` maps linear 0..1 to encoded 0..1, ``inverse`` undoes it."""

    forward: Callable[[np.ndarray, float], np.ndarray]
    inverse: Callable[[np.ndarray, float], np.ndarray]


def _srgb_encode(x: np.ndarray, gamma: float) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)


def _srgb_decode(y: np.ndarray, gamma: float) -> np.ndarray:
    y = np.clip(y, 0.0, 1.0)
    return np.where(y <= 0.04045, y / 12.92, np.power((y + 0.055) / 1.055, 2.4))


TONE_CURVES: Registry[ToneCurve] = Registry("tone curve")
TONE_CURVES.add("srgb", ToneCurve(_srgb_encode, _srgb_decode))
TONE_CURVES.add(
    "gamma",
    ToneCurve(
        lambda x, g: np.power(np.clip(x, 0.0, 1.0), 1.0 / g),
        lambda y, g: np.power(np.clip(y, 0.0, 1.0), g),
    ),
)
TONE_CURVES.add(
    "linear", ToneCurve(lambda x, g: np.clip(x, 0.0, 1.0), lambda y, g: np.clip(y, 0.0, 1.0))
)

_LUT_SIZE = 65536


@functools.lru_cache(maxsize=16)
def _tone_lut(tone: str, gamma: float) -> U8Array:
    x = np.arange(_LUT_SIZE, dtype=np.float64) / (_LUT_SIZE - 1)
    y = TONE_CURVES.get_method(tone, key="isp.tone").forward(x, gamma)
    lut = np.rint(np.clip(y, 0, 1) * 255.0).astype(np.uint8)
    lut.setflags(write=False)
    return lut


def linear_to_u8(
    linear: F32Array, tone: str = "srgb", gamma: float = 2.2, exposure_scale: float = 1.0
) -> U8Array:
    """Tone map linear 0..1 RGB to 8 bit: ``round(255 * tone(clip(exposure_scale * x)))``.

    Uses a 65536-entry lookup table (input quantised to 16 bit before the curve).
    """
    t = np.multiply(linear, np.float32(exposure_scale * (_LUT_SIZE - 1)), dtype=np.float32)
    t += np.float32(0.5)
    np.clip(t, 0, _LUT_SIZE - 1, out=t)
    return _tone_lut(tone, float(gamma))[t.astype(np.uint16)]


def u8_to_linear(img: npt.NDArray[Any], tone: str = "srgb", gamma: float = 2.2) -> F32Array:
    """Invert a tone curve: integer image (uint8/uint16, scaled by its dtype max) or float
    0..1 -> linear float32 0..1."""
    a = np.asarray(img)
    if np.issubdtype(a.dtype, np.integer):
        x = a.astype(np.float64) / np.iinfo(a.dtype).max
    else:
        x = a.astype(np.float64)
    return TONE_CURVES.get_method(tone, key="inverse_tone").inverse(x, gamma).astype(np.float32)


# ------------------------------------------------------------------------------------------
# The stage
# ------------------------------------------------------------------------------------------


def image_usability(rgb_u8: U8Array, region_mask: np.ndarray | None = None) -> dict[str, Any]:
    """How usable the delivered 8-bit image is over a region (the lit pixels; None or empty: the
    frame): the median of its channel values as a fraction of 255 (``median_level``) and the
    fraction of its pixels that read 255 in any channel (``saturated_fraction``)."""
    img = np.asarray(rgb_u8)
    region = None if region_mask is None or not np.any(region_mask) or np.shape(region_mask) != img.shape[:2] else region_mask
    v = img.reshape(-1, img.shape[-1]) if region is None else img[np.asarray(region, bool)]
    if not v.size:
        return {"region": "frame", "pixels": 0, "median_level": float("nan"), "saturated_fraction": float("nan")}
    return {"region": "frame" if region is None else "lit", "pixels": int(v.shape[0]),
            "median_level": float(np.median(v)) / 255.0,
            "saturated_fraction": float(np.count_nonzero((v == 255).any(axis=1)) / v.shape[0])}


def isp_output_matrix(isp_cfg: IspConfig, illuminant: Illuminant, rgb: F32Array) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    """(M = CCM · diag(WB gains), the gains, the CCM's info): the linear map from the demosaiced
    raw RGB (1.0 = raw full scale) to the ISP's linear output. ``rgb`` [..., 3]: the image the
    white balance sees (only ``grey_world`` looks at it)."""
    gains = np.asarray(
        WHITE_BALANCES.get_method(isp_cfg.white_balance, key="isp.white_balance")(rgb, isp_cfg, illuminant),
        dtype=np.float64,
    )
    ccm, ccm_info = CCMS.get_method(isp_cfg.ccm, key="isp.ccm")(isp_cfg, illuminant)
    return ccm @ np.diag(gains), gains, ccm_info


def isp_clip_level(isp_cfg: IspConfig) -> float:
    """The linear output value (1.0 = raw full scale) from which the 8-bit image reads 255: the
    tone curve's inverse of 254.5/255, divided by the exposure scale."""
    tone = TONE_CURVES.get_method(isp_cfg.tone, key="isp.tone")
    return float(tone.inverse(np.float64(254.5 / 255.0), isp_cfg.gamma)) / isp_cfg.exposure_scale


def isp_clip_matrix(isp_cfg: IspConfig, illuminant: Illuminant) -> Callable[[np.ndarray], np.ndarray]:
    """For the auto exposure's highlight limit on the delivered image
    (``sensor.auto_exposure_highlight: output``): ``rgb [N, 3] -> C`` (3x3) such that a pixel whose
    raw channels are ``r`` (fractions of the raw full scale) reads 255 in some channel of the 8-bit
    image where ``max_o (C r)_o >= 1``: ``C = M / clip level`` (:func:`isp_output_matrix`,
    :func:`isp_clip_level`). ``rgb``: the metered pixels' noise-free signal, what a ``grey_world``
    white balance would see."""
    level = isp_clip_level(isp_cfg)

    def clip(rgb: np.ndarray) -> np.ndarray:
        m, _, _ = isp_output_matrix(isp_cfg, illuminant, np.asarray(rgb, np.float64).reshape(1, -1, 3))
        return m / level

    return clip


def process_raw(
    raw_u16: U16Array,
    sensor_cfg: SensorConfig,
    isp_cfg: IspConfig,
    illuminant_name: Illuminant = "D65",
    resample: Callable[[F32Array], F32Array] | None = None,
) -> tuple[U8Array, F32Array, dict[str, Any]]:
    """Raw Bayer DN -> (display RGB, linear RGB, info).

    Parameters
    ----------
    raw_u16
        uint16 [H, W] raw DN from :func:`synth.camera.sensor.simulate_raw`.
    sensor_cfg
        Gives the Bayer layout, bit depth and black level.
    isp_cfg
        ISP methods and parameters.
    illuminant_name
        Scene illuminant for the ``illuminant`` WB and the ``fitted`` CCM: a colour-science
        name (``"D65"``, ``"A"``, ...) or a :class:`ProjectorWhite`.
    resample
        A geometric resampling of the linear RGB after WB and CCM and before the tone curve:
        the stereo pipeline's rectification (:func:`synth.camera.optics.rectify`). None: none.

    Returns
    -------
    rgb_u8
        uint8 [H, W, 3] (R, G, B), display-referred.
    linear_rgb
        float32 [H, W, 3] (R, G, B) after demosaic, WB and CCM, before exposure scale and tone:
        1.0 = raw full scale (``2^bits - 1 - black``) for a neutral; not clipped (may be < 0
        or > 1).
    info
        Parameters of every stage (for meta.json), including the CCM matrix and its ΔE00.
    """
    raw = np.asarray(raw_u16)
    if raw.ndim != 2 or raw.dtype != np.uint16:
        raise ConfigError(
            f"process_raw: expected a uint16 [H, W] mosaic, got {raw.dtype} {raw.shape}"
        )
    black = int(round(sensor_cfg.black_level_dn))
    full_scale = sensor_cfg.full_scale_dn - black
    raw_b = cv2.subtract(raw, np.full_like(raw, black)) if black else raw  # saturating

    rgb, demosaic_info = demosaic(raw_b, sensor_cfg.bayer_pattern, full_scale, isp_cfg.demosaic)

    m, gains, ccm_info = isp_output_matrix(isp_cfg, illuminant_name, rgb)
    if not np.array_equal(m, np.eye(3)):
        h, w, _ = rgb.shape
        rgb = (rgb.reshape(-1, 3) @ m.T.astype(np.float32)).reshape(h, w, 3)

    if resample is not None:
        rgb = resample(rgb)
    rgb_u8 = linear_to_u8(rgb, isp_cfg.tone, isp_cfg.gamma, isp_cfg.exposure_scale)
    info: dict[str, Any] = {
        "stage": "isp",
        "config": isp_cfg.model_dump(mode="json"),
        "illuminant": str(illuminant_name),
        "black_level_dn": black,
        "full_scale_dn": full_scale,
        "bayer_pattern": sensor_cfg.bayer_pattern,
        "demosaic": {"method": isp_cfg.demosaic, **demosaic_info},
        "white_balance": {"method": isp_cfg.white_balance, "gains": gains.tolist()},
        "ccm": ccm_info,
        "wb_ccm_matrix": m.tolist(),
        "tone": {
            "curve": isp_cfg.tone,
            "gamma": isp_cfg.gamma if isp_cfg.tone == "gamma" else None,
            "exposure_scale": isp_cfg.exposure_scale,
            "bits": 8,
        },
    }
    return rgb_u8, rgb, info
