"""Small line and scatter plots for the fit report, drawn with OpenCV (matplotlib is not a
dependency of synth)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

__all__ = ["Series", "plot_png"]

#: BGR
COLOURS = {"R": (40, 40, 210), "G": (40, 160, 40), "B": (200, 90, 30), "k": (30, 30, 30), "grey": (150, 150, 150),
           "orange": (0, 140, 255), "purple": (160, 60, 160), "cyan": (200, 170, 0)}
PALETTE = ("k", "R", "G", "B", "orange", "purple", "cyan", "grey")


@dataclass
class Series:
    x: Sequence[float]
    y: Sequence[float]
    label: str
    colour: str = "k"
    line: bool = True
    marker: bool = False


def _ticks(lo: float, hi: float, n: int = 5) -> list[float]:
    span = hi - lo
    if span <= 0:
        return [lo]
    step = 10 ** math.floor(math.log10(span / n))
    for m in (1, 2, 5, 10):
        if span / (step * m) <= n:
            step *= m
            break
    start = math.ceil(lo / step) * step
    return [start + i * step for i in range(int((hi - start) / step + 1e-9) + 1)]


def plot_png(path: str | Path, series: Sequence[Series], xlabel: str, ylabel: str, title: str,
             size_wh: tuple[int, int] = (760, 460), log_x: bool = False, y_range: tuple[float, float] | None = None
             ) -> Path:
    """Lines and markers over numeric axes, a legend top right; non-finite points are left out."""
    w, h = size_wh
    img = np.full((h, w, 3), 255, np.uint8)
    left, top, right, bottom = 80, 52, w - 20, h - 55
    tx = (lambda v: math.log10(v)) if log_x else (lambda v: v)
    xs = [tx(float(v)) for s in series for v in s.x if np.isfinite(v) and (not log_x or v > 0)]
    ys = [float(v) for s in series for v in s.y if np.isfinite(v)]
    x0, x1 = (min(xs), max(xs)) if xs else (0.0, 1.0)
    y0, y1 = y_range if y_range else ((min(ys), max(ys)) if ys else (0.0, 1.0))
    if x1 <= x0:
        x1 = x0 + 1.0
    if y1 <= y0:
        y1 = y0 + 1.0
    pad = 0.05 * (y1 - y0)
    y0, y1 = (y0, y1) if y_range else (y0 - pad, y1 + pad)

    def px(v: float) -> int:
        return int(round(left + (tx(v) - x0) / (x1 - x0) * (right - left)))

    def py(v: float) -> int:
        return int(round(bottom - (v - y0) / (y1 - y0) * (bottom - top)))

    font = cv2.FONT_HERSHEY_SIMPLEX
    cv2.rectangle(img, (left, top), (right, bottom), (0, 0, 0), 1)
    for t in _ticks(y0, y1):
        cv2.line(img, (left - 4, py(t)), (left, py(t)), (0, 0, 0), 1)
        cv2.putText(img, f"{t:.4g}", (4, py(t) + 4), font, 0.38, (0, 0, 0), 1, cv2.LINE_AA)
    for t in _ticks(x0, x1):
        v = 10**t if log_x else t
        xx = int(round(left + (t - x0) / (x1 - x0) * (right - left)))
        cv2.line(img, (xx, bottom), (xx, bottom + 4), (0, 0, 0), 1)
        cv2.putText(img, f"{v:.3g}", (xx - 12, bottom + 18), font, 0.38, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(img, title, (left, 20), font, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(img, xlabel, (left + (right - left) // 2 - 5 * len(xlabel) // 2, h - 12), font, 0.45, (0, 0, 0), 1,
                cv2.LINE_AA)
    cv2.putText(img, ylabel, (4, top - 8), font, 0.4, (60, 60, 60), 1, cv2.LINE_AA)
    for i, s in enumerate(series):
        c = COLOURS.get(s.colour, COLOURS[PALETTE[i % len(PALETTE)]])
        pts = [(px(float(a)), py(float(b))) for a, b in zip(s.x, s.y)
               if np.isfinite(a) and np.isfinite(b) and (not log_x or a > 0)]
        if s.line:
            for p, q in zip(pts[:-1], pts[1:]):
                cv2.line(img, p, q, c, 2, cv2.LINE_AA)
        if s.marker:
            for p in pts:
                cv2.circle(img, p, 3, c, -1, cv2.LINE_AA)
        if not s.label:
            continue
        shown = sum(1 for q in series[:i] if q.label)
        ly = top + 16 + 16 * shown
        cv2.line(img, (right - 190, ly - 4), (right - 165, ly - 4), c, 2)
        cv2.putText(img, s.label[:28], (right - 160, ly), font, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
    path = Path(path)
    if not cv2.imwrite(str(path), img):
        raise OSError(f"cannot write {path}")
    return path
