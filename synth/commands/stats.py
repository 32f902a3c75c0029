"""``synth stats DATASET``: scene distributions (shapes, materials, ambient light) and the
disparity and depth histograms of a dataset's ground truth, with a warning when the disparity
exceeds what common stereo networks search."""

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
        "a warning names the remedies: `synth export --scale` or the network's max-disparity setting.",
    )
    p.add_argument("dataset", type=Path, help="dataset folder (with samples/NNNNNN/), a sweep variant included")
    p.add_argument("--json", action="store_true", help="print JSON instead of text")
    p.add_argument("--out", metavar="DIR", type=Path, default=None,
                   help="also write DIR/stats.json, DIR/disparity_histogram.png and DIR/depth_histogram.png (DIR: new, "
                        "empty, or an earlier `synth stats` output, replaced whole)")
    p.add_argument("--network-max-disp", metavar="PX", type=float, default=float(COMMON_NETWORK_MAX_DISP_PX),
                   help="the disparity search range to warn against, px")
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
    check_dataset_records(args.dataset)
    specs = dataset_scene_specs(args.dataset)
    if not specs:
        raise ConfigError(f"no samples/*/scene.yaml in {str(args.dataset)!r}")
    stats = scene_statistics(specs)
    hist = gt_histograms(args.dataset, args.network_max_disp)
    stats["ground_truth"] = hist
    warning = disparity_warning(hist, args.network_max_disp)
    stats["warnings"] = [warning] if warning else []
    if args.json:
        from synth.io.text import json_text

        print(json_text(stats), end="")
    else:
        print(format_statistics({k: v for k, v in stats.items() if k not in ("ground_truth", "warnings")}))
        print("")
        print(format_histogram(hist["disparity_px"], f"disparity (left GT, {hist['num_samples']} samples)",
                               marker=args.network_max_disp))
        print(format_histogram(hist["depth_m"], "depth (left GT, Z)", fmt=".3f"))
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
    if warning:
        print(f"synth stats: warning: {warning}", file=sys.stderr)
    return 0
