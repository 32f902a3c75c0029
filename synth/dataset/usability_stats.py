"""Usability of a dataset's images (issue 20.4): per sample and camera, what the auto exposure
chose and what it gave, read from each sample's ``meta.json`` (``cameras[i].sensor``):

* ``exposure_ms`` (``exposure_s_used``), ``projector_led_scale`` (the LED current the synchronised
  exposure set), ``gain_factor`` (auto gain), the colour sequence's ``primary_gains`` and
  ``below_one_cycle`` (a free-running exposure under one colour cycle: unbalanced primaries);
* ``median_lit_level``: the median raw pixel over the projector-lit pixels (the GT lit mask) as a
  fraction of the range above the black level, and ``saturated_lit_fraction``: the lit pixels at
  full scale (``usability`` in meta.json; for datasets written before it, computed here from
  ``raw{i}.png`` and ``mask{i}lit.png``);
* ``output_median_lit_level`` and ``output_saturated_lit_fraction``: the same over the delivered
  8-bit image ``im{i}.png`` (the median channel value as a fraction of 255; the lit pixels that
  read 255 in any channel, which the ISP's white balance and CCM can clip before the sensor does;
  ``isp.usability`` in meta.json, else computed here from ``im{i}.png``);
* ``ppn_valid_lit_fraction``: the PPN-valid pixels among the lit ones (``ppn.valid_fraction_lit``;
  the frame's ``valid_fraction`` for older datasets, marked so).

Dataset level: a histogram of each over the samples, and warnings that name the dark samples
(median lit level below ``dark_level``), the saturated ones (more than ``max_saturated`` of the lit
pixels at full scale in the raw frame or clipped in the 8-bit image) and those exposed for less
than one colour cycle.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from synth.dataset.disparity_stats import sample_folders

#: A sample whose median lit pixel is below this fraction of full scale is reported as dark.
DARK_LEVEL = 0.1
#: A sample with more than this fraction of its lit pixels at full scale is reported as saturated.
MAX_SATURATED = 0.02
#: Bins of the dataset-level histograms.
USABILITY_BINS = 10

#: key -> (unit, histogram range or None for the data's range)
USABILITY_KEYS: dict[str, tuple[str, tuple[float, float] | None]] = {
    "exposure_ms": ("ms", None),
    "median_lit_level": ("of full scale", (0.0, 1.0)),
    "saturated_lit_fraction": ("of lit px", None),
    "output_median_lit_level": ("of 255", (0.0, 1.0)),
    "output_saturated_lit_fraction": ("of lit px", None),
    "ppn_valid_lit_fraction": ("of lit px", (0.0, 1.0)),
    "projector_led_scale": ("LED current", None),
    "primary_gain_spread": ("max/min gain", None),
}


def _from_files(folder: Path, i: int, sensor: dict[str, Any]) -> dict[str, Any] | None:
    from synth.camera.config import SensorConfig
    from synth.camera.sensor import raw_usability
    from synth.io import read_png

    raw_p, lit_p = folder / f"raw{i}.png", folder / f"mask{i}lit.png"
    if not (raw_p.is_file() and lit_p.is_file() and isinstance(sensor.get("config"), dict)):
        return None
    cfg = SensorConfig.model_validate(sensor["config"])
    raw, lit = read_png(raw_p), read_png(lit_p) > 127
    return raw_usability(raw, cfg, lit if lit.shape == raw.shape else None)


def _output_from_files(folder: Path, i: int) -> dict[str, Any] | None:
    from synth.camera.isp import image_usability
    from synth.io import read_png

    im_p, lit_p = folder / f"im{i}.png", folder / f"mask{i}lit.png"
    if not (im_p.is_file() and lit_p.is_file()):
        return None
    return image_usability(read_png(im_p), read_png(lit_p) > 127)


def camera_usability(folder: Path, meta: dict[str, Any], i: int) -> dict[str, Any]:
    """The usability record of camera ``i`` of one sample (see the module docstring)."""
    cam = meta.get("cameras", [{}, {}])[i] if len(meta.get("cameras", [])) > i else {}
    sensor, ppn = cam.get("sensor", {}), cam.get("ppn", {})
    use = sensor.get("usability") or _from_files(folder, i, sensor) or {}
    out = (cam.get("isp") or {}).get("usability") or _output_from_files(folder, i) or {}
    gains = sensor.get("projector_primary_gains") or [1.0, 1.0, 1.0]
    cycle = sensor.get("colour_cycle")
    if cycle is None and "exposure_s_used" in sensor:
        seq = (meta.get("config", {}).get("rig", {}).get("projector", {}).get("sequence") or {})
        if seq.get("model", "continuous") != "continuous":
            c_s = 1.0 / (float(seq.get("frame_rate_hz", 60.0)) * int(seq.get("cycles_per_frame", 4)))
            cycle = {"cycle_s": c_s, "cycles": sensor["exposure_s_used"] / c_s,
                     "below_one_cycle": sensor["exposure_s_used"] < c_s * (1 - 1e-9)}
    ppn_lit = ppn.get("valid_fraction_lit")
    g = np.asarray(gains, np.float64)
    return {
        "exposure_ms": 1e3 * float(sensor["exposure_s_used"]) if "exposure_s_used" in sensor else None,
        "median_lit_level": use.get("median_level"),
        "saturated_lit_fraction": use.get("saturated_fraction"),
        "level_region": use.get("region"),
        "output_median_lit_level": out.get("median_level"),
        "output_saturated_lit_fraction": out.get("saturated_fraction"),
        "ppn_valid_lit_fraction": ppn_lit if ppn_lit is not None else ppn.get("valid_fraction"),
        "ppn_valid_region": "lit" if ppn_lit is not None else "frame",
        "projector_led_scale": float(sensor.get("projector_led_scale", 1.0)),
        "gain_factor": float((sensor.get("auto_exposure") or {}).get("gain_factor", 1.0)),
        "primary_gains": [float(x) for x in g],
        "primary_gain_spread": float(g.max() / g.min()) if g.min() > 0 else None,
        "colour_cycles": None if cycle is None else float(cycle["cycles"]),
        "below_one_cycle": bool(cycle and cycle.get("below_one_cycle")),
    }


def _histogram(values: list[float], unit: str, span: tuple[float, float] | None, bins: int = USABILITY_BINS) -> dict[str, Any]:
    v = np.asarray([x for x in values if x is not None and math.isfinite(x)], np.float64)
    if v.size == 0:
        return {"unit": unit, "num": 0, "min": None, "median": None, "max": None, "edges": [], "counts": []}
    lo, hi = span if span is not None else (float(v.min()), float(v.max()))
    if hi - lo <= 1e-9 * max(1.0, abs(lo)):  # one value (to rounding): one bin
        return {"unit": unit, "num": int(v.size), "min": lo, "median": lo, "max": lo, "edges": [lo, lo],
                "counts": [int(v.size)]}
    counts, edges = np.histogram(np.clip(v, lo, hi), bins=bins, range=(lo, hi))
    return {"unit": unit, "num": int(v.size), "min": float(v.min()), "median": float(np.median(v)), "max": float(v.max()),
            "edges": [float(e) for e in edges], "counts": [int(c) for c in counts]}


def usability_statistics(root: str | Path, dark_level: float = DARK_LEVEL, max_saturated: float = MAX_SATURATED) -> dict[str, Any]:
    """Per-sample usability of both cameras, the dataset histograms (over samples x cameras) and
    the warnings."""
    from synth.io.text import read_json_mapping

    rows = []
    for folder in sample_folders(root):
        meta = read_json_mapping(folder / "meta.json", "sample meta.json")
        rows.append({"sample": folder.name, "cameras": [camera_usability(folder, meta, i) for i in (0, 1)]})
    flat = [c for r in rows for c in r["cameras"]]
    hist = {k: _histogram([c[k] for c in flat], unit, span) for k, (unit, span) in USABILITY_KEYS.items()}

    def names(pred) -> list[str]:
        return [f"{r['sample']}/cam{i}" for r in rows for i, c in enumerate(r["cameras"]) if pred(c)]

    dark = names(lambda c: c["median_lit_level"] is not None and c["median_lit_level"] < dark_level)
    sat = names(lambda c: max(c["saturated_lit_fraction"] or 0.0, c["output_saturated_lit_fraction"] or 0.0) > max_saturated)
    short = names(lambda c: c["below_one_cycle"])
    warnings = []
    if dark:
        warnings.append(f"{len(dark)} dark image(s), median lit pixel below {dark_level:g} of full scale: {', '.join(dark)}")
    if sat:
        warnings.append(f"{len(sat)} saturated image(s), more than {100 * max_saturated:g} % of the lit pixels at full "
                        f"scale in the raw frame or at 255 in the 8-bit image: {', '.join(sat)}")
    if short:
        warnings.append(f"{len(short)} image(s) exposed for less than one colour cycle of the projector (the DLP "
                        f"sequence unbalances the primaries): {', '.join(short)}")
    levels = [c["median_lit_level"] for c in flat if c["median_lit_level"] is not None]
    out_levels = [c["output_median_lit_level"] for c in flat if c["output_median_lit_level"] is not None]
    return {"samples": rows, "histograms": hist, "warnings": warnings,
            "thresholds": {"dark_level": dark_level, "max_saturated": max_saturated},
            "summary": {"images": len(flat),
                        "median_lit_level_ge_0p25": float(np.mean(np.asarray(levels) >= 0.25)) if levels else None,
                        "output_median_lit_level_ge_0p25": float(np.mean(np.asarray(out_levels) >= 0.25)) if out_levels else None,
                        "dark": len(dark), "saturated": len(sat), "below_one_cycle": len(short)}}


def format_usability(stats: dict[str, Any], width: int = 30) -> str:
    """Text: one line per sample and camera, then a histogram of each figure."""
    def f(x, fmt):
        return "-" if x is None else format(x, fmt)

    lines = ["usability (per sample and camera): exposure ms, LED current, gain, primaries' gains R/G/B, median lit "
             "level and saturated lit fraction (raw | 8-bit image), PPN-valid lit fraction"]
    for r in stats["samples"]:
        for i, c in enumerate(r["cameras"]):
            g = "/".join(f"{x:.3f}" for x in c["primary_gains"])
            flag = "  BELOW ONE CYCLE" if c["below_one_cycle"] else ""
            lines.append(f"  {r['sample']} cam{i}: {f(c['exposure_ms'], '7.3f')} ms  LED {c['projector_led_scale']:.3f}  "
                         f"gain {c['gain_factor']:.2f}  RGB {g}  median {f(c['median_lit_level'], '.3f')} | "
                         f"{f(c['output_median_lit_level'], '.3f')}  sat {f(c['saturated_lit_fraction'], '.4f')} | "
                         f"{f(c['output_saturated_lit_fraction'], '.4f')}  PPN {f(c['ppn_valid_lit_fraction'], '.3f')}"
                         f"{'' if c['ppn_valid_region'] == 'lit' else ' (frame)'}{flag}")
    for key, h in stats["histograms"].items():
        if not h["num"]:
            lines.append(f"{key}: no values")
            continue
        lines.append(f"{key} ({h['unit']}), {h['num']} images: min {h['min']:.4g}, median {h['median']:.4g}, max {h['max']:.4g}")
        peak = max(max(h["counts"]), 1)
        for lo, hi, n in zip(h["edges"][:-1], h["edges"][1:], h["counts"]):
            lines.append(f"  [{lo:9.4g}, {hi:9.4g}) {n:4d} {'#' * int(round(width * n / peak))}")
    return "\n".join(lines)
