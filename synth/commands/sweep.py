"""``synth sweep``: re-develop a dataset's stored linear passes over a grid of camera parameters."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

#: What ``synth`` prints after Ctrl-C (see :mod:`synth.cli`).
INTERRUPT_HINT = "the finished variant samples are kept; rerun with --resume to finish"

EPILOG = """\
keys: sensor.X (both cameras), sensor_right.X, isp.X, isp_right.X, ppn.X, ambient.level,
projector.gain, export.write_raw/write_ppn, or a full path such as camera.sensor.exposure_s.
Values are YAML, split at top-level commas: --set isp.wb_gains=[1,1,1],[2,1,1] is two values.
rig.*, pattern.*, scene.*, render.*, seed and the ambient illuminant need `synth generate`.

grid file (--grid): a YAML mapping of sweep keys to lists of values, plus optional
`mode: grid|random`, `random: K` and `seed: S`; see render_configs/sweep_*.yaml.

example:
  synth sweep out/ds --set sensor.crosstalk=0,0.05,0.1 --set ambient.level=0,0.5,1,2 \\
      --set isp.demosaic=bilinear,ea --out out/ds_sweep
"""


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "sweep",
        help="re-develop a dataset over sensor/ISP/PPN parameters without re-rendering",
        description=(
            "Render once, sweep many: for every variant (a grid of the --set/--grid values, or "
            "--random K seeded draws of it), run the sensor, ISP and PPN stages again over the "
            "linear passes (proj*.exr, amb*.exr) stored in every sample of DATASET, with the "
            "sample's own seeds. Each variant is a complete dataset in OUT/<name>/ (new images, "
            "GT symlinked, its own manifest and splits), bit-identical to what `synth generate` "
            "writes with the same parameters. Mitsuba is never called. OUT/sweep.json lists "
            "the variants and their parameters. Every variant config is validated first."
        ),
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("dataset", metavar="DATASET", type=Path, help="dataset folder written by `synth generate`")
    p.add_argument("--out", metavar="DIR", type=Path, required=True, help="sweep folder (one dataset per variant)")
    p.add_argument("--set", metavar="KEY=V1,V2,...", action="append", default=[], dest="axes",
                   help="a swept key and its values (repeatable; the grid is their product)")
    p.add_argument("--grid", metavar="YAML", type=Path, default=None, help="grid file (key -> list of values)")
    p.add_argument("--random", metavar="K", type=int, default=None,
                   help="K distinct random grid points instead of the full grid")
    p.add_argument("--seed", metavar="S", type=int, default=None, help="seed of --random (default 0)")
    p.add_argument("--copy-gt", action="store_true", help="copy the GT files instead of relative symlinks")
    p.add_argument("--workers", metavar="N", type=int, default=1, help="processes (each takes whole samples)")
    p.add_argument("--resume", action="store_true", help="finish an interrupted sweep in DIR (same plan)")
    p.add_argument("--max-variants", metavar="N", type=int, default=None,
                   help="run a plan of up to N variants (default: refuse more than 1000; each variant is a dataset "
                        "folder)")
    p.add_argument("--dry-run", action="store_true",
                   help="validate every variant and the output folder, print the plan; write nothing")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def run(args: argparse.Namespace) -> int:
    from synth.dataset.sweep import (
        MAX_VARIANTS,
        sweep_record,
        check_grid_size,
        check_sweep_output,
        load_grid,
        make_plan,
        open_source,
        parse_axis,
        plan_variants,
        sweep_dataset,
    )
    from synth.errors import ConfigError

    axes, settings = ([], {})
    if args.grid is not None:
        axes, settings = load_grid(args.grid)
    for text in args.axes:
        axis = parse_axis(text)
        axes = [a for a in axes if a.key != axis.key] + [axis]
    plan = make_plan(axes, num_random=args.random, seed=args.seed, settings=settings)
    if args.max_variants is not None and args.max_variants < 1:
        raise ConfigError(f"--max-variants must be >= 1, got {args.max_variants}")
    max_variants = MAX_VARIANTS if args.max_variants is None else args.max_variants
    check_grid_size(plan, max_variants)  # before any variant config is built
    source = open_source(args.dataset, verify=True)  # every source sample checked before anything is written
    variants = plan_variants(source.config, plan)
    check_sweep_output(args.out, sweep_record(source, plan, variants), args.resume, source.root)
    mode = f"random {plan.num_random} of {plan.grid_size}" if plan.mode == "random" else "grid"
    print(f"plan: {len(variants)} variants ({mode}: " + " x ".join(f"{a.key}[{len(a.values)}]" for a in plan.axes)
          + f") x {len(source.samples)} samples of {args.dataset} -> {args.out}")
    if args.dry_run:
        for v in variants:
            print(f"  {v.name}: " + ", ".join(f"{k}={val!r}" for k, val in v.parameters.items()))
        return 0
    summary = sweep_dataset(args.dataset, args.out, plan, copy_gt=args.copy_gt, resume=args.resume,
                            workers=args.workers, progress=not args.no_progress, source=source,
                            max_variants=max_variants)
    print(summary)
    return 0
