"""The configs of the rig: the cameras' and the projector's geometry (:class:`RigConfig`), the
projector as a device (:class:`ProjectorResponseConfig`, :class:`ProjectorSequenceConfig`; its
lens is :class:`synth.rig.lens.ProjectorOpticsConfig`) and the projected pattern
(:class:`PatternConfig`).

Plain typed data, importable without the stages' implementations (:mod:`synth.rig.geometry`,
:mod:`synth.rig.projector`, :mod:`synth.rig.pattern`). The rig is rendered, so its fields act at
render time, except the projector's per-primary gains and its colour sequence, which scale the
stored per-primary passes (marked :data:`~synth.config_base.POST_RENDER`: ``synth sweep`` varies
them).
"""

from __future__ import annotations

import math
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import Field, field_validator, model_validator

from synth.config_base import POST_RENDER, RegistryName, StrictModel, lookup_registry, render_if
from synth.rig.lens import ProjectorOpticsConfig

__all__ = ["PRIMARIES", "CameraConfig", "PatternConfig", "ProjectorConfig", "ProjectorResponseConfig",
           "ProjectorSequenceConfig", "RigConfig"]

PRIMARIES = ("R", "G", "B")


class ProjectorResponseConfig(StrictModel):
    """``rig.projector.response``: drive -> light of each primary (see :mod:`synth.rig.projector`)."""

    model: RegistryName("synth.rig.projector:PROJECTOR_RESPONSES") = Field(
        "gamma", description="a key of PROJECTOR_RESPONSES: linear, gamma, lut")
    gamma: float | tuple[float, float, float] = Field(2.2, description="exponent of model 'gamma' (or one per primary)")
    lut: str | tuple[tuple[float, float, float, float], ...] = Field(
        "projector_response_dlp_approx", description="model 'lut': a spectra/ table (columns drive,r,g,b), or the "
        "rows [drive, r, g, b] inline (0..1, rising from [0, 0, 0, 0] to [1, 1, 1, 1]; linear interpolation between "
        "rows; what synth fit writes for a measured curve)")
    contrast_ratio: float = Field(1000.0, ge=1.0, description="full white / full black per primary; "
                                  "black level = 1/contrast_ratio (inf-like large values: no black level)")
    gain: Annotated[tuple[float, float, float], POST_RENDER] = Field((1.0, 1.0, 1.0), description="per-primary gain of the light "
                                             "(applied after rendering: sweepable)")

    @model_validator(mode="before")
    @classmethod
    def _identity_model(cls, data: Any) -> Any:
        # {model: linear} is the ideal projector of round one: no black level either
        if isinstance(data, dict) and data.get("model") == "linear" and "contrast_ratio" not in data:
            return {**data, "contrast_ratio": 1e30}
        return data

    @field_validator("gamma")
    @classmethod
    def _gamma(cls, v):  # noqa: ANN001, ANN206
        vals = v if isinstance(v, tuple) else (v,)
        if not all(math.isfinite(g) and 0.2 <= g <= 5.0 for g in vals):
            raise ValueError(f"gamma must lie in [0.2, 5], got {v}")
        return v

    @field_validator("lut")
    @classmethod
    def _lut_rows(cls, v):  # noqa: ANN001, ANN206
        if isinstance(v, tuple):
            a = np.asarray(v, dtype=np.float64)
            drive, light = a[:, 0], a[:, 1:4]
            if not np.all(np.isfinite(a)):
                raise ValueError("lut rows must be finite")
            if (a.shape[0] < 2 or np.any(np.diff(drive) <= 0) or np.any(np.diff(light, axis=0) < 0)
                    or abs(drive[0]) > 1e-12 or abs(drive[-1] - 1) > 1e-12
                    or np.any(np.abs(light[0]) > 1e-12) or np.any(np.abs(light[-1] - 1) > 1e-12)):
                raise ValueError("the response must rise monotonically from (0, 0) to (1, 1) in every primary")
        return v

    @field_validator("gain")
    @classmethod
    def _gain(cls, v: tuple[float, float, float]) -> tuple[float, float, float]:
        if not all(math.isfinite(g) and 0 <= g <= 10 for g in v):
            raise ValueError(f"gain must be three values in [0, 10], got {list(v)}")
        return v

    @property
    def black_level(self) -> float:
        return 1.0 / self.contrast_ratio

    @property
    def is_identity_curve(self) -> bool:
        """Drive equals emitted light (before the gains): linear curve, no black level."""
        model = lookup_registry("synth.rig.projector:PROJECTOR_RESPONSES").get_method(self.model)
        return model.identity and self.black_level < 1e-12


