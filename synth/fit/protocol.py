"""The capture protocol of ``synth fit``: which frames to take, with which projector images,
and the files ``synth fit protocol`` writes for someone standing in front of the rig
(``docs/fit_protocol.md`` explains it step by step).

A :class:`ProtocolSettings` (derived from a config by :func:`default_protocol`) fixes the depths,
the drive levels, the fringe and the frame counts; :func:`protocol_captures` turns it into the list
of captures of ``captures.yaml`` (every ``raw`` and ``exposure_s`` left to fill in), and
:func:`write_displays` writes the projector images (8-bit PNGs at the projector's resolution) and
a printable slanted-edge card.

Exposures of projector-lit frames are whole multiples of the projector's colour cycle (a DLP
shows its primaries in turn: a shorter or fractional exposure sees them unequally and flickers
from frame to frame); brightness is set with the display's drive level, the distance and the
number of cycles.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from pydantic import Field, field_validator

from synth.config import GenerateConfig
from synth.config_base import StrictModel
from synth.fit.captures import Capture, CapturesFile

__all__ = ["ProtocolSettings", "default_protocol", "fringe_drive", "protocol_captures", "write_displays"]

#: the display gamma the drive levels of the photon transfer are spaced for (their light then
#: rises about linearly; the fit never assumes it)
NOMINAL_GAMMA = 2.2


class ProtocolSettings(StrictModel):
    """What the protocol measures and how often (defaults: :func:`default_protocol`)."""

    depths_m: tuple[float, ...] = Field(description="distances of the slanted-edge card and the fringe plane, m "
                                        "(at least 4, spread across the working range and beyond it)")
    reference_depth_m: float = Field(1.0, gt=0, description="distance of the plane for the photon transfer and the "
                                     "response curves, m")
    response_levels: int = Field(17, ge=16, le=256, description="drive levels per primary (8-bit codes 0..255)")
    ptc_levels: int = Field(12, ge=10, le=64, description="grey levels of the photon transfer, two frames each")
    dark_frames: int = Field(16, ge=2, description="capped-lens frames at the reference exposure (DSNU stack)")
    dark_current_frames: int = Field(4, ge=1, description="capped-lens frames at the long exposure (dark current)")
    dark_current_exposure_s: float = Field(1.0, gt=0, description="the long dark exposure, s")
    prnu_frames: int = Field(16, ge=4, description="frames of the PRNU stack (one grey level near half of full scale)")
    saturation_frames: int = Field(2, ge=1, description="overexposed white frames")
    response_frames: int = Field(1, ge=1, description="frames per response level")
    white_black_frames: int = Field(4, ge=1, description="frames of full white and of full black")
    flat_frames: int = Field(4, ge=1, description="frames of the uniform light source (vignetting)")
    edge_frames: int = Field(2, ge=1, description="frames of the slanted edge per depth")
    edge_angle_deg: float = Field(5.0, ge=2.0, le=15.0, description="tilt of the card's edge from the vertical")
    fringe_steps: int = Field(8, ge=4, le=32, description="phase steps of the fringe (8: the harmonics of a "
                              "non-linear projector up to the 6th leave the fundamental alone)")
    fringe_period_px: int = Field(8, ge=4, le=256, description="fringe period, projector px")
    fringe_levels: tuple[tuple[float, float], ...] = Field(
        ((0.5, 0.4), (0.25, 0.2), (0.125, 0.1), (0.0625, 0.05)),
        description="the fringes on offer, (mean drive a, amplitude b): use the brightest whose peak stays below "
        "80 % of full scale at the nearest depth in one colour cycle, the same at every depth")

    @field_validator("depths_m")
    @classmethod
    def _depths(cls, v: tuple[float, ...]) -> tuple[float, ...]:
        if len(v) < 4 or any(not (math.isfinite(z) and z > 0) for z in v):
            raise ValueError(f"depths_m needs at least 4 positive distances, got {list(v)}")
        return tuple(sorted(v))


def default_protocol(cfg: GenerateConfig) -> ProtocolSettings:
    """The protocol for a config: 7 depths evenly spaced in 1/z from 0.8x the nearest to 1.7x the
    farthest of ``scene.z_range_m`` (defocus grows linearly in 1/z, and the blur outside the working
    range pins down focus and f-number)."""
    lo, hi = cfg.scene.z_range_m
    inv = np.linspace(1.0 / (0.8 * lo), 1.0 / (1.7 * hi), 7)
    depths = tuple(float(round(1.0 / x, 3)) for x in inv)
    return ProtocolSettings(depths_m=depths, reference_depth_m=1.0)


def level_code(j: int, n: int) -> int:
    """The 8-bit code of level j of n evenly spaced drive levels (0 and 255 included)."""
    return int(round(255.0 * j / (n - 1)))


def ptc_codes(settings: ProtocolSettings) -> list[int]:
    """Grey codes of the photon transfer: spaced so that the nominal light rises linearly."""
    n = settings.ptc_levels
    return [int(round(255.0 * (j / (n - 1)) ** (1.0 / NOMINAL_GAMMA))) for j in range(n)]


def prnu_code(settings: ProtocolSettings) -> int:
    """The grey code of the PRNU stack: nominally 0.625 of white's light (half of full scale when
    white sits at 80 %)."""
    return int(round(255.0 * 0.625 ** (1.0 / NOMINAL_GAMMA)))


def fringe_drive(width_px: int, height_px: int, period_px: float, step: int, steps: int, a: float, b: float,
                 quantise: bool = True) -> np.ndarray:
    """Grey fringe drive [H, W] 0..1: ``a + b cos(2π (x + ½)/P − 2π n/N)`` along x, quantised to
    8-bit codes as the display file holds it."""
    x = np.arange(width_px, dtype=np.float64)
    row = a + b * np.cos(2.0 * np.pi * (x + 0.5) / period_px - 2.0 * np.pi * step / steps)
    row = np.clip(row, 0.0, 1.0)
    if quantise:
        row = np.round(row * 255.0) / 255.0
    return np.broadcast_to(row[None, :], (height_px, width_px)).copy()


def fringe_name(a: float, step: int) -> str:
    return f"fringe_a{int(round(a * 1000)):03d}_s{step}.png"


def _cap(**kw) -> Capture:
    return Capture(**kw)


def _grey(code: int) -> tuple[float, float, float]:
    v = code / 255.0
    return (v, v, v)


def protocol_captures(cfg: GenerateConfig, settings: ProtocolSettings) -> list[Capture]:
    """Every frame of the protocol, in the order to take them (``raw`` and ``exposure_s`` empty)."""
    z0 = settings.reference_depth_m
    out: list[Capture] = []
    for f in range(settings.dark_frames):
        out.append(_cap(name=f"dark_ref_{f:02d}", kind="dark", group="reference", frame=f,
                        note="lens capped, at the reference exposure (that of the ptc and response frames)"))
    for f in range(settings.dark_current_frames):
        out.append(_cap(name=f"dark_long_{f:02d}", kind="dark", group="current", frame=f,
                        exposure_s=settings.dark_current_exposure_s, note="lens capped, long exposure"))
    for j, code in enumerate(ptc_codes(settings)):
        for f in range(2):
            out.append(_cap(name=f"ptc_{j:02d}_{'ab'[f]}", kind="ptc", level=j, frame=f, z_m=z0,
                            display=f"grey_{code:03d}.png", drive=_grey(code),
                            note="white matte plane filling the view, room dark, reference exposure"))
    code = prnu_code(settings)
    for f in range(settings.prnu_frames):
        out.append(_cap(name=f"prnu_{f:02d}", kind="prnu", frame=f, z_m=z0, display=f"grey_{code:03d}.png",
                        drive=_grey(code), note="as ptc, reference exposure"))
    for f in range(settings.saturation_frames):
        out.append(_cap(name=f"saturation_{f:02d}", kind="saturation", frame=f, z_m=z0, display="white.png",
                        drive=(1.0, 1.0, 1.0),
                        note="as ptc, overexposed: every pixel of the plane at the plateau (4x the reference or more)"))
    n = settings.response_levels
    for k, p in enumerate("RGB"):
        for j in range(n):
            code = level_code(j, n)
            d = [0.0, 0.0, 0.0]
            d[k] = code / 255.0
            for f in range(settings.response_frames):
                out.append(_cap(name=f"response_{p}_{code:03d}" + (f"_{f}" if settings.response_frames > 1 else ""),
                                kind="response", primary=p, level=code, frame=f, z_m=z0,
                                display=f"{p}_{code:03d}.png", drive=tuple(d), note="as ptc, reference exposure"))
    for p, disp, d, note in (("W", "white.png", (1.0, 1.0, 1.0), "as ptc, reference exposure"),
                             ("K", "black.png", (0.0, 0.0, 0.0), "as ptc, reference exposure"),
                             ("O", None, None, "as ptc, reference exposure, projector switched off (the stray light)")):
        for f in range(settings.white_black_frames):
            out.append(_cap(name=f"response_{p}_{f:02d}", kind="response", primary=p,
                            level={"W": 255, "K": 0, "O": None}[p], frame=f, z_m=z0, display=disp, drive=d, note=note))
    for f in range(settings.flat_frames):
        out.append(_cap(name=f"flat_{f:02d}", kind="flat", frame=f,
                        note="projector off; a uniform diffuse light filling the whole view (light panel or diffuser "
                             "against the lens), brightest channel at 50-80 % of full scale"))
    for z in settings.depths_m:
        for f in range(settings.edge_frames):
            out.append(_cap(name=f"edge_{int(round(z * 1000)):04d}mm_{f}", kind="edge", frame=f, z_m=z,
                            edge_angle_deg=settings.edge_angle_deg,
                            note="slanted-edge card fronto-parallel at z_m, its edge through the image centre; a "
                                 "uniform grey display (any grey_*.png) and whole colour cycles with the light side "
                                 "at 40-80 % of full scale; record display and drive"))
    a, b = settings.fringe_levels[1]
    for z in settings.depths_m:
        for s in range(settings.fringe_steps):
            out.append(_cap(name=f"fringe_{int(round(z * 1000)):04d}mm_s{s}", kind="fringe", z_m=z, step=s,
                            steps=settings.fringe_steps, period_px=float(settings.fringe_period_px),
                            fringe_mean=a, fringe_amplitude=b, display=fringe_name(a, s),
                            note="white matte plane at z_m; one fringe level (fringe_mean) for every depth, whole "
                                 "colour cycles, peak below 80 % of full scale"))
    return out


def captures_template(cfg: GenerateConfig, settings: ProtocolSettings, width_px: int, height_px: int) -> CapturesFile:
    """The ``captures.yaml`` template of a config's camera and projector."""
    seq = cfg.rig.projector.sequence
    return CapturesFile(
        width_px=width_px, height_px=height_px, bayer_pattern=cfg.camera.sensor.bayer_pattern,
        bit_depth=cfg.camera.sensor.bit_depth, projector_width_px=cfg.pattern.width_px,
        projector_height_px=cfg.pattern.height_px,
        colour_cycle_s=None if seq.model == "continuous" else seq.cycle_s,
        captures=protocol_captures(cfg, settings))


