"""``synth export DATASET --layout sceneflow --out DIR``: a tree RAFT-Stereo / IGEV read as is."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "export",
        help="export a dataset in another layout (sceneflow: FlyingThings3D-shaped, for RAFT-Stereo / IGEV)",
        description=(
            "Write DIR/FlyingThings3D/{frames_finalpass,frames_cleanpass,disparity}/{TRAIN,TEST}/A/<sample>/"
            "{left,right}/0000.{png,pfm} as relative symlinks (or copies). TRAIN = the train split, "
            "TEST = val + test. IGEV's root is DIR/FlyingThings3D, RAFT-Stereo's root is DIR. "
            "See synth.train.export for the exact globs. Every source file is checked first and the tree "
            "appears whole or not at all; an earlier export of the same dataset is replaced. --out must not be "
            "DATASET, inside it or above it, and a folder that holds no earlier export is never replaced."
        ),
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("dataset", type=Path, help="synth dataset root (holds splits/ and samples/)")
    p.add_argument("--layout", choices=["sceneflow"], default="sceneflow", help="target layout")
    p.add_argument("--out", metavar="DIR", type=Path, required=True, help="output folder")
    p.add_argument("--image", choices=["rgb", "ppn"], default="rgb",
                   help="what goes into frames_*: the ISP image (im*.png) or the PPN encoding (ppn*.png)")
    p.add_argument("--copy", action="store_true", help="copy files instead of relative symlinks")
    p.add_argument("--scale", metavar="S", type=float, default=1.0,
                   help="resize by S in (0, 1]: images area-averaged, disparity x the width ratio (exact: disparity "
                        "scales with the width), e.g. to bring the data's disparity under a network's 192 px; a view "
                        "must keep at least 16 px a side")
    p.add_argument("--crop", metavar=("H", "W"), type=int, nargs=2, default=None,
                   help="centred crop in pixels after --scale (disparity is unchanged by a crop)")
    p.add_argument("--force", action="store_true",
                   help="replace an earlier export of another dataset in --out (an earlier export of the same "
                        "dataset is always replaced; a folder that holds no export never is)")
    return p


def run(args: argparse.Namespace) -> int:
    from synth.train.export import export_sceneflow

    rec = export_sceneflow(args.dataset, args.out, image=args.image, copy=args.copy, scale=args.scale,
                           crop_hw=None if args.crop is None else tuple(args.crop), force=args.force)
    size = "" if rec["scale"] == 1.0 and rec["crop_hw"] is None else f", scale {rec['scale']:g}, crop {rec['crop_hw']}"
    print(f"wrote {args.out}: TRAIN {rec['counts']['TRAIN']}, TEST {rec['counts']['TEST']} pairs ({rec['files']}, "
          f"image {rec['image']}{size}); IGEV root {rec['igev_root']}, RAFT-Stereo root {rec['raft_stereo_root']}")
    return 0
