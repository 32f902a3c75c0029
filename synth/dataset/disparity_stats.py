"""Disparity and depth histograms of a dataset's ground truth, and the disparity-range warning.

Every complete sample's left-view GT is read once (``disp0.pfm``, ``depth0.exr`` channel Z;
finite pixels only): disparity is counted in 1 px bins, depth in 1 mm bins (depths beyond
:data:`DEPTH_CAP_M` share the last bin), so the percentiles are exact to a bin and the
histograms shown (:data:`DISPLAY_BINS` equal bins over the data's range) need no second pass.
The minimum and maximum are exact.

Stereo networks search a fixed disparity range: IGEV-Stereo and RAFT-Stereo are set up for
192 px (:data:`COMMON_NETWORK_MAX_DISP_PX`; IGEV's ``--max_disp 192``), while the paper preset
(``render_configs/paper.yaml``, full 1920x1200 at z 0.5 m) reaches about 676 px.
:func:`disparity_warning` names the remedies: ``synth export --scale S`` (disparity scales with
the image width) or the network's own max-disparity setting.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from synth.errors import ConfigError, InputFileError

#: The disparity search range IGEV-Stereo (``--max_disp 192``) and RAFT-Stereo default to, px.
COMMON_NETWORK_MAX_DISP_PX = 192
#: Depth beyond this shares the last 1 mm bin.
DEPTH_CAP_M = 100.0
#: Bins of the histograms shown (text, PNG).
DISPLAY_BINS = 16
#: Disparity beyond this (px) shares the last 1 px bin (no real rig reaches it).
DISPARITY_CAP_PX = 100_000


class _Fine:
    """A histogram of non-negative values in bins of ``width`` from 0, grown as needed."""

    def __init__(self, width: float, cap: float) -> None:
        self.width, self.cap = width, cap
        self.counts = np.zeros(0, np.int64)
        self.lo, self.hi, self.n = math.inf, -math.inf, 0

    def add(self, values: np.ndarray) -> None:
        v = values[np.isfinite(values)].astype(np.float64)
        if v.size == 0:
            return
        self.lo, self.hi, self.n = min(self.lo, float(v.min())), max(self.hi, float(v.max())), self.n + int(v.size)
        idx = np.floor(np.clip(v, 0.0, self.cap) / self.width).astype(np.int64)
        c = np.bincount(idx)
        if c.size > self.counts.size:
            self.counts = np.pad(self.counts, (0, c.size - self.counts.size))
        self.counts[: c.size] += c

    def percentile(self, q: float) -> float | None:
        if self.n == 0:
            return None
        k = int(np.searchsorted(np.cumsum(self.counts), q / 100.0 * self.n, side="left"))
        return float(min(max((k + 0.5) * self.width, self.lo), self.hi))

    def summary(self, unit: str, bins: int = DISPLAY_BINS) -> dict[str, Any]:
        if self.n == 0:
            return {"unit": unit, "num_pixels": 0, "min": None, "max": None, "p1": None, "median": None,
                    "p99": None, "edges": [], "counts": []}
        # equal display bins made of whole fine bins, so every pixel is counted once and exactly
        first, last = int(math.floor(self.lo / self.width)), int(math.floor(self.hi / self.width))
        per = max(1, math.ceil((last - first + 1) / bins))
        n_bins = math.ceil((last - first + 1) / per)
        edges = (first + per * np.arange(n_bins + 1)) * self.width
        centres = (np.arange(self.counts.size) + 0.5) * self.width
        counts, _ = np.histogram(centres, bins=edges, weights=self.counts)
        return {"unit": unit, "num_pixels": self.n, "min": self.lo, "max": self.hi, "p1": self.percentile(1),
                "median": self.percentile(50), "p99": self.percentile(99),
                "edges": [float(e) for e in edges], "counts": [int(c) for c in counts]}


def sample_folders(root: str | Path) -> list[Path]:
    """The complete sample folders of a dataset (``samples/NNNNNN`` with meta.json), else the
    sample folders directly under ``root``."""
    from synth.dataset.writer import existing_samples, is_complete

    root = Path(root)
    found = existing_samples(root)
    if found:
        return [f for _, f in sorted(found.items())]
    return sorted(p for p in root.glob("*") if p.name.isdigit() and is_complete(p))


def gt_histograms(root: str | Path, network_max_disp_px: float = COMMON_NETWORK_MAX_DISP_PX) -> dict[str, Any]:
    """Histograms of the left GT over every sample: ``{"num_samples", "disparity_px": {...},
    "depth_m": {...}}``, each with ``min``, ``p1``, ``median``, ``p99``, ``max``, ``num_pixels``
    and :data:`DISPLAY_BINS` ``edges``/``counts``; the disparity also with
    ``network_max_disp_px`` and ``fraction_above_network_max`` (to 1 px)."""
    from synth.io import read_exr, read_pfm

    folders = sample_folders(root)
    if not folders:
        raise ConfigError(f"{root}: no complete samples (samples/NNNNNN with meta.json) to count")
    disp, depth = _Fine(1.0, DISPARITY_CAP_PX), _Fine(0.001, DEPTH_CAP_M)
    for f in folders:
        d = read_pfm(f / "disp0.pfm")
        if np.any(np.isfinite(d) & (d < 0)):
            raise InputFileError(f"{f / 'disp0.pfm'}: negative disparities; not a synth GT file (see `synth check`)")
        disp.add(d)
        if (f / "depth0.exr").exists():
            z = read_exr(f / "depth0.exr").get("Z")
            if z is None:
                raise InputFileError(f"{f / 'depth0.exr'}: no channel Z")
            depth.add(np.where(z > 0, z, np.nan))
    dsum = disp.summary("px")
    above = int(disp.counts[int(math.ceil(network_max_disp_px)):].sum()) if disp.n else 0
    dsum.update(network_max_disp_px=network_max_disp_px, fraction_above_network_max=above / disp.n if disp.n else 0.0)
    return {"num_samples": len(folders), "view": "left (disp0.pfm, depth0.exr), finite pixels",
            "disparity_px": dsum, "depth_m": depth.summary("m")}


def disparity_warning(hist: dict[str, Any], network_max_disp_px: float = COMMON_NETWORK_MAX_DISP_PX) -> str | None:
    """The warning when the data's disparity exceeds ``network_max_disp_px``, naming the remedies
    (None when it fits)."""
    d = hist["disparity_px"]
    if d["max"] is None or d["max"] <= network_max_disp_px:
        return None
    scale = math.floor(network_max_disp_px / d["max"] * 100) / 100
    ndisp = int(math.ceil(d["max"] / 32) * 32)
    who = ("that IGEV-Stereo and RAFT-Stereo search by default" if network_max_disp_px == COMMON_NETWORK_MAX_DISP_PX
           else "the network searches (--network-max-disp)")
    share = d.get("fraction_above_network_max", 0.0) if d.get("network_max_disp_px") == network_max_disp_px else \
        sum(c for c, e in zip(d["counts"], d["edges"][:-1]) if e >= network_max_disp_px) / max(1, d["num_pixels"])
    return (f"disparity in the data reaches {d['max']:.0f} px (99th percentile {d['p99']:.0f} px, about "
            f"{100 * share:.0f} % of the pixels beyond {network_max_disp_px:g} px), more than the {network_max_disp_px:g} px "
            f"{who}: export it smaller with `synth export DATASET "
            f"--scale {scale:g} ...` (disparity scales with the width; add --crop H W to keep the crops large), or "
            f"raise the network's max-disparity setting (e.g. IGEV-Stereo --max_disp {ndisp})")


def format_histogram(h: dict[str, Any], title: str, width: int = 40, fmt: str = ".0f",
                     marker: float | None = None) -> str:
    """A text histogram: a summary line, then one bar per bin (``marker``: a value to flag)."""
    if not h["num_pixels"]:
        return f"{title}: no finite pixels"
    u = h["unit"]
    lines = [f"{title}, {h['num_pixels']} finite pixels: min {h['min']:{fmt}}, p1 {h['p1']:{fmt}}, median "
             f"{h['median']:{fmt}}, p99 {h['p99']:{fmt}}, max {h['max']:{fmt}} {u}"]
    peak, total = max(max(h["counts"]), 1), max(sum(h["counts"]), 1)
    for lo, hi, n in zip(h["edges"][:-1], h["edges"][1:], h["counts"]):
        flag = "  <- beyond" if marker is not None and hi > marker >= lo else ""
        lines.append(f"  [{lo:8{fmt}}, {hi:8{fmt}}) {u:<2} {100.0 * n / total:6.2f}% "
                     f"{'#' * int(round(width * n / peak))}{flag}")
    return "\n".join(lines)


def histogram_png(h: dict[str, Any], title: str, marker: float | None = None) -> np.ndarray:
    """A bar chart of one histogram (OpenCV drawing), uint8 RGB; ``marker`` a red vertical line."""
    import cv2

    w, hgt, m = 640, 360, 50
    img = np.full((hgt, w, 3), 255, np.uint8)
    font = cv2.FONT_HERSHEY_SIMPLEX
    cv2.putText(img, title[:80], (m, 24), font, 0.5, (20, 20, 20), 1, cv2.LINE_AA)
    if not h["num_pixels"]:
        cv2.putText(img, "no finite pixels", (m, hgt // 2), font, 0.5, (20, 20, 20), 1, cv2.LINE_AA)
        return img
    edges, counts = np.asarray(h["edges"]), np.asarray(h["counts"], np.float64)
    x0, x1, y0, y1 = m, w - m // 2, hgt - m, 40
    cv2.rectangle(img, (x0, y1), (x1, y0), (0, 0, 0), 1)
    span = edges[-1] - edges[0]
    to_x = lambda v: int(round(x0 + (v - edges[0]) / span * (x1 - x0)))  # noqa: E731
    peak = counts.max() if counts.max() > 0 else 1.0
    for lo, hi, c in zip(edges[:-1], edges[1:], counts):
        top = int(round(y0 - c / peak * (y0 - y1 - 4)))
        cv2.rectangle(img, (to_x(lo) + 1, top), (max(to_x(hi) - 1, to_x(lo) + 1), y0 - 1), (70, 110, 180), -1)
    for v in np.linspace(edges[0], edges[-1], 5):
        x = to_x(v)
        cv2.line(img, (x, y0), (x, y0 + 4), (0, 0, 0), 1)
        label = f"{v:.3g}"
        cv2.putText(img, label, (x - 4 * len(label), y0 + 18), font, 0.4, (20, 20, 20), 1, cv2.LINE_AA)
    cv2.putText(img, h["unit"], (x1 - 20, y0 + 36), font, 0.45, (20, 20, 20), 1, cv2.LINE_AA)
    if marker is not None and edges[0] < marker < edges[-1]:
        x = to_x(marker)
        cv2.line(img, (x, y1), (x, y0), (200, 30, 30), 2)
        cv2.putText(img, f"{marker:g} {h['unit']}", (x + 4, y1 + 16), font, 0.45, (200, 30, 30), 1, cv2.LINE_AA)
    return img
