"""``synth generate``: N samples from a config into a dataset folder (resumable, parallel).

Exit codes: 0 every sample written; 1 a sample failed (see ``DIR/errors/``) or the output could
not be written; 2 bad input (config, arguments, a run too large for this machine's memory).
See :mod:`synth.dataset.executors` for ``--executor``/``--workers`` and cluster output."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from synth.config import load_config
from synth.errors import SynthError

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
                   help="retries of a failed sample before it is recorded in DIR/errors/")
    return p


def run(args: argparse.Namespace) -> int:
    from synth.errors import ConfigError
    from synth.dataset.executors import EXECUTORS, ExecutorOptions, available_cores
    from synth.limits import check_memory, estimate_memory

    overrides = list(args.overrides)
    if args.seed is not None:
        overrides.append(f"seed={args.seed}")
    config_path = args.config
    if config_path is None and args.resume and (args.out / "config.yaml").is_file():
        config_path = args.out / "config.yaml"  # the dataset's own config: what --resume must reproduce
        print(f"config: {config_path} (the dataset's own; --config overrides it)")
    cfg = load_config(config_path, overrides)
    if args.num < 0:
        raise ConfigError(f"--num must be >= 0, got {args.num}")
    EXECUTORS.get_method(args.executor, key="--executor")
    workers = available_cores() if args.workers is None else args.workers
    if workers < 1:
        raise ConfigError(f"--workers must be >= 1, got {workers}")
    if args.retries < 0:
        raise ConfigError(f"--retries must be >= 0, got {args.retries}")
    from synth.dataset.writer import GenerationContext, ndisp_for

    ctx = GenerationContext.build(cfg)
    rig = ctx.rig
    d_lo, d_hi = rig.disparity_range_px(*cfg.scene.z_range_m)
    memory = estimate_memory(cfg, rig, min(workers, max(1, args.num)))
    plan = (
        f"plan: {args.num} samples -> {args.out}  ({rig.left.width_px}x{rig.left.height_px} px, "
        f"fx={rig.left.fx_px:.2f} px, baseline {rig.baseline_m * 1000:.1f} mm, disparity {d_lo:.1f}-{d_hi:.1f} px "
        f"over z {cfg.scene.z_range_m[0]}-{cfg.scene.z_range_m[1]} m, ndisp {ndisp_for(cfg, rig)}; "
        f"spp projector {cfg.render.projector_spp} / ambient {cfg.render.ambient_spp}; PPN decoder {cfg.ppn.decoder}; "
        f"executor {args.executor}, {workers} worker(s); {memory.describe()})"
    )
    print(plan)
    check_memory(memory)
    if args.dry_run:
        from synth.dataset.writer import check_output

        done = check_output(args.out, cfg, args.resume)  # what the real run would refuse, refused now
        if done:
            print(f"resume: {done} complete samples in {args.out}; {max(0, args.num - done)} to render")
        return 0
    options = ExecutorOptions(workers=workers, retries=args.retries, address=args.address)
    try:
        summary, ok = generate_dataset(ctx, args.out, args.num, resume=args.resume, progress=not args.no_progress,
                                       executor=args.executor, options=options, report_failures=True)
    except OSError as exc:
        from synth.dataset.writer import DatasetError, os_error_message

        raise DatasetError(os_error_message(exc, "write", args.out)) from None
    print(summary)
    return 0 if ok else 1


def generate_dataset(
    ctx,
    out_dir: Path,
    num: int,
    *,
    resume: bool = False,
    progress: bool = True,
    executor: str = "local",
    options: Any = None,
    report_failures: bool = False,
):
    """Generate samples 0..num-1 into ``out_dir``.

    Returns the summary line; with ``report_failures`` a pair ``(summary, ok)`` after printing
    the failure summary to stderr (without it, a failed sample raises :class:`SynthError`).
    A storage error (disk full, permission denied) always raises :class:`SampleWriteError`.
    """
    from synth.dataset.writer import clean_partial, existing_samples, prepare_output, rebuild_manifest, write_pattern_files
    from synth.dataset.executors import ExecutorOptions, clear_error_file, failure_summary, run_generation

    options = options if options is not None else ExecutorOptions(workers=1)
    out_dir = Path(out_dir)
    try:
        prepare_output(out_dir, ctx.cfg, resume)
        clean_partial(out_dir)
        write_pattern_files(out_dir, ctx.pattern)
    except OSError as exc:
        from synth.dataset.writer import DatasetError, os_error_message

        raise DatasetError(os_error_message(exc, "prepare the dataset folder at", out_dir)) from exc
    done = existing_samples(out_dir)
    for i in done:
        clear_error_file(out_dir, i)
    todo = [i for i in range(num) if i not in done]
    report = run_generation(ctx, out_dir, todo, executor=executor, options=options, progress=progress,
                            total=num, initial=num - len(todo))
    manifest = rebuild_manifest(out_dir, ctx.cfg)
    if report.fatal is not None:
        from synth.dataset.writer import SampleWriteError

        raise SampleWriteError(f"{report.fatal.error.split(': ', 1)[-1]} (run stopped; "
                               f"{manifest['num_samples']} complete samples kept)", fatal=True)
    n_new = len(report.rendered)
    per = report.elapsed_s / n_new if n_new else float("nan")
    rate = n_new / report.elapsed_s if n_new and report.elapsed_s > 0 else float("nan")
    worst = manifest["worst_gt_reprojection_error_px"]
    worst_s = f"{worst:.2e} px" if worst is not None else "n/a"
    summary = (
        f"done: {manifest['num_samples']} samples in {out_dir} ({n_new} rendered now, "
        f"{per:.2f} s per sample, {rate:.2f} samples/s); splits {manifest['splits']}; worst GT reprojection error {worst_s}; "
        f"{data_disparity_range(manifest)}; PPN decoder {ctx.cfg.ppn.decoder}"
    )
    if report.failed:
        text = failure_summary(report, out_dir)
        if not report_failures:
            raise SynthError(text)
        print(text, file=sys.stderr)
        return summary.replace("done:", f"incomplete ({len(report.failed)} failed):", 1), False
    return (summary, True) if report_failures else summary


def data_disparity_range(manifest: dict[str, Any]) -> str:
    """``"disparity in the data 12-31 px (left GT, over 4 samples)"``: the range over the samples'
    own GT (``disparity_range_px`` of each manifest record), not the config's z range."""
    ranges = [r["disparity_range_px"] for r in manifest.get("samples", []) if r.get("disparity_range_px")]
    ranges = [(lo, hi) for lo, hi in ranges if hi > 0]
    if not ranges:
        return "disparity in the data: no finite GT pixels"
    lo, hi = min(r[0] for r in ranges), max(r[1] for r in ranges)
    return f"disparity in the data {lo:.0f}-{hi:.0f} px (left GT, over {len(ranges)} samples)"