def display_images(settings: ProtocolSettings, width_px: int, height_px: int) -> dict[str, np.ndarray]:
    """Every projector image of the protocol: file name -> uint8 [H, W, 3] (R, G, B)."""
    out: dict[str, np.ndarray] = {}

    def uniform(rgb: tuple[int, int, int]) -> np.ndarray:
        return np.broadcast_to(np.array(rgb, np.uint8), (height_px, width_px, 3)).copy()

    out["white.png"] = uniform((255, 255, 255))
    out["black.png"] = uniform((0, 0, 0))
    for code in sorted({*ptc_codes(settings), prnu_code(settings), *[level_code(j, 16 + 1) for j in range(17)]}):
        out[f"grey_{code:03d}.png"] = uniform((code, code, code))
    n = settings.response_levels
    for k, p in enumerate("RGB"):
        for j in range(n):
            c = [0, 0, 0]
            c[k] = level_code(j, n)
            out[f"{p}_{c[k]:03d}.png"] = uniform(tuple(c))
    for a, b in settings.fringe_levels:
        for s in range(settings.fringe_steps):
            d = fringe_drive(width_px, height_px, settings.fringe_period_px, s, settings.fringe_steps, a, b)
            g = np.round(d * 255.0).astype(np.uint8)
            out[fringe_name(a, s)] = np.repeat(g[..., None], 3, axis=2)
    return out


