"""``synth stats DATASET``: material, shape and ambient distributions of a dataset's scenes."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "stats",
        help="print the scene statistics of a dataset (shapes, materials, ambient light)",
        description="Read every sample's scene.yaml of DATASET and print the distributions of shape kinds, "
        "materials (kind, reflectance source, albedo class, metal, texture) and ambient light (illuminant, "
        "setup, ambient/projector ratio).",
    )
    p.add_argument("dataset", type=Path, help="dataset folder (with samples/NNNNNN/scene.yaml)")
    p.add_argument("--json", action="store_true", help="print JSON instead of text")
    return p


def run(args: argparse.Namespace) -> int:
    from synth.errors import ConfigError
    from synth.scene.stats import dataset_scene_specs, format_statistics, scene_statistics

    if not args.dataset.is_dir():
        raise ConfigError(f"dataset {str(args.dataset)!r} is not a folder")
    specs = dataset_scene_specs(args.dataset)
    if not specs:
        raise ConfigError(f"no samples/*/scene.yaml in {str(args.dataset)!r}")
    stats = scene_statistics(specs)
    print(json.dumps(stats, indent=2) if args.json else format_statistics(stats))
    return 0
