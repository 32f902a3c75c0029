"""The projector as a device: response curve, black level, gains, DLP colour sequence and lens.

Between the pattern file and the light on the scene, a consumer DLP LED projector (the paper's
XGIMI Z6X)

* maps each primary's drive value ``p`` (0..1, the pattern file) to light through a response
  curve ``f`` (gamma-like; :data:`PROJECTOR_RESPONSES`) above a black level set by its contrast
  ratio, times a per-primary gain: ``r_k = gain_k (black + (1 - black) f_k(p_k))``, relative to
  the primary's full white (``rig.projector.power_w``). ``pattern.precompensate`` writes
  ``f⁻¹`` of the ideal pattern into the file, as a careful user does;
* shows its primaries one after another (:func:`sequence_gains`): within each colour cycle the R,
  G and B LEDs take turns, so a camera exposure that is not a whole number of cycles collects
  each primary's light for a slightly different share of its on-time. The share is a gain per
  primary, applied after rendering (the passes are stored per primary);
* has a lens (:class:`ProjectorOpticsConfig`) with a finite depth of field (a thin lens: a scene
  point receives the pattern averaged over the circle of confusion at its distance, rendered by
  :mod:`synth.render.projector`), lateral chromatic aberration per primary and radial distortion
  (warps of the slide, evaluated in the projector texture).

The GT never sees any of this, and the pattern phase saved with a dataset stays the ideal one.

Defaults (labelled approximations; no XGIMI Z6X was measured):

* response ``gamma`` 2.2 (consumer video projectors follow BT.1886/sRGB-like display gammas
  near 2.2 in their standard picture modes); ``contrast_ratio`` 1000 (full-on/full-off of
  small LED DLPs, datasheets 600-1500:1); gains 1;
* sequence ``dlp``: 60 Hz input, 4 colour cycles per frame (240 Hz, the colour rate of TI's LED
  DLP controllers), segments R 0.32, G 0.40, B 0.28 of each cycle (green longest, as LED DLPs
  balance the white point), the start phase of the exposure random per sample;
* lens ``thinlens`` f/1.8 (pico-projector lenses: f/1.7-2.0) with the focal length of a 1.2
  throw ratio on a 0.23" DMD (5.1 mm wide: 6.1 mm), focused at 0.75 m (the harmonic mean of the
  working range, where the blur is equal at 0.5 m and 1.5 m: 3.5 projector pixels), lateral
  colour (R, G, B) = (400, 0, -500) ppm, radial distortion k1 = 0.02 (slight pincushion).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from collections.abc import Callable
from typing import Any, Literal

import numpy as np
import numpy.typing as npt
from pydantic import Field, field_validator, model_validator

from synth.config_base import StrictModel
from synth.errors import ConfigError
from synth.registry import Registry

__all__ = [
    "PROJECTOR_LENS_MODELS",
    "PROJECTOR_RESPONSES",
    "PROJECTOR_SEQUENCES",
    "ProjectorOpticsConfig",
    "ProjectorResponseConfig",
    "ProjectorSequenceConfig",
    "drive_to_emission",
    "emission_to_drive",
    "load_response_lut",
    "response_lut",
    "sequence_gains",
]

F32Array = npt.NDArray[np.float32]
PRIMARIES = ("R", "G", "B")


# --------------------------------------------------------------------------------------------
# Response: drive -> relative light per primary
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ResponseModel:
    """A response curve family: ``forward(p, cfg, k)`` maps drive 0..1 to relative light 0..1
    (f(0) = 0, f(1) = 1, monotone) for primary k, ``inverse`` undoes it."""

    forward: Any
    inverse: Any
    identity: bool = False


def _gamma_of(cfg: ProjectorResponseConfig, k: int) -> float:
    g = cfg.gamma
    return float(g[k]) if isinstance(g, tuple) else float(g)


@functools.lru_cache(maxsize=8)
def load_response_lut(name: str) -> tuple[np.ndarray, np.ndarray]:
    """A per-primary response table from ``spectra/``: (drive [N] 0..1, light [N, 3] 0..1), the
    columns ``drive, r, g, b`` of the CSV ``name`` (header as the spectra tables: name, kind,
    provenance, units). Monotone increasing from (0, 0) to (1, 1) per primary."""
    from synth.rig.spectra import spectra_dir

    path = spectra_dir() / f"{name}.csv"
    if not path.is_file():
        avail = sorted(p.stem for p in spectra_dir().glob("projector_response_*.csv"))
        raise ConfigError(f"rig.projector.response.lut: no table {name!r} in {spectra_dir()}; available: {avail}")
    rows = []
    header_cols = None
    for line in path.read_text(encoding="utf-8").splitlines():
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        if header_cols is None:
            header_cols = [c.strip() for c in s.split(",")]
            continue
        rows.append([float(x) for x in s.split(",")])
    if header_cols != ["drive", "r", "g", "b"]:
        raise ConfigError(f"{path}: a response table has the columns drive,r,g,b; got {header_cols}")
    a = np.asarray(rows, dtype=np.float64)
    drive, light = a[:, 0], a[:, 1:4]
    _check_lut_rows(drive, light, str(path))
    drive.setflags(write=False)
    light.setflags(write=False)
    return drive, light


LutRows = tuple[tuple[float, float, float, float], ...]


def _check_lut_rows(drive: np.ndarray, light: np.ndarray, where: str) -> None:
    if (drive.shape[0] < 2 or np.any(np.diff(drive) <= 0) or np.any(np.diff(light, axis=0) < 0)
            or abs(drive[0]) > 1e-12 or abs(drive[-1] - 1) > 1e-12
            or np.any(np.abs(light[0]) > 1e-12) or np.any(np.abs(light[-1] - 1) > 1e-12)):
        raise ConfigError(f"{where}: the response must rise monotonically from (0, 0) to (1, 1) in every primary")


@functools.lru_cache(maxsize=8)
def response_lut(lut: str | LutRows) -> tuple[np.ndarray, np.ndarray]:
    """(drive [N], light [N, 3]) of ``rig.projector.response.lut``: a table name in ``spectra/``
    (:func:`load_response_lut`) or inline rows ``(drive, r, g, b)`` (as ``synth fit`` writes a
    measured curve into its ``fitted.yaml``)."""
    if isinstance(lut, str):
        return load_response_lut(lut)
    a = np.asarray(lut, dtype=np.float64)
    drive, light = a[:, 0].copy(), a[:, 1:4].copy()
    drive.setflags(write=False)
    light.setflags(write=False)
    return drive, light


PROJECTOR_RESPONSES: Registry[ResponseModel] = Registry("projector response model")
PROJECTOR_RESPONSES.add("linear", ResponseModel(lambda p, cfg, k: p, lambda y, cfg, k: y, identity=True))
PROJECTOR_RESPONSES.add("gamma", ResponseModel(
    lambda p, cfg, k: np.power(np.clip(p, 0.0, 1.0), _gamma_of(cfg, k)),
    lambda y, cfg, k: np.power(np.clip(y, 0.0, 1.0), 1.0 / _gamma_of(cfg, k))))
PROJECTOR_RESPONSES.add("lut", ResponseModel(
    lambda p, cfg, k: np.interp(p, response_lut(cfg.lut)[0], response_lut(cfg.lut)[1][:, k]),
    lambda y, cfg, k: np.interp(y, response_lut(cfg.lut)[1][:, k], response_lut(cfg.lut)[0])))


class ProjectorResponseConfig(StrictModel):
    """``rig.projector.response``: drive -> light of each primary (see :mod:`synth.rig.projector`)."""

    model: str = Field("gamma", description="a key of PROJECTOR_RESPONSES: linear, gamma, lut")
    gamma: float | tuple[float, float, float] = Field(2.2, description="exponent of model 'gamma' (or one per primary)")
    lut: str | LutRows = Field("projector_response_dlp_approx", description="model 'lut': a spectra/ table "
                               "(columns drive,r,g,b), or the rows [drive, r, g, b] inline (0..1, rising from "
                               "[0, 0, 0, 0] to [1, 1, 1, 1]; linear interpolation between rows)")
    contrast_ratio: float = Field(1000.0, ge=1.0, description="full white / full black per primary; "
                                  "black level = 1/contrast_ratio (inf-like large values: no black level)")
    gain: tuple[float, float, float] = Field((1.0, 1.0, 1.0), description="per-primary gain of the light "
                                             "(applied after rendering: sweepable)")

    @model_validator(mode="before")
    @classmethod
    def _identity_model(cls, data: Any) -> Any:
        # {model: linear} is the ideal projector of round one: no black level either
        if isinstance(data, dict) and data.get("model") == "linear" and "contrast_ratio" not in data:
            return {**data, "contrast_ratio": 1e30}
        return data

    @field_validator("model")
    @classmethod
    def _known(cls, v: str) -> str:
        PROJECTOR_RESPONSES.get_method(v, key="model")
        return v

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
            if not np.all(np.isfinite(a)):
                raise ValueError("lut rows must be finite")
            try:
                _check_lut_rows(a[:, 0], a[:, 1:4], "lut")
            except ConfigError as exc:
                raise ValueError(str(exc).removeprefix("lut: ")) from None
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
        return PROJECTOR_RESPONSES.get_method(self.model).identity and self.black_level < 1e-12


def drive_to_emission(drive: npt.ArrayLike, cfg: ProjectorResponseConfig) -> F32Array:
    """Relative emitted light of each primary, ``black + (1 - black) f_k(p_k)`` (float32
    ``[..., 3]``), for drive values ``[..., 3]`` in 0..1; the identity curve returns the input
    (bit for bit). The per-primary gains are not included (they scale the rendered passes)."""
    d = np.asarray(drive)
    if cfg.is_identity_curve:
        return d
    model = PROJECTOR_RESPONSES.get_method(cfg.model, key="rig.projector.response.model")
    b = cfg.black_level
    out = np.empty(d.shape, dtype=np.float64)
    for k in range(3):
        out[..., k] = b + (1.0 - b) * model.forward(d[..., k].astype(np.float64), cfg, k)
    return out.astype(np.float32)


def emission_to_drive(light: npt.ArrayLike, cfg: ProjectorResponseConfig) -> np.ndarray:
    """The drive that makes the response curve emit ``light`` (``f⁻¹``, float64 ``[..., 3]``):
    the precompensation of ``pattern.precompensate``. The black level stays (a constant the
    pattern cannot remove; PPN cancels an offset equal in the three channels)."""
    y = np.asarray(light, dtype=np.float64)
    model = PROJECTOR_RESPONSES.get_method(cfg.model, key="rig.projector.response.model")
    out = np.empty(y.shape, dtype=np.float64)
    for k in range(3):
        out[..., k] = model.inverse(y[..., k], cfg, k)
    return np.clip(out, 0.0, 1.0)


# --------------------------------------------------------------------------------------------
# DLP colour sequence
# --------------------------------------------------------------------------------------------


class ProjectorSequenceConfig(StrictModel):
    """``rig.projector.sequence``: how the primaries share time (applied after rendering)."""

    model: str = Field("dlp", description="a key of PROJECTOR_SEQUENCES: 'continuous' (all primaries always "
                       "on, no time multiplexing) or 'dlp' (colour segments in turn)")
    frame_rate_hz: float = Field(60.0, gt=1.0, le=1000.0, description="input frame rate")
    cycles_per_frame: int = Field(4, ge=1, le=32, description="colour cycles per frame (the colour rate is "
                                  "frame_rate_hz x cycles_per_frame)")
    segments: tuple[tuple[Literal["R", "G", "B"], float], ...] = Field(
        (("R", 0.32), ("G", 0.40), ("B", 0.28)),
        description="the colour cycle: (primary, fraction of the cycle) in order; the fractions sum to 1 "
        "and every primary appears")
    start_phase: float | None = Field(None, ge=0.0, lt=1.0, description="exposure start as a fraction of the "
                                      "frame; None: random per sample, from the sample seed")

    @field_validator("model")
    @classmethod
    def _known(cls, v: str) -> str:
        PROJECTOR_SEQUENCES.get_method(v, key="model")
        return v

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
    def cycle_s(self) -> float:
        return 1.0 / (self.frame_rate_hz * self.cycles_per_frame)

    def duty(self) -> np.ndarray:
        """Fraction of time each primary (R, G, B) is on."""
        d = np.zeros(3)
        for p, f in self.segments:
            d[PRIMARIES.index(p)] += f
        return d


def _on_time(seq: ProjectorSequenceConfig, t0_s: float, t1_s: float) -> np.ndarray:
    """Seconds each primary (R, G, B) is on within [t0, t1]: whole cycles plus the partial ones."""
    cyc = seq.cycle_s
    bounds = np.cumsum([0.0] + [f for _, f in seq.segments])

    def cumulative(t: float) -> np.ndarray:  # on-time of each primary in [0, t]
        n, r = divmod(t / cyc, 1.0)
        c = np.zeros(3)
        for (p, f), s, e in zip(seq.segments, bounds[:-1], bounds[1:]):
            c[PRIMARIES.index(p)] += n * f + min(max(r - s, 0.0), e - s)
        return c * cyc

    return cumulative(t1_s) - cumulative(t0_s)


SequenceFn = Callable[[ProjectorSequenceConfig, float, float], np.ndarray]
#: ``fn(seq, exposure_s, start_phase) -> gains (R, G, B)``
PROJECTOR_SEQUENCES: Registry[SequenceFn] = Registry("projector sequence model")


@PROJECTOR_SEQUENCES.register("continuous")
def _continuous(seq: ProjectorSequenceConfig, exposure_s: float, start_phase: float) -> np.ndarray:
    return np.ones(3)


@PROJECTOR_SEQUENCES.register("dlp")
def _dlp(seq: ProjectorSequenceConfig, exposure_s: float, start_phase: float) -> np.ndarray:
    t0 = start_phase / seq.frame_rate_hz
    return _on_time(seq, t0, t0 + exposure_s) / (seq.duty() * exposure_s)


def sequence_gains(seq: ProjectorSequenceConfig, exposure_s: float, start_phase: float) -> np.ndarray:
    """Gain of each primary (R, G, B) for an exposure of ``exposure_s`` starting at ``start_phase``
    (fraction of a frame): its on-time inside the exposure over the on-time an exposure of the
    same length sees on average (``duty_k · exposure_s``). 1 for the 'continuous' model and for
    any exposure of a whole number of colour cycles; the rendered passes carry the average light
    (``power_w`` is the average radiant power of each primary)."""
    return PROJECTOR_SEQUENCES.get_method(seq.model, key="rig.projector.sequence.model")(seq, exposure_s, start_phase)


# --------------------------------------------------------------------------------------------
# The lens
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ProjectorLensModel:
    name: str
    thin_lens: bool
    defaults: dict[str, Any] = field(default_factory=dict)


_PROJ_IDEAL: dict[str, Any] = {
    "f_number": 1.8, "focal_length_mm": 6.1, "focus_distance_m": 0.75,
    "lateral_ca_ppm": (0.0, 0.0, 0.0), "distortion": (0.0, 0.0),
}
#: the prefiltered defocus stack covers the circles of confusion of this depth range (m)
DEFOCUS_STACK_Z_RANGE_M = (0.4, 2.5)
DEFOCUS_STACK_STEP_PX = 0.25
DEFOCUS_STACK_MAX_LEVELS = 17

PROJECTOR_LENS_MODELS: Registry[ProjectorLensModel] = Registry("projector lens model")
PROJECTOR_LENS_MODELS.add("pinhole", ProjectorLensModel("pinhole", False, dict(_PROJ_IDEAL)))
PROJECTOR_LENS_MODELS.add("thinlens", ProjectorLensModel("thinlens", True, {
    **_PROJ_IDEAL, "lateral_ca_ppm": (400.0, 0.0, -500.0), "distortion": (0.02, 0.0)}))


class ProjectorOpticsConfig(StrictModel):
    """``rig.projector.optics``: the projector lens. Missing keys take the model's defaults."""

    model: str = Field("thinlens", description="a key of PROJECTOR_LENS_MODELS: pinhole (ideal) or thinlens")
    f_number: float = Field(1.8, ge=0.7, le=32.0, description="the lens f-number (thinlens)")
    focal_length_mm: float = Field(6.1, gt=0.5, le=100.0, description="the lens focal length (sets the aperture "
                                   "diameter f/N of the thin lens)")
    focus_distance_m: float = Field(0.75, gt=0.05, le=1000.0, description="distance of the plane in focus (thinlens)")
    lateral_ca_ppm: tuple[float, float, float] = Field(
        (0.0, 0.0, 0.0), description="radial magnification of the R, G, B slide images, ppm")
    distortion: tuple[float, float] = Field((0.0, 0.0), description="radial distortion (k1, k2) of the projected "
                                            "image on normalised coordinates (positive: pincushion)")
    defocus: Literal["prefiltered", "aperture"] = Field(
        "prefiltered", description="how the thin lens's defocus is rendered: 'prefiltered' (the pattern "
        "blurred by the circle of confusion at each point's distance, from a stack of disc-blurred patterns "
        "blended between levels 0.25 projector px apart: no Monte Carlo noise) or 'aperture' (a random point "
        "of the lens per sample: exact in the mean, noisy)")

    @model_validator(mode="before")
    @classmethod
    def _model_defaults(cls, data: Any) -> Any:
        if not isinstance(data, dict):
            return data
        name = data.get("model", "thinlens")
        if not isinstance(name, str):
            return data
        try:
            model = PROJECTOR_LENS_MODELS.get_method(name, key="model")
        except ConfigError as exc:
            raise ValueError(str(exc).removeprefix("model: ")) from None
        return {**model.defaults, **data}

    @field_validator("lateral_ca_ppm", "distortion")
    @classmethod
    def _finite(cls, v):  # noqa: ANN001, ANN206
        if not all(math.isfinite(x) for x in v):
            raise ValueError(f"must be finite, got {list(v)}")
        return v

    @field_validator("lateral_ca_ppm")
    @classmethod
    def _ca(cls, v: tuple[float, float, float]) -> tuple[float, float, float]:
        if any(abs(x) > 20000 for x in v):
            raise ValueError(f"lateral_ca_ppm must lie within ±20000 ppm, got {list(v)}")
        return v

    @field_validator("distortion")
    @classmethod
    def _dist(cls, v: tuple[float, float]) -> tuple[float, float]:
        if any(abs(x) > 0.5 for x in v):
            raise ValueError(f"distortion (k1, k2) must lie within ±0.5, got {list(v)}")
        return v

    @property
    def thin_lens(self) -> bool:
        return PROJECTOR_LENS_MODELS.get_method(self.model, key="rig.projector.optics.model").thin_lens

    @property
    def aperture_radius_m(self) -> float:
        return self.focal_length_mm * 1e-3 / (2.0 * self.f_number)

    @property
    def warps_slide(self) -> bool:
        """Whether the slide is warped per primary (chromatic aberration or distortion)."""
        return any(self.lateral_ca_ppm) or any(self.distortion)

    def defocus_levels(self, fx_px: float, z_range_m: tuple[float, float] = DEFOCUS_STACK_Z_RANGE_M) -> tuple[float, int]:
        """(step, count) of the disc radii (projector px) of the prefiltered defocus stack: steps
        of at least ``DEFOCUS_STACK_STEP_PX`` up to the largest circle of confusion over
        ``z_range_m`` (nearer or farther points take the last level), at most
        ``DEFOCUS_STACK_MAX_LEVELS`` levels."""
        r_max = max(0.5 * self.circle_of_confusion_px(z, fx_px) for z in z_range_m)
        step = max(DEFOCUS_STACK_STEP_PX, r_max / (DEFOCUS_STACK_MAX_LEVELS - 1))
        return step, int(math.ceil(r_max / step)) + 1

    def circle_of_confusion_px(self, z_m: float, fx_px: float) -> float:
        """Blur-disc diameter of the projected pattern on a plane at ``z_m``, projector pixels:
        ``2 R fx |1/z - 1/S|`` (0 for the pinhole)."""
        if not self.thin_lens:
            return 0.0
        return 2.0 * self.aperture_radius_m * fx_px * abs(1.0 / z_m - 1.0 / self.focus_distance_m)


