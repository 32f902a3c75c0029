"""The configs of the camera stages: the sensor (:class:`SensorConfig`), the ISP
(:class:`IspConfig`) and phase pre-normalization (:class:`PpnConfig`).

Plain typed data (pydantic), importable without the stages' implementations
(:mod:`synth.camera.sensor`, :mod:`synth.camera.isp`, :mod:`synth.camera.ppn`); method names are
checked against those modules' registries when a config is validated (:func:`RegistryName`).
Everything here acts after the render (``camera`` and ``ppn`` are post-render sections of
:class:`synth.config.GenerateConfig`), so ``synth sweep`` varies it.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import Field, field_validator, model_validator

from synth.config_base import RegistryName, StrictModel

__all__ = ["BayerPattern", "IspConfig", "PpnConfig", "SensorConfig"]

BayerPattern = Literal["RGGB", "BGGR", "GRBG", "GBRG"]


# Defaults (IMX249-like). Full well 32,400 e-, σ_d 7.2 e-, 12 bit. The gain K maps the full well
# onto the ADC range above the black level: K = (4095 - 16) / 32400 ≈ 0.1259 DN/e-.
DEFAULT_SATURATION_E = 32_400.0


DEFAULT_BLACK_LEVEL_DN = 16.0


DEFAULT_GAIN_DN_PER_E = (4095.0 - DEFAULT_BLACK_LEVEL_DN) / DEFAULT_SATURATION_E


class SensorConfig(StrictModel):
    """Sensor stage: electron conversion, crosstalk, Bayer layout and the EMVA 1288 noise model.

    The light collection (pixel area, f-number, lens transmittance) is not part of this config:
    the pixel pitch is the rig's (``rig.camera.pixel_pitch_um``, scaled by the resolution scale),
    the f-number and the transmittance are the lens's (``camera.optics``); the caller passes the
    resulting etendue (:func:`pixel_etendue_m2_sr`). By default the exposure is metered per frame
    (``auto_exposure``, capped at 50 ms), as the presets always did: pixels binned at a
    resolution scale collect (1/s)² a native pixel's light, so no fixed exposure suits every
    scale. For reference, 10 ms puts a white Lambertian plane at 1 m under the default rig's
    projector at full drive (1.1 W optical over its 0.39 m² field at 1 m, throw ratio 1.2, the
    primaries of ``spectra/projector_led_approx.csv``) at about a third of the full well in G for a
    native 5.86 µm pixel at f/4 (photon radiance ≈ 7e17 photons s^-1 m^-2 sr^-1, ≈ 1.06e6 e-/s).
    Use :func:`exposure_for_fraction` to derive a fixed exposure for another projector or lens.
    """

    # --- electron conversion (the lens and the pixel area come from the optics and the rig) ---
    exposure_s: float = Field(0.05, gt=0, description="Exposure (integration) time, s: the fixed one, or the cap of "
                              "auto exposure (the default: 50 ms at most).")
    auto_exposure: bool = Field(
        True,
        description="Choose the exposure per frame from the linear passes, as a camera's auto exposure does, by "
        "the auto_exposure_metering rule over the metering region (the projector-lit pixels, the GT lit mask, "
        "where the caller gives it; else the frame), capped at exposure_s (then the gain rises up to "
        "auto_gain_max). Deterministic in the passes, so sweeps reproduce it.",
    )
    auto_exposure_metering: RegistryName("synth.camera.sensor:METERING_RULES") = Field(
        "lit_median",
        description="Metering rule, a key of METERING_RULES: 'lit_median' (the median raw pixel of the metering "
        "region at auto_exposure_target of full scale, shortened so that at most auto_exposure_max_saturated of "
        "the region reaches full scale: a mid-level target with a highlight limit, as a machine-vision camera's "
        "'target brightness' with a highlight priority) or 'percentile' (the auto_exposure_percentile of the "
        "region's R, G, B signal at auto_exposure_target: the earlier rule, 99th percentile at 0.8).")
    auto_exposure_percentile: float = Field(99.0, gt=0, le=100, description="Percentile of the pixel signal that "
                                            "the 'percentile' rule meters.")
    auto_exposure_target: float = Field(0.45, gt=0, le=1, description="Metered statistic as a fraction of the full "
                                        "scale (the median for 'lit_median', the percentile for 'percentile').")
    auto_exposure_max_saturated: float = Field(
        0.01, ge=0, lt=0.5, description="'lit_median': the largest fraction of the metering region whose mean "
        "signal may reach full scale (the highlight limit; shot noise adds a little).")
    auto_exposure_highlight: Literal["output", "raw"] = Field(
        "output", description="Where the 'lit_median' highlight limit holds: 'output' (the default) in the raw "
        "frame and in the delivered 8-bit image, whose white balance and CCM gains clip a channel before the "
        "sensor does (each metered pixel's developed channels predicted from its noise-free signal; measured "
        "before: 2-7 % of the lit pixels of im*.png clipped at a raw limit of 1 %), or 'raw' (the sensor alone).")
    auto_gain_max: float = Field(
        4.0, ge=1.0, le=64.0, description="Auto gain: when the metered exposure exceeds the cap exposure_s, the "
        "analogue gain rises up to this factor (4 = 12 dB, the default; the acA1920-40gc allows 24 dB) so that the "
        "metered level is reached at the cap, as a machine-vision camera's gain auto after its exposure auto; the "
        "ADC range then clips at full scale / gain (the gain_dn_per_e recorded in meta.json is the raised one; "
        "gain_factor in auto_exposure). 1 = no auto gain. At the native-pitch mosaic a native pixel collects 1/9 "
        "of a 1/3-scale bin's light, and the 50 ms cap leaves dark scenes short of the target without it.")
    auto_exposure_sync: Literal["free", "projector_cycle", "projector_frame"] = Field(
        "projector_cycle",
        description="Anti-flicker: round the metered exposure down to a whole number of the projector's colour "
        "cycles or frames (rig.projector.sequence), never fewer than one, so that a DLP colour sequence delivers "
        "every primary in full; where one quantum is longer than the metered exposure, the projector's LEDs are "
        "dimmed (a drive-independent scale of the emitted light, common to both cameras; recorded as "
        "projector_led_scale) down to auto_exposure_led_min. 'free': any exposure (the sequence then unbalances "
        "the primaries; an exposure under one colour cycle is flagged in meta.json). Fixed exposures "
        "(auto_exposure off) are used as given.",
    )
    auto_exposure_led_min: float = Field(
        0.01, gt=0, le=1, description="Lowest LED current (relative light of the projector) that the synchronised "
        "auto exposure may set; below it one quantum overexposes and is recorded as such.")
    projector_gain: float = Field(
        1.0, ge=0, description="Scale of the projector pass (projector power relative to render)."
    )
    ambient_level: float = Field(
        1.0, ge=0, description="Scale of the ambient pass (ambient level relative to render)."
    )
    # --- crosstalk --------------------------------------------------------------------------
    crosstalk: float | None = Field(
        None,
        ge=0,
        lt=1.0 / 3.0,
        description="Symmetric channel mixing c: each channel leaks c to each of the other two "
        "(rows sum to 1). Mutually exclusive with crosstalk_matrix; None = no extra mixing.",
    )
    crosstalk_matrix: tuple[
        tuple[float, float, float], tuple[float, float, float], tuple[float, float, float]
    ] | None = Field(
        None,
        description="Full 3x3 channel mixing e_out = M e_in on (R, G, B) electrons (row = "
        "output channel). Mutually exclusive with crosstalk.",
    )
    spatial_crosstalk: float = Field(
        0.0,
        ge=0,
        lt=0.5,
        description="Fraction of each mosaic pixel's electrons leaking to its 4-neighbours "
        "(s/4 to each); energy-preserving.",
    )
    bayer_pattern: BayerPattern = Field("RGGB", description="Colour filter layout.")
    mosaic_pitch: Literal["native", "binned"] = Field(
        "native", description="Pitch of the colour filter array, the noise and the demosaic at rig.resolution_scale "
        "< 1 (synth.camera.pitch): 'native', the real camera's (each render pixel is a bin of b x b native pixels, "
        "b = round(1/scale); the mosaic, the per-native-pixel EMVA noise and the demosaic run at the native pitch "
        "and the ISP's linear output is area-downsampled to the render grid, as a user downsamples a camera's "
        "output; raw*.png is the native mosaic) or 'binned' (one Bayer pixel per render pixel of the bin's area: "
        "a big-pixel camera, the behaviour before this option; cheaper). No effect at scale 1.")
    native_upsample: RegistryName("synth.camera.pitch:PITCH_UPSAMPLERS") = Field(
        "cubic", description="How mosaic_pitch='native' brings the render-pitch optical image to the native pitch, "
        "a key of PITCH_UPSAMPLERS (each keeps every bin's mean): 'cubic' (bicubic, made bin-consistent by "
        "back-projection), 'linear' or 'replicate' (each native pixel takes its bin's value).")
    # --- EMVA 1288 ---------------------------------------------------------------------------
    saturation_e: float = Field(DEFAULT_SATURATION_E, gt=0, description="Saturation capacity, e-.")
    dark_noise_e: float = Field(7.2, ge=0, description="Temporal dark noise σ_d, e- rms.")
    dark_current_e_per_s: float = Field(
        5.0, ge=0, description="Mean dark current, e-/s (shot noise applies to it)."
    )
    prnu_pct: float = Field(
        0.5, ge=0, lt=100, description="Photo-response non-uniformity (gain), % rms."
    )
    dsnu_e: float = Field(1.0, ge=0, description="Dark-signal non-uniformity (offset), e- rms.")
    row_noise_e: float = Field(
        0.0, ge=0, le=1000, description="Row fixed-pattern noise: one offset per sensor row, e- rms (a CMOS "
        "sensor's row drivers; EMVA 1288 4.0 splits the DSNU into its row, column and pixel parts, and the "
        "spectrogram shows it at zero horizontal frequency). A fixed pattern of the serial, like DSNU; 0 = none "
        "(the default, so earlier datasets keep their bytes; Pregius-class sensors report a few tenths of an e-).")
    column_noise_e: float = Field(
        0.0, ge=0, le=1000, description="Column fixed-pattern noise: one offset per sensor column, e- rms (column "
        "amplifier/ADC mismatch). A fixed pattern of the serial; 0 = none (the default).")
    gain_dn_per_e: float = Field(DEFAULT_GAIN_DN_PER_E, gt=0, description="System gain K, DN/e-.")
    black_level_dn: float = Field(
        DEFAULT_BLACK_LEVEL_DN,
        ge=0,
        description="Black level (offset) added before quantisation, DN.",
    )
    bit_depth: Literal[8, 10, 12] = Field(12, description="ADC bits; raw is clipped to 2^bits-1.")
    shot_noise: Literal["poisson", "gaussian"] = Field(
        "poisson",
        description="Shot-noise sampler: exact Poisson, or the normal approximation N(μ, μ) "
        "(about 5x faster; indistinguishable above ~100 e-).",
    )
    serial: int | str = Field(
        0, description="Camera serial: the seed of the fixed patterns (PRNU, DSNU)."
    )
    noise: bool = Field(
        True,
        description="False disables every random term (shot, dark noise, PRNU, DSNU) for "
        "noise-free studies; quantisation, saturation and mean dark current stay.",
    )

    @field_validator("crosstalk_matrix")
    @classmethod
    def _check_matrix(cls, v):  # noqa: ANN001, ANN206
        if v is None:
            return v
        m = np.asarray(v, dtype=np.float64)
        if not np.all(np.isfinite(m)):
            raise ValueError("crosstalk_matrix must be finite")
        if abs(np.linalg.det(m)) < 1e-9:
            raise ValueError("crosstalk_matrix must be invertible (det ≈ 0)")
        return v

    @field_validator("serial")
    @classmethod
    def _check_serial(cls, v):  # noqa: ANN001, ANN206
        if isinstance(v, int) and v < 0:
            raise ValueError("serial must be >= 0 (or a string)")
        return v

    @model_validator(mode="after")
    def _check_exclusive(self) -> "SensorConfig":
        if self.crosstalk is not None and self.crosstalk_matrix is not None:
            raise ValueError(
                "crosstalk and crosstalk_matrix are mutually exclusive; set only one of them"
            )
        if self.black_level_dn >= 2**self.bit_depth - 1:
            raise ValueError(
                f"black_level_dn={self.black_level_dn} must be below the {self.bit_depth}-bit "
                f"full scale {2**self.bit_depth - 1}"
            )
        return self

    @property
    def full_scale_dn(self) -> int:
        """Largest raw value, 2^bits - 1, DN."""
        return 2**self.bit_depth - 1

    @property
    def full_scale_e(self) -> float:
        """Mean electrons that reach full scale: the full well, or the ADC range above the black level
        at the gain, whichever is smaller (equal at the default gain)."""
        return min(self.saturation_e, (self.full_scale_dn - self.black_level_dn) / self.gain_dn_per_e)


class IspConfig(StrictModel):
    """ISP stage of one camera (left and right may differ)."""

    demosaic: RegistryName("synth.camera.isp:DEMOSAICERS") = Field(
        "bilinear", description="Demosaicing method, a key of DEMOSAICERS. The default is linear (like a "
        "machine-vision camera's basic debayering): OpenCV's edge-aware 'ea' is not, and on a high-contrast "
        "speckle (a gamma projector's) it shifted the mean R/G and B/G of a grey plane by 5 % (measured)")
    white_balance: RegistryName("synth.camera.isp:WHITE_BALANCES") = Field(
        "illuminant", description="White balance method, a key of WHITE_BALANCES."
    )
    wb_gains: tuple[float, float, float] | None = Field(
        None, description="(g_R, g_G, g_B) for white_balance='fixed'."
    )
    ccm: RegistryName("synth.camera.isp:CCMS") = Field("fitted", description="Colour correction, a key of CCMS.")
    ccm_chart: Literal["BabelColor Average", "ColorChecker N Ohta"] = Field(
        "BabelColor Average", description="ColorChecker reflectances used for the CCM fit."
    )
    ccm_white_preserving: bool = Field(
        True, description="Renormalise the fitted CCM rows to sum to 1 (neutrals stay neutral)."
    )
    camera_qe: str = Field(
        "camera_qe_imx249_approx", description="QE table (spectra/) used for WB and CCM fits."
    )
    exposure_scale: float = Field(
        1.0, gt=0, description="Digital gain before the tone curve (1 = raw full scale -> 255)."
    )
    tone: RegistryName("synth.camera.isp:TONE_CURVES") = Field(
        "linear", description="Tone curve, a key of TONE_CURVES. The default 'linear' is what a machine-vision "
        "camera delivers unless its gamma is switched on (Basler: Gamma 1.0), and it keeps the 8-bit means "
        "proportional to the light (the mean colour of a grey plane under the speckle is neutral); 'srgb' "
        "gives display-referred images (through the concave curve, a speckle's 8-bit mean colour then depends "
        "on each channel's modulation, up to 5 % on a grey plane under the default projector, measured)")
    gamma: float = Field(2.2, gt=0, description="Exponent of tone='gamma' (y = x^(1/gamma)).")

    @field_validator("wb_gains")
    @classmethod
    def _v_gains(cls, v):  # noqa: ANN001, ANN206
        if v is not None and not all(np.isfinite(g) and g > 0 for g in v):
            raise ValueError(f"wb_gains must be finite and > 0, got {v}")
        return v

    @model_validator(mode="after")
    def _v_fixed(self) -> "IspConfig":
        if self.white_balance == "fixed" and self.wb_gains is None:
            raise ValueError("white_balance='fixed' needs wb_gains: [g_R, g_G, g_B]")
        if self.white_balance != "fixed" and self.wb_gains is not None:
            raise ValueError(
                f"wb_gains is only used with white_balance='fixed' (got {self.white_balance!r})"
            )
        return self


class PpnConfig(StrictModel):
    """Phase pre-normalization stage."""

    decoder: RegistryName("synth.camera.ppn:PHASE_DECODERS") = Field("standard", description="Phase decoder, a key of PHASE_DECODERS.")
    min_modulation: float = Field(
        0.01,
        ge=0,
        description="Mask threshold on the modulation M: pixels with M < threshold are masked. "
        "In the units of the linear input (1.0 = full scale for the ISP's linear output) with "
        "modulation_threshold='absolute', or a fraction of the image's max M with 'relative'.",
    )
    modulation_threshold: Literal["absolute", "relative"] = Field(
        "absolute", description="How min_modulation is read."
    )
    encoding: RegistryName("synth.camera.ppn:ENCODINGS") = Field("cos_sin_mod", description="8-bit encoding, a key of ENCODINGS.")
    modulation_full_scale: float = Field(
        0.5,
        gt=0,
        description="Modulation mapped to 255 by the encodings. 0.5 is the largest M a "
        "three-step signal in 0..1 can have (a = b = 0.5).",
    )
    inverse_tone: Literal["linear", "srgb", "gamma"] = Field(
        "linear",
        description="Tone curve to undo before decoding: 'linear' when the input is already "
        "linear (the ISP's linear output); 'srgb'/'gamma' for tone-mapped 8-bit images (e.g. "
        "real captures). Integer input is scaled by its dtype's max first.",
    )
    gamma: float = Field(2.2, gt=0, description="Exponent of inverse_tone='gamma'.")
    source: Literal["isp_linear", "image_u8"] = Field(
        "isp_linear",
        description="What synth generate decodes: 'isp_linear', the ISP's float linear output (before its tone "
        "curve and the 8-bit quantisation); 'image_u8', the camera's 8-bit output image (im*.png) with the ISP's "
        "tone curve inverted (inverse_tone and gamma are then the ISP's), as a real capture is decoded, so that an "
        "RGB input and a PPN input carry the same developed camera output at the same bit depth.",
    )
