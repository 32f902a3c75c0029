"""``synth stats DATASET``: scene distributions (shapes, materials, ambient light), the
disparity and depth histograms of a dataset's ground truth, with a warning when the disparity
exceeds what common stereo networks search, and the images' usability (exposure, median lit level,
saturation, PPN-valid fraction, the primaries' gains; :mod:`synth.dataset.usability_stats`), with
a warning naming the dark, saturated or under-one-colour-cycle samples."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    from synth.dataset.disparity_stats import COMMON_NETWORK_MAX_DISP_PX

    p = subparsers.add_parser(
        "stats",
        help="scene statistics and GT disparity/depth histograms of a dataset (warns beyond a network's range)",
        description="Read every sample's scene.yaml of DATASET and print the distributions of shape kinds, "
        "materials (kind, reflectance source, albedo class, metal, texture) and ambient light (illuminant, "
        "setup, ambient/projector ratio); then the histograms of the left GT disparity (px) and depth (m) over "
        "all finite pixels. When the disparity exceeds --network-max-disp (IGEV-Stereo and RAFT-Stereo: 192 px), "
        "a warning names the remedies: `synth export --scale` or the network's max-disparity setting. Then the "
        "images' usability per sample and camera (exposure, LED current, gain, the primaries' gains, median lit "
        "level, saturated lit fraction, PPN-valid lit fraction), their histograms, and a warning naming the dark "
        "(--dark-level) and saturated (--max-saturated) samples and those exposed under one colour cycle.",
    )
    p.add_argument("dataset", type=Path, help="dataset folder (with samples/NNNNNN/), a sweep variant included")
    p.add_argument("--json", action="store_true", help="print JSON instead of text")
    p.add_argument("--out", metavar="DIR", type=Path, default=None,
                   help="also write DIR/stats.json, DIR/disparity_histogram.png and DIR/depth_histogram.png (DIR: new, "
                        "empty, or an earlier `synth stats` output, replaced whole)")
    p.add_argument("--network-max-disp", metavar="PX", type=float, default=float(COMMON_NETWORK_MAX_DISP_PX),
                   help="the disparity search range to warn against, px")
    p.add_argument("--dark-level", metavar="F", type=float, default=None,
                   help="warn about images whose median lit pixel is below F of full scale (default 0.1)")
    p.add_argument("--max-saturated", metavar="F", type=float, default=None,
                   help="warn about images with more than F of the lit pixels at full scale (default 0.02)")
    return p


def check_dataset_records(root: Path) -> None:
    """A dataset's own records must be sound before its statistics mean anything: a
    ``dataset.json`` that does not parse, or a manifest listing samples that are missing, is
    refused (a folder of sample folders without them is read as it is)."""
    from synth.dataset.verify import require_listed_samples
    from synth.io.text import read_json_mapping, require_key

    ds = root / "dataset.json"
    if ds.exists() or ds.is_symlink():
        require_key(read_json_mapping(ds, "synth dataset.json"), ds, "config")
    require_listed_samples(root, "stats")


def run(args: argparse.Namespace) -> int:
    import math

    from synth.dataset.disparity_stats import disparity_warning, format_histogram, gt_histograms, histogram_png
    from synth.errors import ConfigError
    from synth.scene.stats import dataset_scene_specs, format_statistics, scene_statistics

    if not args.dataset.is_dir():
        raise ConfigError(f"dataset {str(args.dataset)!r} is not a folder")
    if not (math.isfinite(args.network_max_disp) and args.network_max_disp > 0):
        raise ConfigError(f"--network-max-disp: must be a finite number > 0, got {args.network_max_disp}")
    if args.out is not None and args.out.exists() and not args.out.is_dir():
        raise ConfigError(f"--out {args.out}: exists and is a file, expected a folder")
    if args.out is not None:
        from synth.io.outputs import check_output_place

        check_output_place(args.out, [("DATASET", args.dataset)])
    from synth.dataset.usability_stats import DARK_LEVEL, MAX_SATURATED, format_usability, usability_statistics

    dark = DARK_LEVEL if args.dark_level is None else args.dark_level
    max_sat = MAX_SATURATED if args.max_saturated is None else args.max_saturated
    for name, v in (("--dark-level", dark), ("--max-saturated", max_sat)):
        if not (math.isfinite(v) and 0 <= v <= 1):
            raise ConfigError(f"{name}: must be a number in [0, 1], got {v}")
    check_dataset_records(args.dataset)
    specs = dataset_scene_specs(args.dataset)
    if not specs:
        raise ConfigError(f"no samples/*/scene.yaml in {str(args.dataset)!r}")
    stats = scene_statistics(specs)
    hist = gt_histograms(args.dataset, args.network_max_disp)
    stats["ground_truth"] = hist
    warning = disparity_warning(hist, args.network_max_disp)
    stats["usability"] = usability_statistics(args.dataset, dark, max_sat)
    warnings = ([warning] if warning else []) + stats["usability"]["warnings"]
    stats["warnings"] = warnings
    if args.json:
        from synth.io.text import json_text

        print(json_text(stats), end="")
    else:
        print(format_statistics({k: v for k, v in stats.items() if k not in ("ground_truth", "warnings", "usability")}))
        print("")
        print(format_histogram(hist["disparity_px"], f"disparity (left GT, {hist['num_samples']} samples)",
                               marker=args.network_max_disp))
        print(format_histogram(hist["depth_m"], "depth (left GT, Z)", fmt=".3f"))
        print("")
        print(format_usability(stats["usability"]))
    if args.out is not None:
        from synth.io import write_png_u8
        from synth.io.atomic import atomic_output_dir

        from synth.io.text import write_json

        with atomic_output_dir(args.out, "--out", command="stats") as tmp:  # replaces only an earlier stats output
            write_json(tmp / "stats.json", stats)
            write_png_u8(tmp / "disparity_histogram.png",
                         histogram_png(hist["disparity_px"], "disparity, left GT (px)", marker=args.network_max_disp))
            write_png_u8(tmp / "depth_histogram.png", histogram_png(hist["depth_m"], "depth, left GT (m)"))
        if not args.json:  # stdout stays one JSON document with --json
            print(f"wrote {args.out / 'stats.json'}, disparity_histogram.png, depth_histogram.png")
    for w in warnings:
        print(f"synth stats: warning: {w}", file=sys.stderr)
    return 0
