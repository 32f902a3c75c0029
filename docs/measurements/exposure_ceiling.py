"""Issue 20.3's exposure figures: what set each sample's exposure, and where its light is.

Per sample (left camera): the exposure, gain and metered exposure the auto exposure chose, the
usability figures of the raw frame and of the 8-bit image (median lit level, lit pixels at full
scale / at 255), the spread of the lit raw signal (its 98th and 99th percentiles over its median:
the best median any single exposure can give with 2 % / 1 % of the lit pixels saturated is the
inverse), and the depth of the lit pixels: their median, the median of the brightest 2 %, and the
fraction beyond ``--far`` m (the back wall).

Reproduce (the figures of the closing note, 20 samples of ``default.yaml`` seed 7)::

    synth generate --config render_configs/default.yaml --num 20 --seed 7 --out /tmp/exp/ds7
    synth sweep /tmp/exp/ds7 --out /tmp/exp/sw --set sensor.auto_exposure_highlight=raw,output
    PYTHONPATH=. python docs/measurements/exposure_ceiling.py /tmp/exp/sw/v000 /tmp/exp/sw/v001
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from synth.dataset.disparity_stats import sample_folders
from synth.io import read_png
from synth.io.exr import read_exr


def _native(a: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    b = shape[0] // a.shape[0]
    return np.repeat(np.repeat(a, b, 0), b, 1) if b > 1 else a


def sample_row(folder: Path, far_m: float) -> dict:
    meta = json.loads((folder / "meta.json").read_text())
    cam = meta["cameras"][0]
    s, ae = cam["sensor"], cam["sensor"].get("auto_exposure", {})
    raw = read_png(folder / "raw0.png").astype(np.float64)
    lit = read_png(folder / "mask0lit.png") > 127
    depth = read_exr(folder / "depth0.exr")
    z = np.asarray(depth[next(iter(depth))] if isinstance(depth, dict) else depth, np.float64).squeeze()
    v, zl = raw[_native(lit, raw.shape)], _native(z, raw.shape)[_native(lit, raw.shape)]
    black = s["config"]["black_level_dn"]
    v = v - black
    p50, p98, p99 = np.percentile(v, [50, 98, 99])
    top = v >= p98
    out = (cam.get("isp") or {}).get("usability") or {}
    return {"sample": folder.name, "exposure_ms": 1e3 * s["exposure_s_used"], "gain": ae.get("gain_factor"),
            "metered_ms": None if ae.get("metered_exposure_s") is None else 1e3 * ae["metered_exposure_s"],
            "raw_median": s["usability"]["median_level"], "raw_saturated": s["usability"]["saturated_fraction"],
            "u8_median": out.get("median_level"), "u8_at_255": out.get("saturated_fraction"),
            "p98_over_p50": p98 / p50, "p99_over_p50": p99 / p50, "median_z_m": float(np.median(zl)),
            "top2_median_z_m": float(np.median(zl[top])), "lit_beyond_far": float(np.mean(zl >= far_m))}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("datasets", nargs="+", type=Path)
    ap.add_argument("--far", type=float, default=1.2, help="depth from which a lit pixel counts as the back wall, m")
    args = ap.parse_args()
    for ds in args.datasets:
        rows = [sample_row(f, args.far) for f in sample_folders(ds)]
        print(f"{ds}:")
        keys = list(rows[0])
        print("  " + " ".join(f"{k:>15}" for k in keys))
        for r in rows:
            print("  " + " ".join(f"{r[k]:>15.4g}" if isinstance(r[k], float) else f"{str(r[k]):>15}" for k in keys))
        u8 = np.array([r["u8_median"] for r in rows], float)
        clip = np.array([r["u8_at_255"] for r in rows], float)
        print(f"  8-bit median lit >= 0.25: {int(np.sum(u8 >= 0.25))}/{len(rows)}; 8-bit lit at 255 <= 2 %: "
              f"{int(np.sum(clip <= 0.02))}/{len(rows)} (range {np.nanmin(clip):.4f}-{np.nanmax(clip):.4f}); "
              f"8-bit median {np.nanmin(u8):.3f}-{np.nanmax(u8):.3f}")


if __name__ == "__main__":
    main()