class ProjectorSequenceConfig(StrictModel):
    """``rig.projector.sequence``: how the primaries share time (applied after rendering)."""

    model: RegistryName("synth.rig.projector:PROJECTOR_SEQUENCES") = Field("dlp", description="a key of PROJECTOR_SEQUENCES: 'continuous' (all primaries always "
                       "on, no time multiplexing), 'dlp' (colour segments in turn: a gain per primary, after the "
                       "render) or 'dlp_bitplane' (each segment shows its primary's level as binary-weighted "
                       "bit-planes: an exposure that cuts a segment sees a level-dependent error; rendered per "
                       "sample, needs a fixed exposure)")
    frame_rate_hz: float = Field(60.0, gt=1.0, le=1000.0, description="input frame rate")
    cycles_per_frame: int = Field(4, ge=1, le=32, description="colour cycles per frame (the colour rate is "
                                  "frame_rate_hz x cycles_per_frame)")
    segments: tuple[tuple[Literal["R", "G", "B"], float], ...] = Field(
        (("R", 0.32), ("G", 0.40), ("B", 0.28)),
        description="the colour cycle: (primary, fraction of the cycle) in order; the fractions sum to 1 "
        "and every primary appears")
    start_phase: float | None = Field(None, ge=0.0, lt=1.0, description="exposure start as a fraction of the "
                                      "frame; None: random per sample, from the sample seed")
    bitplanes: int = Field(8, ge=1, le=16, description="model 'dlp_bitplane': binary-weighted bit-planes per "
                           "primary (the DMD's pulse-width modulation depth of the emitted light)")
    bitplane_order: Literal["msb_first", "lsb_first"] = Field(
        "msb_first", description="model 'dlp_bitplane': order of the bit-planes within each colour segment "
        "(msb_first: the longest plane, weight 2^(b-1)/(2^b-1) of the segment, first)")

    @field_validator("segments")
    @classmethod
    def _segments(cls, v):  # noqa: ANN001, ANN206
        total = sum(f for _, f in v)
        if not v or any(not (f > 0 and math.isfinite(f)) for _, f in v) or abs(total - 1.0) > 1e-6:
            raise ValueError(f"segments: fractions must be > 0 and sum to 1, got {[list(s) for s in v]} (sum {total})")
        if {p for p, _ in v} != set(PRIMARIES):
            raise ValueError(f"segments: every primary R, G, B must have a segment, got {[p for p, _ in v]}")
        return v

    @property
    def renders_bitplanes(self) -> bool:
        """Whether the sequence acts at render time: ``dlp_bitplane`` makes each pixel's collected
        light a function of its level, rendered per sample (:mod:`synth.rig.projector`)."""
        return self.model == "dlp_bitplane"

    @property
    def cycle_s(self) -> float:
        return 1.0 / (self.frame_rate_hz * self.cycles_per_frame)

    def duty(self) -> np.ndarray:
        """Fraction of time each primary (R, G, B) is on."""
        d = np.zeros(3)
        for p, f in self.segments:
            d[PRIMARIES.index(p)] += f
        return d


class CameraConfig(StrictModel):
    """One pinhole camera at full (native) sensor resolution; the defaults are a Basler acA1920-40gc
    (Sony IMX249) with a 12 mm lens."""

    width_px: int = Field(1920, ge=8, le=16384, description="native sensor width")
    height_px: int = Field(1200, ge=8, le=16384, description="native sensor height")
    pixel_pitch_um: float = Field(5.86, gt=0.1, le=100.0, description="native pixel pitch")
    focal_length_mm: float = Field(12.0, gt=0.5, le=500.0, description="lens focal length")


class ProjectorConfig(StrictModel):
    """The DLP projector. Its resolution comes from the pattern; its field of view from the throw
    ratio (distance / image width) or, if given, ``fov_x_deg``."""

    x_offset_m: float | None = Field(
        None, ge=-2.0, le=2.0, description="x position in the rig frame; None = midway between the cameras"
    )
    y_offset_m: float = Field(0.0, ge=-1.0, le=1.0, description="y position in the rig frame (down is +)")
    throw_ratio: float = Field(1.2, gt=0.2, le=10.0, description="throw distance / image width")
    fov_x_deg: float | None = Field(None, gt=1.0, lt=170.0, description="horizontal FOV; overrides throw_ratio")
    power_w: tuple[float, float, float] = Field(
        (0.35, 0.45, 0.30),
        description="radiant power of the R, G, B primaries at full drive (W), spread over the image",
    )
    spds: str = Field("projector_led_approx", description="spectra/ table with columns spd_r, spd_g, spd_b")
    bit_depth: int | None = Field(
        8, ge=1, le=16, description="bits per primary of the displayed drive: the pattern (after "
        "pattern.precompensate) is shown at the levels round(p (2^b - 1)) / (2^b - 1), as a projector shows its "
        "8-bit input (HDMI: 8 bits per channel); null: a continuous drive (round two)")
    response: ProjectorResponseConfig = Field(
        default_factory=ProjectorResponseConfig, description="drive -> light of each primary: model linear|gamma|lut, "
        "contrast_ratio (black level), per-primary gain (synth.rig.projector)")
    sequence: Annotated[ProjectorSequenceConfig, render_if("renders_bitplanes")] = Field(
        default_factory=ProjectorSequenceConfig, description="the DLP colour sequence: model continuous|dlp|dlp_bitplane, frame_rate_hz, "
        "cycles_per_frame, segments, start_phase, bitplanes, bitplane_order (synth.rig.projector; after the render "
        "except dlp_bitplane, which is rendered per sample)")
    optics: ProjectorOpticsConfig = Field(
        default_factory=ProjectorOpticsConfig, description="the projector lens: model pinhole|thinlens, f_number, "
        "focal_length_mm, focus_distance_m, lateral_ca_ppm, distortion (synth.rig.projector)")

    @model_validator(mode="after")
    def _check_power(self) -> "ProjectorConfig":
        if any(p < 0 or not math.isfinite(p) for p in self.power_w):
            raise ValueError(f"power_w must be three finite values >= 0, got {self.power_w}")
        return self

    def fov_x_rad(self) -> float:
        if self.fov_x_deg is not None:
            return math.radians(self.fov_x_deg)
        return 2.0 * math.atan(0.5 / self.throw_ratio)