# --------------------------------------------------------------------------------------------
# The shipped response table
# --------------------------------------------------------------------------------------------

#: Per-primary display gammas of the shipped LUT: a projector calibrated to an sRGB-like
#: curve, with the small per-primary spread of factory calibrations.
RESPONSE_LUT_GAMMAS = (2.30, 2.20, 2.10)


def _srgb_eotf(p: np.ndarray) -> np.ndarray:
    return np.where(p <= 0.04045, p / 12.92, ((p + 0.055) / 1.055) ** 2.4)


def response_lut_csv(n: int = 256) -> str:
    """The shipped ``projector_response_dlp_approx`` table: for 8-bit drive levels, the sRGB
    EOTF raised to ``γ_k / 2.2`` per primary (an approximation, not a measurement)."""
    drive = np.arange(n, dtype=np.float64) / (n - 1)
    cols = [_srgb_eotf(drive) ** (g / 2.2) for g in RESPONSE_LUT_GAMMAS]
    lines = [
        "# name: projector_response_dlp_approx",
        "# kind: approximation",
        "# provenance: PARAMETRIC APPROXIMATION of a consumer DLP LED projector's per-primary response "
        "(not measured); generated by synth.rig.projector.response_lut_csv "
        "(python -m synth.rig.projector --write-lut spectra/).",
        "# provenance: model: f_k(p) = sRGB_EOTF(p) ** (gamma_k / 2.2), gamma_k = "
        + ", ".join(f"{c} {g:g}" for c, g in zip("rgb", RESPONSE_LUT_GAMMAS)) + "; 256 drive levels.",
        "# units: drive 0..1 (8-bit level / 255) -> relative light of the primary 0..1 (before black level and gain)",
        "drive,r,g,b",
    ]
    for i in range(n):
        lines.append(f"{drive[i]:.8f}," + ",".join(f"{c[i]:.8f}" for c in cols))
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    import argparse
    import sys
    from pathlib import Path

    parser = argparse.ArgumentParser(prog="python -m synth.rig.projector",
                                     description="Regenerate the shipped projector response table.")
    parser.add_argument("--write-lut", metavar="DIR", type=Path, required=True, help="output directory (spectra/)")
    args = parser.parse_args(argv)
    args.write_lut.mkdir(parents=True, exist_ok=True)
    path = args.write_lut / "projector_response_dlp_approx.csv"
    path.write_text(response_lut_csv(), encoding="utf-8")
    print(path, file=sys.stdout)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
