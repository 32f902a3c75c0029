"""Generating a dataset as a library call: :func:`generate_dataset` (what ``synth generate``
runs) and :func:`generate_sample` (one sample: scene, render, GT check, images, atomic write).

A sample is a pure function of (config, seed, index): the scene comes from
:func:`synth.writer.sample_seed`, the render and the images from :mod:`synth.pipeline`, the
folder from :mod:`synth.dataset.writer`. The executors (:mod:`synth.dataset.executors`) run
:func:`generate_sample` in this process, a local pool or on Ray, with the same bytes.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from synth.dataset.executors import (
    ExecutorOptions,
    SampleOutcome,
    clear_error_file,
    failure_summary,
    run_generation,
)
from synth.dataset.writer import (
    DatasetError,
    SampleWriteError,
    clean_partial,
    existing_samples,
    os_error_message,
    prepare_output,
    rebuild_manifest,
    sample_name,
    sample_seed,
    write_pattern_files,
    write_sample,
)
from synth.pipeline import GenerationContext, render_and_develop
from synth.render.ground_truth import require_passed
from synth.scene.sampler import sample_scene

__all__ = ["GenerationSummary", "generate_dataset", "generate_sample"]


def generate_sample(ctx: GenerationContext, index: int, samples_dir: Path) -> dict[str, Any]:
    """Sample, render, check, develop and atomically write sample ``index``; returns its record.

    Raises
    ------
    GroundTruthError
        The sample failed its GT check (nothing is written).
    SampleWriteError
        A file could not be written; the partial folder is removed, complete samples untouched.
    """
    t0 = time.perf_counter()
    seed = sample_seed(ctx.cfg.seed, index)
    spec = sample_scene(ctx.cfg.scene, seed, ctx.scene_rig)
    rendered, check, images = render_and_develop(ctx, spec, seed)
    require_passed(check, f"sample {sample_name(index)}")
    return write_sample(ctx, Path(samples_dir), index, seed, spec, rendered, check, images, t_start=t0)


@dataclass(frozen=True)
class GenerationSummary:
    """What :func:`generate_dataset` did: the dataset's state after the call and this call's work.

    ``failed`` holds the samples that failed after their retries (their tracebacks are in
    ``out_dir/errors/``); the dataset is complete when ``ok``."""

    out_dir: Path
    num_requested: int
    num_samples: int
    rendered_now: int
    elapsed_s: float
    splits: dict[str, int]
    worst_gt_reprojection_error_px: float | None
    disparity_range_px: tuple[float, float] | None
    ppn_decoder: str
    failed: tuple[SampleOutcome, ...] = ()
    manifest: dict[str, Any] = field(default_factory=dict, repr=False)

    @property
    def ok(self) -> bool:
        return not self.failed

    @property
    def seconds_per_sample(self) -> float | None:
        """Wall seconds per sample rendered in this call (None when none was rendered)."""
        return self.elapsed_s / self.rendered_now if self.rendered_now else None

    def failure_text(self, prog: str = "synth generate") -> str:
        """One line per failed sample and its error file (empty when none failed)."""
        from synth.dataset.executors import GenerationReport

        return failure_summary(GenerationReport(failed=list(self.failed), todo=self.num_requested), self.out_dir, prog)

    def summary_line(self) -> str:
        """``done: 4 samples in out/demo (4 rendered now, 7.40 s per sample, ...)``."""
        if self.rendered_now:
            per = self.elapsed_s / self.rendered_now
            pace = f"{per:.2f} s per sample, {self.rendered_now / self.elapsed_s:.2f} samples/s" if self.elapsed_s > 0 \
                else "timing not measured"
        else:
            pace = "nothing left to render"
        worst = self.worst_gt_reprojection_error_px
        worst_s = f"{worst:.2e} px" if worst is not None else "n/a"
        head = "done:" if self.ok else f"incomplete ({len(self.failed)} failed):"
        return (f"{head} {self.num_samples} samples in {self.out_dir} ({self.rendered_now} rendered now, {pace}); "
                f"splits {self.splits}; worst GT reprojection error {worst_s}; {data_disparity_range(self.manifest)}; "
                f"PPN decoder {self.ppn_decoder}")


def generate_dataset(
    ctx: GenerationContext,
    out_dir: str | Path,
    num: int,
    *,
    resume: bool = False,
    progress: bool = True,
    executor: str = "local",
    options: ExecutorOptions | None = None,
) -> GenerationSummary:
    """Generate samples ``0..num-1`` of ``ctx.cfg`` into ``out_dir`` (``resume``: finish a
    dataset there with the same config; complete samples are kept).

    A sample that fails after its retries is reported in :attr:`GenerationSummary.failed` (and
    ``out_dir/errors/NNNNNN.txt``); the others are written.

    Raises
    ------
    DatasetError
        ``out_dir`` cannot be used as asked (a file, another dataset, another config).
    SampleWriteError
        The storage refused a write (disk full, permission denied); complete samples are kept.
    """
    options = options if options is not None else ExecutorOptions(workers=1)
    out_dir = Path(out_dir)
    try:
        prepare_output(out_dir, ctx.cfg, resume)
        clean_partial(out_dir)
        write_pattern_files(out_dir, ctx.pattern)
    except OSError as exc:
        raise DatasetError(os_error_message(exc, "prepare the dataset folder at", out_dir)) from exc
    done = existing_samples(out_dir)
    for i in done:
        clear_error_file(out_dir, i)
    todo = [i for i in range(num) if i not in done]
    report = run_generation(ctx, out_dir, todo, sample_fn=generate_sample, executor=executor, options=options, progress=progress,
                            total=num, initial=num - len(todo))
    manifest = rebuild_manifest(out_dir, ctx.cfg)
    if report.fatal is not None:
        raise SampleWriteError(f"{report.fatal.error.split(': ', 1)[-1]} (run stopped; "
                               f"{manifest['num_samples']} complete samples kept)", fatal=True)
    return GenerationSummary(
        out_dir=out_dir, num_requested=num, num_samples=int(manifest["num_samples"]),
        rendered_now=len(report.rendered), elapsed_s=report.elapsed_s, splits=dict(manifest["splits"]),
        worst_gt_reprojection_error_px=manifest["worst_gt_reprojection_error_px"],
        disparity_range_px=disparity_range(manifest), ppn_decoder=ctx.cfg.ppn.decoder,
        failed=tuple(sorted(report.failed, key=lambda o: o.index)), manifest=manifest)


def disparity_range(manifest: dict[str, Any]) -> tuple[float, float] | None:
    """The range of the samples' own left GT disparity (``disparity_range_px`` of each manifest
    record, samples without finite GT left out), or None."""
    ranges = [r["disparity_range_px"] for r in manifest.get("samples", []) if r.get("disparity_range_px")]
    ranges = [(lo, hi) for lo, hi in ranges if hi > 0 and math.isfinite(lo) and math.isfinite(hi)]
    if not ranges:
        return None
    return min(r[0] for r in ranges), max(r[1] for r in ranges)


def data_disparity_range(manifest: dict[str, Any]) -> str:
    """``"disparity in the data 12-31 px (left GT, over 4 samples)"``: the range over the samples'
    own GT, not the config's z range."""
    rng = disparity_range(manifest)
    if rng is None:
        return "disparity in the data: no finite GT pixels"
    n = sum(1 for r in manifest.get("samples", []) if r.get("disparity_range_px") and r["disparity_range_px"][1] > 0)
    return f"disparity in the data {rng[0]:.0f}-{rng[1]:.0f} px (left GT, over {n} samples)"