class RigConfig(StrictModel):
    """The paper's rig by default: 165 mm baseline, objects at 0.5-1.5 m."""

    camera: CameraConfig = Field(default_factory=CameraConfig)
    baseline_m: float = Field(0.165, gt=0.001, le=5.0, description="distance between camera centres")
    projector: ProjectorConfig = Field(default_factory=ProjectorConfig)
    resolution_scale: float = Field(
        1.0 / 3.0, gt=0.01, le=1.0, description="render resolution / native resolution (intrinsics scale with it; "
        "a render pixel is a bin of native pixels). The default 1/3 (640x400) is the demo preset's; "
        "render_configs/paper.yaml renders at 1.0"
    )
    camera_qe: str = Field("camera_qe_imx249_approx", description="spectra/ table with columns qe_r, qe_g, qe_b")


class PatternConfig(StrictModel):
    """The projected RGB phase speckle pattern (paper §3.1)."""

    width_px: int = Field(1280, ge=1, le=16384, description="Projector width, pixels.")
    height_px: int = Field(720, ge=1, le=16384, description="Projector height, pixels.")
    cell_px: int = Field(
        4,
        ge=1,
        le=4096,
        description=(
            "Speckle cell size, projector pixels (each cell is a constant cell_px x cell_px block;"
            " width/height need not be multiples, the upsampled grid is cropped)."
        ),
    )
    period_cells: float = Field(
        16.0,
        gt=0.0,
        allow_inf_nan=False,
        description="Fringe period of the phase map before scrambling, cells.",
    )
    a: float = Field(
        0.5, allow_inf_nan=False, description="Background intensity a^p, 0..1 projector drive."
    )
    b: float = Field(
        0.5, allow_inf_nan=False, description="Amplitude b^p, > 0, with 0 <= a - b and a + b <= 1."
    )
    seed: int = Field(0, ge=0, le=2**63 - 1, description="Seed of the PCG64 generator that scrambles the phase.")
    scramble: RegistryName("synth.rig.pattern:SCRAMBLE_METHODS") = Field(
        "permute_fringe", description="Scramble method, a name in SCRAMBLE_METHODS."
    )
    channel_permutation: tuple[int, int, int] = Field(
        (0, 1, 2),
        description=(
            "Permutation of the (R, G, B) output channels: out[..., i] = rgb[..., perm[i]]."
        ),
    )
    precompensate: bool = Field(
        False,
        description="Write the inverse of the projector's response curve (rig.projector.response) into the "
        "pattern, as a careful user does, so that the emitted light follows the ideal three-step "
        "pattern (its black level stays: a constant offset, which PPN cancels).",
    )
    fringe_axis: Literal["x", "y"] = Field(
        "x", description="Axis along which the unscrambled fringe phase increases."
    )

    @field_validator("channel_permutation")
    @classmethod
    def _is_permutation(cls, value: tuple[int, int, int]) -> tuple[int, int, int]:
        if sorted(value) != [0, 1, 2]:
            raise ValueError(
                f"channel_permutation must be a permutation of (0, 1, 2), got {list(value)}"
            )
        return value

    @model_validator(mode="after")
    def _intensity_range(self) -> PatternConfig:
        a, b = self.a, self.b
        if not b > 0.0:
            raise ValueError(f"b (amplitude) must be > 0, got b={b}")
        if not a - b >= 0.0:
            raise ValueError(
                f"a - b must be >= 0 (no negative projector drive), got a={a}, b={b} "
                f"(a - b = {a - b:g})"
            )
        if not a + b <= 1.0:
            raise ValueError(
                f"a + b must be <= 1 (projector drive saturates), got a={a}, b={b} "
                f"(a + b = {a + b:g})"
            )
        return self

    @property
    def shape_cells(self) -> tuple[int, int]:
        """(rows, cols) of the cell grid, rounded up so that it covers the projector."""
        return (-(-self.height_px // self.cell_px), -(-self.width_px // self.cell_px))
