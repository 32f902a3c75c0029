"""``synth generate``: N samples from a config into a dataset folder (resumable, parallel).

Exit codes: 0 every sample written; 1 a sample failed (see ``DIR/errors/``) or the output could
not be written; 2 bad input (config, arguments, a run too large for this machine's memory).
See :mod:`synth.dataset.executors` for ``--executor``/``--workers`` and cluster output."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

#: What ``synth`` prints after Ctrl-C (see :mod:`synth.cli`).
INTERRUPT_HINT = "complete samples are kept; rerun with --resume to finish"


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "generate",
        help="render N stereo samples with exact ground truth into a dataset folder",
        description=(
            "Sample N scenes from the config's seed, render the projector and ambient passes of "
            "both cameras spectrally with Mitsuba 3, check the ground truth of every sample, "
            "simulate the sensor and ISP, and write Middlebury-2014-style sample folders, a "
            "manifest and 6:2:2 split lists. The config is validated before anything renders."
        ),
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("--config", metavar="YAML", type=Path, default=None,
                   help="config file (default: with --resume the dataset's own DIR/config.yaml, else the built-in "
                        "defaults, which equal render_configs/default.yaml)")
    p.add_argument("--num", metavar="N", type=int, required=True, help="number of samples (indices 0..N-1)")
    p.add_argument("--out", metavar="DIR", type=Path, required=True, help="dataset folder")
    p.add_argument("--seed", metavar="S", type=int, default=None, help="dataset seed (overrides the config's)")
    p.add_argument("--resume", action="store_true",
                   help="finish an interrupted dataset in DIR with its own config.yaml (or the same --config)")
    p.add_argument("--set", metavar="KEY=VALUE", action="append", default=[], dest="overrides",
                   help="override a config value, e.g. --set render.ambient_spp=64 (repeatable)")
    p.add_argument("--set-file", metavar="YAML", type=Path, action="append", default=[], dest="set_files",
                   help="a config overlay (nested sections or dotted keys, e.g. synth fit's fitted.yaml) merged over "
                        "the config before --set (repeatable)")
    p.add_argument("--dry-run", action="store_true", help="validate the config and print the plan; render nothing")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    from synth.dataset.executors import EXECUTORS, available_cores

    p.add_argument("--executor", metavar="NAME", default="local",
                   help=f"where samples render: {', '.join(sorted(EXECUTORS))} (see synth.dataset.executors)")
    p.add_argument("--workers", metavar="N", type=int, default=None,
                   help=f"parallel workers (default: the cores, here {available_cores()}); 1 = in this process")
    p.add_argument("--address", metavar="ADDR", default=None,
                   help="--executor ray: cluster to join ('auto', 'ray://host:10001'); default: start a local Ray")
    p.add_argument("--retries", metavar="N", type=int, default=2,
                   help="retries of a failed sample before it is recorded in DIR/errors/ (a failed GT check "
                   "is deterministic and not retried)")
    return p


def run(args: argparse.Namespace) -> int:
    from synth.config import load_config
    from synth.errors import ConfigError
    from synth.dataset.executors import EXECUTORS, ExecutorOptions, available_cores
    from synth.limits import check_disk, check_memory, estimate_disk, estimate_memory

    overrides = list(args.overrides)
    if args.seed is not None:
        overrides.append(f"seed={args.seed}")
    config_path = args.config
    if config_path is None and args.resume and (args.out / "config.yaml").is_file():
        config_path = args.out / "config.yaml"  # the dataset's own config: what --resume must reproduce
        print(f"config: {config_path} (the dataset's own; --config overrides it)")
    cfg = load_config(config_path, overrides, args.set_files)
    if args.num < 0:
        raise ConfigError(f"--num must be >= 0, got {args.num}")
    EXECUTORS.get_method(args.executor, key="--executor")
    workers = available_cores() if args.workers is None else args.workers
    if workers < 1:
        raise ConfigError(f"--workers must be >= 1, got {workers}")
    if args.retries < 0:
        raise ConfigError(f"--retries must be >= 0, got {args.retries}")
    from synth.dataset.writer import ndisp_for
    from synth.pipeline import GenerationContext

    from synth.dataset.writer import check_output
    from synth.render.backend import check_forced_variant

    check_forced_variant()  # a bad SYNTH_VARIANT is refused before anything, --dry-run included
    done = check_output(args.out, cfg, args.resume)  # what the run would refuse, refused now
    ctx = GenerationContext.build(cfg)
    rig = ctx.rig
    d_lo, d_hi = rig.disparity_range_px(*cfg.scene.z_range_m)
    memory = estimate_memory(cfg, rig, min(workers, max(1, args.num)))
    disk = estimate_disk(cfg, rig, max(0, args.num - done), args.out, new_dataset=not args.resume)
    plan = (
        f"plan: {args.num} samples -> {args.out}  ({rig.left.width_px}x{rig.left.height_px} px, "
        f"fx={rig.left.fx_px:.2f} px, baseline {rig.baseline_m * 1000:.1f} mm, disparity {d_lo:.1f}-{d_hi:.1f} px "
        f"over z {cfg.scene.z_range_m[0]}-{cfg.scene.z_range_m[1]} m, ndisp {ndisp_for(cfg, rig)}; "
        f"spp projector {cfg.render.projector_spp} / ambient {cfg.render.ambient_spp}; PPN decoder {cfg.ppn.decoder}; "
        f"executor {args.executor}, {workers} worker(s); {memory.describe()}; {disk.describe()})"
    )
    print(plan)
    check_memory(memory)
    check_disk(disk)
    if done:
        print(f"resume: {done} complete samples in {args.out}; {max(0, args.num - done)} to render")
    if args.dry_run:
        return 0
    options = ExecutorOptions(workers=workers, retries=args.retries, address=args.address)
    from synth.dataset.generate import generate_dataset
    from synth.dataset.writer import DatasetError, os_error_message

    try:
        summary = generate_dataset(ctx, args.out, args.num, resume=args.resume, progress=not args.no_progress,
                                   executor=args.executor, options=options)
    except OSError as exc:
        raise DatasetError(os_error_message(exc, "write", args.out)) from None
    if not summary.ok:
        print(summary.failure_text(), file=sys.stderr)
    print(summary.summary_line())
    return 0 if summary.ok else 1
