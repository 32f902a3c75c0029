"""``synth pointcloud SAMPLE --out x.ply [--pred pred.pfm]``: disparity -> coloured PLY + depth map."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "pointcloud",
        help="convert a sample's GT (or a predicted) disparity into a coloured PLY point cloud",
        description=(
            "Z = fx*B/(d + doffs), X = (u - cx)*Z/fx, Y = (v - cy)*Z/fy from the sample's calib.txt "
            "(rig frame, OpenCV axes, metres). Writes a binary little-endian PLY (vertex: x y z float, red "
            "green blue uchar; colours from im0.png) and, beside it, <stem>_depth_error.png (|Z_pred - Z_gt|, "
            "with --pred) or <stem>_depth.png (GT only), each with its colour scale drawn under the image and in "
            "a .png.json sidecar. The error scale ends at a robust top (median + 4 robust sigma, at most the 99th "
            "percentile): larger errors show saturated. The output must lie outside the sample's dataset, and a "
            "file of that name is replaced only when an earlier `synth pointcloud` wrote it."
        ),
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("sample", type=Path, help="sample folder (holds calib.txt, disp0.pfm, im0.png)")
    p.add_argument("--out", metavar="PLY", type=Path, required=True, help="output .ply")
    p.add_argument("--pred", metavar="PFM", type=Path, default=None, help="predicted left disparity (default: GT)")
    p.add_argument("--masks", default="all", help="keep only pixels passing these GT masks, e.g. nocc+lit")
    p.add_argument("--error-max-mm", type=float, default=None,
                   help="top of the error colour scale in mm (default: median + 4 robust sigma of the errors, at "
                        "most their 99th percentile)")
    return p


def run(args: argparse.Namespace) -> int:
    import math

    import numpy as np

    from synth.errors import ConfigError
    from synth.io import read_calib, read_pfm, read_png
    from synth.io.atomic import atomic_output_files
    from synth.io.outputs import check_file_output, check_output_place
    from synth.train.pointcloud import (
        colormap_png,
        disparity_to_depth,
        disparity_to_points,
        is_synth_colormap,
        is_synth_ply,
        robust_upper,
        write_ply,
    )
    from synth.train.samples import load_ground_truth, parse_masks

    s: Path = args.sample
    if not s.is_dir():
        raise ConfigError(f"SAMPLE {s}: not a folder (expected a sample folder holding calib.txt, disp0.pfm, im0.png)")
    if not (s / "calib.txt").exists():
        raise ConfigError(f"{s}: no calib.txt (is it a sample folder?)")
    if args.error_max_mm is not None and not (math.isfinite(args.error_max_mm) and args.error_max_mm > 0):
        raise ConfigError(f"--error-max-mm: must be a finite number > 0, got {args.error_max_mm}")
    if args.out.is_dir():
        raise ConfigError(f"--out {args.out}: is a folder, expected a .ply file name")
    stem = args.out.with_suffix("")
    png = Path(f"{stem}_depth.png") if args.pred is None else Path(f"{stem}_depth_error.png")

    def check_outputs() -> None:  # never over the sample's files or the user's
        for path in (args.out, png, Path(f"{png}.json")):
            check_output_place(path, [("SAMPLE", s), ("--pred", args.pred)])
        check_file_output(args.out, "--out", is_synth_ply, "pointcloud")
        check_file_output(png, "--out", is_synth_colormap, "pointcloud")
        check_file_output(Path(f"{png}.json"), "--out", is_synth_colormap, "pointcloud")

    calib = read_calib(s / "calib.txt")
    masks = parse_masks(args.masks)
    gt = load_ground_truth(s, 0, masks)
    disp = gt.disparity_px if args.pred is None else read_pfm(args.pred)
    check_outputs()
    if disp.ndim != 2 or disp.shape != gt.disparity_px.shape:
        raise ConfigError(f"--pred {args.pred}: shape {disp.shape} differs from the GT {gt.disparity_px.shape}")
    keep = gt.valid if (args.pred is None or masks != ("finite",)) else None
    xyz, used = disparity_to_points(disp, calib, keep)
    if len(xyz) == 0:
        what = "GT disparity" if args.pred is None else f"prediction {args.pred}"
        raise ConfigError(f"{s}: the {what} has no finite value" + (f" inside the masks {args.masks}" if masks != ("finite",)
                          else "") + "; there is no point to write")
    im0 = read_png(s / "im0.png")
    if im0.shape[:2] != disp.shape:
        raise ConfigError(f"{s / 'im0.png'}: {im0.shape[1]}x{im0.shape[0]} px, the disparity is {disp.shape[1]}x{disp.shape[0]}")
    rgb = (im0 if im0.ndim == 3 else np.repeat(im0[..., None], 3, axis=2))[..., :3][used]
    z_gt = disparity_to_depth(gt.disparity_px, calib)
    z_gt[~gt.valid] = np.inf
    if args.pred is None:
        finite = z_gt[np.isfinite(z_gt)]
        lo, hi = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
        image, what, unit = z_gt, "GT depth Z", "m"
    else:
        z_pred = disparity_to_depth(disp, calib)
        ok = np.isfinite(z_pred) & np.isfinite(z_gt)
        err_mm = np.full(z_gt.shape, np.inf)
        err_mm[ok] = np.abs(z_pred[ok] - z_gt[ok]) * 1000.0
        hi = args.error_max_mm if args.error_max_mm is not None else robust_upper(err_mm[ok])
        lo, image, what, unit = 0.0, err_mm, "|Z_pred - Z_gt|", "mm"
    with atomic_output_files("--out") as files:  # the PLY, the image and its legend appear together
        write_ply(files.path(args.out), xyz, rgb)
        side = colormap_png(files.path(png), image, lo, hi, what, unit,
                            sidecar_path=files.path(Path(f"{png}.json")), image_name=png.name)
    sat = f", {100 * side['saturated_fraction']:.1f} % of pixels beyond it" if side["saturated_fraction"] else ""
    print(f"wrote {args.out} ({len(xyz)} points) and {png} (scale {side['vmin']:.4g}..{side['vmax']:.4g} {side['unit']}"
          f"{sat}; legend under the image and in {png.name}.json)")
    return 0
