"""The fit blocks: one per group of parameters that one kind of capture measures.

A block (:class:`FitBlock`, registered in :data:`FIT_BLOCKS` by its module) declares the capture
kinds it reads, the blocks it needs first (the sensor's black level and gain serve every other
block), and two functions of the captures:

* ``statistics(captures, context, results) -> dict``: the measured statistics (the photon transfer
  points, the response curves, the edge spread per depth, the modulation per depth), plain data;
* ``fit(stats, context, results) -> BlockResult``: the estimates (:class:`Estimate`, each with its
  config key, value, uncertainty and fit residual) from those statistics;
* ``summary(stats) -> dict``: the statistics in compact, model-free form (the edge spread per depth
  rather than every pixel), for the report and the closure.

The closure (:mod:`synth.fit.closure`) computes the same summaries on captures simulated with the
fitted parameters and compares them with ``compare``.

Missing or unusable captures of a block that was given some are a one-line :class:`ConfigError`
naming the capture and what is missing; a block given none of its captures is not fitted (its
parameters are left out of ``fitted.yaml`` with the reason in the report).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from synth.config import GenerateConfig
from synth.fit.captures import Capture, CaptureSet, bayer_planes
from synth.registry import Registry
from synth.rig.geometry import StereoRig

__all__ = ["BlockResult", "Estimate", "FIT_BLOCKS", "FitBlock", "FitContext", "plane_roi", "planes_of"]


@dataclass
class Estimate:
    """One fitted quantity. ``key`` is its config key (or a diagnostic name without a dot);
    ``overlay`` what goes into ``fitted.yaml`` when it is fitted (usually ``{key: value}``)."""

    key: str
    value: Any
    uncertainty: Any = None
    residual: Any = None
    unit: str = ""
    fitted: bool = True
    reason: str = ""
    overlay: dict[str, Any] = field(default_factory=dict)
    note: str = ""

    def as_json(self) -> dict[str, Any]:
        return {"key": self.key, "value": self.value, "uncertainty": self.uncertainty, "residual": self.residual,
                "unit": self.unit, "fitted": self.fitted, "reason": self.reason, "note": self.note,
                "in_fitted_yaml": bool(self.fitted and self.overlay)}


def not_fitted(key: str, reason: str, unit: str = "") -> Estimate:
    return Estimate(key, None, fitted=False, reason=reason, unit=unit)


@dataclass
class BlockResult:
    """What a block found: its estimates, the statistics it fitted (for plots and the closure),
    the model curves of the plots and notes."""

    name: str
    estimates: list[Estimate]
    statistics: dict[str, Any] = field(default_factory=dict)
    model: dict[str, Any] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    fitted: bool = True
    reason: str = ""

    def get(self, key: str) -> Estimate | None:
        return next((e for e in self.estimates if e.key == key), None)

    def value(self, key: str) -> Any:
        e = self.get(key)
        return None if e is None or not e.fitted else e.value


@dataclass
class FitContext:
    """The base config of the fit and what is derived from it."""

    cfg: GenerateConfig
    rig: StereoRig
    captures: CaptureSet

    @property
    def camera(self):
        return self.rig.left


Stats = dict[str, Any]
Results = dict[str, BlockResult]


@dataclass(frozen=True)
class FitBlock:
    name: str
    kinds: tuple[str, ...]
    depends: tuple[str, ...]
    statistics: Callable[[CaptureSet, FitContext, Results], Stats]
    fit: Callable[[Stats, FitContext, Results], BlockResult]
    compare: Callable[[Stats, Stats], dict[str, Any]] | None = None
    #: the statistics as the report and the closure compare them (compact, model-free); None: as they are
    summary: Callable[[Stats], Stats] | None = None
    #: parameters (config keys) the block estimates, for the report of a block not fitted
    keys: tuple[str, ...] = ()
    doc: str = ""


FIT_BLOCKS: Registry[FitBlock] = Registry("fit block")


def plane_roi(shape: tuple[int, int], fraction_w: float = 0.5, fraction_h: float = 0.5,
              centre: tuple[float, float] | None = None, half_px: int | None = None) -> tuple[slice, slice]:
    """A centred region of a frame (rows, cols), even-aligned so that it holds whole Bayer tiles."""
    h, w = shape
    cy, cx = (h / 2.0, w / 2.0) if centre is None else centre
    if half_px is not None:
        hh = hw = half_px
    else:
        hh, hw = int(h * fraction_h / 2), int(w * fraction_w / 2)
    y0, x0 = max(0, int(cy - hh)) // 2 * 2, max(0, int(cx - hw)) // 2 * 2
    y1, x1 = min(h, int(cy + hh)) // 2 * 2, min(w, int(cx + hw)) // 2 * 2
    return slice(y0, y1), slice(x0, x1)


def planes_of(frame: np.ndarray, pattern: str, roi: tuple[slice, slice] | None = None) -> dict[str, np.ndarray]:
    """The four Bayer sub-planes of a frame (or of its even-aligned ROI): {'R', 'G1', 'G2', 'B'}."""
    f = frame if roi is None else frame[roi]
    offs = bayer_planes(f, pattern)
    return {"R": f[offs["R"][0][0]::2, offs["R"][0][1]::2], "G1": f[offs["G"][0][0]::2, offs["G"][0][1]::2],
            "G2": f[offs["G"][1][0]::2, offs["G"][1][1]::2], "B": f[offs["B"][0][0]::2, offs["B"][0][1]::2]}


def channel_means(frame: np.ndarray, pattern: str, roi: tuple[slice, slice]) -> np.ndarray:
    """(R, G, B) means of a frame's ROI over the Bayer sites of each colour, DN."""
    p = planes_of(frame, pattern, roi)
    return np.array([p["R"].mean(), 0.5 * (p["G1"].mean() + p["G2"].mean()), p["B"].mean()])


def black_level(results: Results) -> float:
    """The fitted black level (DN) for the other blocks."""
    return float(results["sensor"].value("camera.sensor.black_level_dn"))


def dark_offset(results: Results, exposure_s: float) -> float:
    """The dark mean (DN) at an exposure: black level plus K times the dark charge."""
    s = results["sensor"]
    k = s.value("camera.sensor.gain_dn_per_e") or 0.0
    dc = s.value("camera.sensor.dark_current_e_per_s") or 0.0
    return black_level(results) + float(k) * float(dc) * float(exposure_s)


def first(caps: list[Capture]) -> Capture | None:
    return caps[0] if caps else None
