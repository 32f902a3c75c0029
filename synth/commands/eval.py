"""``synth eval DATASET (--pred DIR | --method sgbm)``: EPE / D1 / bad-1/2 / KITTI D1 on a split."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "eval",
        help="score disparity predictions (PFM) or the SGBM baseline on a split",
        description=(
            "Metrics as IGEV's validate_sceneflow: EPE = mean |d_pred - d_gt| per image, averaged over "
            "images; D1 = % of pixels with error > 3 px (pooled); bad-1, bad-2; KITTI D1 (> 3 px and > 5 %). "
            "Reported for the masks all (finite GT), nocc, lit and nocc+lit. Predictions are looked up as "
            "PRED/samples/NNNNNN/disp0.pfm, then PRED/NNNNNN.pfm. Prints a table; writes the JSON result to "
            "--json (default with --pred: PRED/eval_<split>.json; with --method: only where --json says)."
        ),
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("dataset", type=Path, help="synth dataset root")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--pred", metavar="DIR", type=Path, help="folder of predicted disparity PFMs")
    src.add_argument("--method", choices=["sgbm"], help="run a baseline on the split instead")
    p.add_argument("--split", choices=["train", "val", "test"], default="val", help="split to score")
    p.add_argument("--input", choices=["rgb", "ppn"], default="rgb",
                   help="--method sgbm: match the ISP images or the PPN cos/sin channels")
    p.add_argument("--no-fill", action="store_true",
                   help="--method sgbm: keep rejected pixels as +inf (errors) instead of the KITTI-style scanline fill")
    p.add_argument("--max-disp", metavar="PX", type=float, default=None, help="count only GT < this (IGEV uses 192)")
    p.add_argument("--json", metavar="PATH", type=Path, default=None,
                   help="result file (default: PRED/eval_<split>.json with --pred; none with --method)")
    p.add_argument("--save-pred", metavar="DIR", type=Path, default=None,
                   help="--method sgbm: also write the predictions as DIR/NNNNNN.pfm")
    return p


def run(args: argparse.Namespace) -> int:
    import math

    from synth.errors import ConfigError
    from synth.io import read_pfm, write_pfm
    from synth.io.atomic import atomic_output_dir, atomic_output_files
    from synth.train.evaluate import (
        evaluate_split,
        format_table,
        prediction_path,
        sgbm_predictor,
    )

    if args.max_disp is not None and not (math.isfinite(args.max_disp) and args.max_disp > 0):
        raise ConfigError(f"--max-disp: must be a finite number > 0, got {args.max_disp}")
    if not args.dataset.is_dir():
        raise ConfigError(f"DATASET {args.dataset}: not a folder")
    if args.json is not None and args.json.is_dir():
        raise ConfigError(f"--json {args.json}: is a folder, expected a file name")
    if args.pred is not None:
        if not args.pred.is_dir():
            raise ConfigError(f"--pred {args.pred}: not a folder")
        def predict(folder):
            return read_pfm(prediction_path(args.pred, folder))
        out = args.json or args.pred / f"eval_{args.split}.json"
        method = {"pred": str(args.pred)}
        result = {**method, **evaluate_split(args.dataset, args.split, predict, max_disp=args.max_disp)}
    else:
        base = sgbm_predictor(args.input, fill=not args.no_fill)
        out = args.json
        method = {"method": "sgbm", "input": args.input, "fill": not args.no_fill}
        if args.save_pred is None:
            result = {**method, **evaluate_split(args.dataset, args.split, base, max_disp=args.max_disp)}
        else:  # the predictions appear together, when the whole split is scored
            with atomic_output_dir(args.save_pred, "--save-pred", merge=True) as tmp:
                def predict(folder: Path):
                    d = base(folder)
                    write_pfm(tmp / f"{folder.name}.pfm", d)
                    return d

                result = {**method, **evaluate_split(args.dataset, args.split, predict, max_disp=args.max_disp)}
    print(format_table(result))
    if out is None:
        print("(not saved: pass --json PATH to keep the result)")
        return 0
    with atomic_output_files("--json") as files:
        files.path(out).write_text(json.dumps(result, indent=2) + "\n", encoding="utf-8")
    print(f"wrote {out}")
    return 0