def slanted_edge_card(angle_deg: float = 5.0, width_px: int = 2480, height_px: int = 3508,
                      light: int = 230, dark: int = 40) -> np.ndarray:
    """A printable slanted-edge card (ISO 12233): uint8 grey [H, W] (A4 at 300 dpi by default), the
    light half on the left, the edge through the centre tilted ``angle_deg`` from the vertical,
    anti-aliased over one printer dot."""
    v, u = np.mgrid[0:height_px, 0:width_px].astype(np.float64)
    a = math.radians(angle_deg)
    s = (u - (width_px - 1) / 2.0) * math.cos(a) + (v - (height_px - 1) / 2.0) * math.sin(a)
    t = np.clip(0.5 + s, 0.0, 1.0)
    return np.round(light + (dark - light) * t).astype(np.uint8)


def write_displays(folder: Path, settings: ProtocolSettings, width_px: int, height_px: int) -> list[Path]:
    """Write the display images into ``folder`` (8-bit PNGs) and the printable card; returns the files."""
    from synth.io.png import write_png_u8

    folder.mkdir(parents=True, exist_ok=True)
    out = []
    for name, img in display_images(settings, width_px, height_px).items():
        write_png_u8(folder / name, img)
        out.append(folder / name)
    card = slanted_edge_card(settings.edge_angle_deg)
    write_png_u8(folder / "card_slanted_edge_a4_300dpi.png", np.repeat(card[..., None], 3, axis=2))
    out.append(folder / "card_slanted_edge_a4_300dpi.png")
    return out
