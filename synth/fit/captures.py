"""The captures of a fit: ``captures.yaml`` (what each image is and how it was taken) and the
raw Bayer frames it names.

``captures.yaml`` is written as a template by ``synth fit protocol`` (every ``raw`` and
``exposure_s`` still empty), filled in by whoever stands in front of the rig, or written whole by
``synth fit simulate``. Each entry names one frame: its ``kind`` (what was in front of the
camera), the projector image it showed (``display``, ``drive``), the settings (``exposure_s``,
``z_m``, ...) and the file (``raw``: the camera's Bayer mosaic as a one-channel 8- or 16-bit PNG of
raw DN, paths relative to the folder of ``captures.yaml``; ``rgb``: an optional 8-bit image through
an ISP, for looking at, never read by the fit).

Kinds (:data:`CAPTURE_KINDS`):

* ``dark``: lens capped; at the reference exposure (the photon transfer's darks) and at other
  exposures (the dark current);
* ``ptc``: the matte plane at ``z_m`` under a uniform grey display, two frames per level (the
  EMVA 1288 photon-transfer pairs; the level is varied by the drive at one exposure);
* ``prnu``: a stack of frames of one grey level near half of saturation (PRNU);
* ``saturation``: the white display, overexposed (every pixel at the saturation plateau);
* ``flat``: a uniform light source filling the view, projector off (vignetting);
* ``response``: the plane under one primary alone at a drive level (``primary`` R, G or B), under
  full white (``W``), full black (``K``) and with the projector off (``O``: the stray light), all at
  one exposure;
* ``edge``: the slanted-edge card at ``z_m``, under a uniform grey display;
* ``fringe``: the plane at ``z_m`` under step ``step`` of ``steps`` of a grey sinusoidal fringe.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
from pydantic import Field, ValidationError, field_validator, model_validator

from synth.camera.sensor import BAYER_LAYOUTS
from synth.config_base import StrictModel, validation_error_to_config_error
from synth.errors import ConfigError, InputFileError

__all__ = ["CAPTURE_KINDS", "Capture", "CapturesFile", "CaptureSet", "load_captures", "write_captures"]

CAPTURES_SCHEMA = 1
CaptureKind = Literal["dark", "ptc", "prnu", "saturation", "flat", "response", "edge", "fringe"]
CAPTURE_KINDS: tuple[str, ...] = ("dark", "ptc", "prnu", "saturation", "flat", "response", "edge", "fringe")
Primary = Literal["R", "G", "B", "W", "K", "O"]


class Capture(StrictModel):
    """One frame of the protocol (see the module docstring for the kinds)."""

    name: str = Field(description="unique name of the frame")
    kind: CaptureKind
    raw: str | None = Field(None, description="the raw Bayer mosaic: a one-channel 8- or 16-bit PNG of raw DN, "
                            "relative to the folder of captures.yaml")
    rgb: str | None = Field(None, description="optional 8-bit ISP image (for looking at; not read)")
    exposure_s: float | None = Field(None, gt=0, description="exposure time, s")
    frame: int = Field(0, ge=0, description="repeat index among frames of the same settings")
    display: str | None = Field(None, description="the projector image shown (a file of the protocol's displays/)")
    drive: tuple[float, float, float] | None = Field(None, description="drive of a uniform display (R, G, B), 0..1")
    z_m: float | None = Field(None, gt=0, description="distance of the plane or card from the rig, m")
    level: int | None = Field(None, ge=0, description="the drive level's index (ptc) or 8-bit code (response)")
    primary: Primary | None = Field(None, description="response: the primary shown alone (W = all at full, K = all at 0, O = projector off)")
    group: str | None = Field(None, description="dark: 'reference' (at the photon-transfer exposure) or 'current'")
    step: int | None = Field(None, ge=0, description="fringe: phase step index")
    steps: int | None = Field(None, ge=3, description="fringe: number of phase steps")
    period_px: float | None = Field(None, gt=0, description="fringe: period along the projector's x, projector px")
    fringe_mean: float | None = Field(None, ge=0, le=1, description="fringe: mean drive a")
    fringe_amplitude: float | None = Field(None, ge=0, le=1, description="fringe: amplitude b (drive a + b cos)")
    edge_angle_deg: float | None = Field(None, description="edge: tilt of the edge from the vertical, degrees")
    note: str = Field("", description="what to do for this frame")

    @field_validator("drive")
    @classmethod
    def _drive(cls, v):  # noqa: ANN001, ANN206
        if v is not None and not all(math.isfinite(x) and 0.0 <= x <= 1.0 for x in v):
            raise ValueError(f"drive values must lie in 0..1, got {list(v)}")
        return v


class CapturesFile(StrictModel):
    """``captures.yaml``."""

    schema_version: int = Field(CAPTURES_SCHEMA, description="captures.yaml schema version")
    camera: Literal["left"] = Field("left", description="the camera the frames come from")
    width_px: int = Field(gt=0, description="frame width, px (the config's rig.camera x rig.resolution_scale)")
    height_px: int = Field(gt=0, description="frame height, px")
    bayer_pattern: str = Field("RGGB", description="colour filter layout of the raw frames")
    bit_depth: int = Field(12, ge=8, le=16, description="ADC bits: raw values run up to 2^bits - 1")
    projector_width_px: int = Field(gt=0, description="projector width, px (the displays' size)")
    projector_height_px: int = Field(gt=0, description="projector height, px")
    colour_cycle_s: float | None = Field(None, gt=0, description="the projector's colour cycle: projector-lit "
                                         "exposures are whole multiples of it (None: a projector without one)")
    captures: list[Capture] = Field(default_factory=list)

    @field_validator("bayer_pattern")
    @classmethod
    def _bayer(cls, v: str) -> str:
        BAYER_LAYOUTS.get_method(v, key="bayer_pattern")
        return v

    @model_validator(mode="after")
    def _unique(self) -> "CapturesFile":
        seen: set[str] = set()
        for c in self.captures:
            if c.name in seen:
                raise ValueError(f"capture name {c.name!r} appears twice")
            seen.add(c.name)
        if self.schema_version != CAPTURES_SCHEMA:
            raise ValueError(f"schema_version={self.schema_version} is not supported (this synth reads {CAPTURES_SCHEMA})")
        return self

    @property
    def full_scale_dn(self) -> int:
        return 2**self.bit_depth - 1


def load_captures_file(path: str | os.PathLike[str]) -> CapturesFile:
    """Read and validate ``captures.yaml`` (errors name the file and the key path)."""
    from synth.io.text import read_yaml_file

    p = Path(path)
    data = read_yaml_file(p, "captures.yaml")
    if not isinstance(data, dict):
        raise InputFileError(f"{p}: expected a mapping (captures.yaml of synth fit protocol/simulate)")
    try:
        return CapturesFile.model_validate(data)
    except ValidationError as exc:
        raise validation_error_to_config_error(exc, CapturesFile, str(p)) from None


def write_captures(path: Path, captures: CapturesFile) -> None:
    """``captures.yaml``: each capture with the fields it has (``raw`` and ``exposure_s`` always,
    empty in a template, so that the reader sees what to fill in)."""
    import yaml

    data = captures.model_dump(mode="json", exclude={"captures"})
    rows = []
    for c in captures.captures:
        d = c.model_dump(mode="json", exclude_none=True)
        d.setdefault("raw", None)
        d.setdefault("exposure_s", None)
        rows.append(d)
    data["captures"] = rows

    class Dumper(yaml.SafeDumper):
        pass

    def seq(d, v):  # short lists of numbers in flow style, the list of captures as blocks
        flat = all(not isinstance(x, (list, dict)) for x in v)
        return d.represent_sequence("tag:yaml.org,2002:seq", v, flow_style=flat)

    Dumper.add_representer(list, seq)
    path.write_text(yaml.dump(data, Dumper=Dumper, sort_keys=False, width=120, default_flow_style=False),
                    encoding="utf-8")


@dataclass
class CaptureSet:
    """The captures of a fit folder: the parsed file, its folder and a cache of decoded frames."""

    spec: CapturesFile
    root: Path

    def __post_init__(self) -> None:
        self._cache: dict[str, np.ndarray] = {}

    def of_kind(self, kind: str, **where) -> list[Capture]:
        """The captures of ``kind`` whose fields equal ``where`` (in file order)."""
        return [c for c in self.spec.captures if c.kind == kind and all(getattr(c, k) == v for k, v in where.items())]

    def frame(self, cap: Capture) -> np.ndarray:
        """The raw mosaic of ``cap``, float64 [H, W] DN, checked: the file given and readable, a
        one-channel image of the frame size, values within the bit depth."""
        hit = self._cache.get(cap.name)
        if hit is not None:
            return hit
        from synth.io.png import read_png

        if cap.raw is None:
            raise InputFileError(f"capture {cap.name}: no raw file given (fill in its 'raw' in captures.yaml)")
        path = self.root / cap.raw
        try:
            img = read_png(path)
        except InputFileError as exc:
            raise InputFileError(f"capture {cap.name}: {exc}") from None
        s = self.spec
        if img.ndim != 2:
            raise InputFileError(f"capture {cap.name}: {path} must be a one-channel Bayer mosaic of raw DN, "
                                 f"got shape {list(img.shape)}")
        if img.shape != (s.height_px, s.width_px):
            raise InputFileError(f"capture {cap.name}: {path} is {img.shape[1]}x{img.shape[0]} px, the captures are "
                                 f"{s.width_px}x{s.height_px} (width_px x height_px of captures.yaml)")
        top = int(img.max())
        if top > s.full_scale_dn:
            raise InputFileError(f"capture {cap.name}: {path} holds {top} DN, above the {s.bit_depth}-bit full scale "
                                 f"{s.full_scale_dn} (bit_depth of captures.yaml)")
        out = img.astype(np.float64)
        out.setflags(write=False)
        self._cache[cap.name] = out
        return out

    def exposure(self, cap: Capture) -> float:
        if cap.exposure_s is None:
            raise InputFileError(f"capture {cap.name}: no exposure_s given (fill it in in captures.yaml)")
        return float(cap.exposure_s)

    def stack(self, caps: Iterable[Capture]) -> np.ndarray:
        return np.stack([self.frame(c) for c in caps])


def load_captures(folder: str | os.PathLike[str]) -> CaptureSet:
    """The capture set of a folder holding ``captures.yaml``."""
    root = Path(folder)
    if root.exists() and not root.is_dir():
        raise InputFileError(f"{root}: is a file, expected a folder with captures.yaml")
    if not root.is_dir():
        raise InputFileError(f"{root}: no such folder (expected a folder with captures.yaml)")
    path = root / "captures.yaml"
    if path.is_dir():
        raise InputFileError(f"{path}: is a folder, expected the captures.yaml file")
    if not path.is_file():
        raise InputFileError(f"{root}: no captures.yaml in it (write one with `synth fit protocol` or "
                             f"`synth fit simulate`)")
    return CaptureSet(load_captures_file(path), root)


def bayer_planes(raw: np.ndarray, pattern: str) -> dict[str, list[tuple[int, int]]]:
    """The 2x2 offsets of each colour of a Bayer layout: {'R': [(dy, dx)], 'G': [.., ..], 'B': [..]}."""
    layout = BAYER_LAYOUTS.get_method(pattern, key="bayer_pattern")
    out: dict[str, list[tuple[int, int]]] = {"R": [], "G": [], "B": []}
    for k, off in enumerate(((0, 0), (0, 1), (1, 0), (1, 1))):
        out["RGB"[layout[k]]].append(off)
    return out


def require(condition: bool, message: str) -> None:
    """A missing or unusable capture: a one-line :class:`ConfigError` (exit 2) naming it."""
    if not condition:
        raise ConfigError(message)
