"""Datasets on disk: the folder layout, sample folders written atomically, meta.json, the
manifest, the splits and resume. (What goes into a sample comes from :mod:`synth.pipeline`;
:mod:`synth.dataset.generate` drives the two.)

Layout (Middlebury-2014 names inside each sample, drop-in for IGEV / RAFT-Stereo)::

    DIR/dataset.json             format version, synth version, the resolved config
    DIR/config.yaml              the resolved config (re-run with ``synth generate --config``)
    DIR/pattern.png ...          the projected pattern and its exact phase (float32)
    DIR/manifest.json            rebuilt from the sample folders
    DIR/splits/{train,val,test}.txt   "left right disp" paths relative to DIR
    DIR/samples/NNNNNN/          one folder per sample (see :data:`SAMPLE_FILES`)
    DIR/.synth-lock              who writes the dataset (:mod:`synth.io.lock`)
    DIR/errors/NNNNNN.txt        tracebacks of samples that failed
    DIR/preview/                 ``synth preview``'s default output

Nothing else is ever written into a dataset (:func:`synth.io.outputs.check_output_place`).

A new dataset appears whole (its root files written into a temporary sibling, then renamed, the
lock already held: :func:`open_dataset`). A sample is rendered into ``samples/.tmp-NNNNNN-<pid>``
and renamed to ``samples/NNNNNN`` only when every file is written
(:func:`synth.io.atomic.atomic_folder`), so a killed run never leaves a half sample that looks
complete. The JSON files (``dataset.json``, ``manifest.json``, ``meta.json``) are themselves
written to a temporary name and renamed. A write that fails (disk full, permission denied)
raises :class:`SampleWriteError` naming the file, after removing the partial folder; completed
samples are never touched.

Test-only hook: the environment variable ``SYNTH_TEST_FAIL_SAMPLES`` (comma-separated sample
indices, e.g. ``1,5``) makes :func:`generate_sample` raise :class:`InjectedFailure` for those
samples after rendering, inside the temporary folder. It exists for the reliability tests
(retries, error files, ``--resume``); never set it in production.

Test-only hook: ``SYNTH_TEST_PAUSE_BEFORE_RENAME=DIR`` makes :func:`generate_sample` stop after
every file of a sample (meta.json included) is in its ``.tmp-`` folder and before the rename: it
writes ``DIR/paused-NNNNNN-<pid>`` (holding the temporary folder's path) and waits until
``DIR/release`` exists. The kill tests use it to interrupt a write for certain.
"""

from __future__ import annotations

import contextlib
import errno
import functools
import json
import math
import os
import platform
import shutil
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

import synth
from synth.camera.pipeline import CameraImages, CameraSetup
from synth.config import GenerateConfig, config_to_dict, save_config
from synth.errors import ConfigError, InputFileError, SynthError
from synth.io import (
    write_calib,
    write_exr,
    write_mask_png,
    write_pfm,
    write_png_u8,
    write_png_u16,
)
from synth.io.passes import write_pass
from synth.io.text import write_json
from synth.pipeline import GenerationContext
from synth.render.passes import RenderedSample
from synth.rig.geometry import StereoRig
from synth.rig.pattern import Pattern, save_pattern
from synth.scene.spec import SceneSpec, load_scene, save_scene

FORMAT_VERSION = 1
SAMPLES_DIR = "samples"
#: Prefix of a sample folder being written (``samples/.tmp-NNNNNN-<pid>``; resume removes leftovers).
TMP_PREFIX = ".tmp-"
SPLITS = ("train", "val", "test")

#: What each sample folder holds (``*`` marks optional files, see ``export`` in the config).
SAMPLE_FILES = {
    "im0.png, im1.png": "8-bit RGB images (sensor + ISP)",
    "disp0.pfm, disp1.pfm": "float32 disparity, little endian, rows bottom-to-top, +inf = no GT",
    "depth0.exr, depth1.exr": "z-depth in metres (channel Z), +inf = no surface",
    "mask0nocc.png, mask1nocc.png": "255 = seen by the other camera (non-occluded)",
    "mask0lit.png, mask1lit.png": "255 = inside the projector frustum and unshadowed",
    "calib.txt": "Middlebury 2014 calibration",
    "meta.json": "every parameter, seeds, versions, timing and the GT check figure",
    "scene.yaml": "the scene spec (re-render with `synth render`)",
    "normal0.exr, normal1.exr*": "unit shading normals in the rig frame",
    "proj0.exr, amb0.exr, proj1.exr, amb1.exr*": "linear passes (channels R, G, B), photons/s/m^2/sr",
    "raw0.png, raw1.png*": "16-bit Bayer mosaic in DN",
    "ppn0.png, ppn1.png, ppn0.exr, ppn1.exr*": "phase pre-normalization (8-bit encoding; float phase + modulation)",
}


class DatasetError(SynthError):
    """The output folder cannot be used as asked (exists, other config, ...)."""


#: errno values of a storage that refuses every further write: the run stops on them.
FATAL_ERRNOS = frozenset(e for e in (errno.ENOSPC, getattr(errno, "EDQUOT", None), errno.EROFS, errno.EACCES,
                                     errno.EPERM) if e is not None)


class SampleWriteError(DatasetError):
    """A sample folder could not be written (disk full, permission denied, ...).

    ``fatal`` is True for errors that every later sample would hit too (see :data:`FATAL_ERRNOS`).
    """

    def __init__(self, message: str, fatal: bool) -> None:
        super().__init__(message)
        self.fatal = fatal

    def __reduce__(self):  # picklable across process pools and Ray
        return (type(self), (str(self), self.fatal))


def os_error_message(exc: OSError, what: str, fallback_path: Path | str) -> str:
    """``"cannot write /x/im0.png: No space left on device (ENOSPC)"`` plus a hint."""
    path = exc.filename if exc.filename else fallback_path
    code = errno.errorcode.get(exc.errno, "") if exc.errno is not None else ""
    reason = exc.strerror or str(exc) or type(exc).__name__
    msg = f"cannot {what} {os.fspath(path)}: {reason}" + (f" ({code})" if code else "")
    if exc.errno in (errno.ENOSPC, getattr(errno, "EDQUOT", -1)):
        msg += "; the disk is full: free space, then rerun with --resume"
    elif exc.errno in (errno.EACCES, errno.EPERM, errno.EROFS) or isinstance(exc, PermissionError):
        msg += "; check the permissions of the output folder (or choose another --out), then rerun with --resume"
    return msg


class InjectedFailure(RuntimeError):
    """Raised by the test-only ``SYNTH_TEST_FAIL_SAMPLES`` hook (see the module docstring)."""


TEST_FAIL_SAMPLES_ENV = "SYNTH_TEST_FAIL_SAMPLES"


def injected_failure_hook(index: int) -> None:
    """Test-only: raise :class:`InjectedFailure` if ``index`` is in ``$SYNTH_TEST_FAIL_SAMPLES``."""
    spec = os.environ.get(TEST_FAIL_SAMPLES_ENV, "").strip()
    if spec and str(index) in {t.strip() for t in spec.split(",")}:
        raise InjectedFailure(f"sample {sample_name(index)}: failure injected by ${TEST_FAIL_SAMPLES_ENV} (test hook)")


TEST_PAUSE_ENV = "SYNTH_TEST_PAUSE_BEFORE_RENAME"


def pause_before_rename_hook(index: int, tmp: Path) -> None:
    """Test-only: with ``$SYNTH_TEST_PAUSE_BEFORE_RENAME`` set to a folder, announce the complete
    temporary sample folder there and wait for ``release`` (see the module docstring)."""
    where = os.environ.get(TEST_PAUSE_ENV, "").strip()
    if not where:
        return
    d = Path(where)
    (d / f"paused-{sample_name(index)}-{os.getpid()}").write_text(str(tmp), encoding="utf-8")
    while not (d / "release").exists():
        time.sleep(0.05)


def sample_seed(dataset_seed: int, index: int) -> int:
    """Seed of sample ``index``: independent of the worker count and order."""
    return int(np.random.SeedSequence([int(dataset_seed), int(index)]).generate_state(1, dtype=np.uint64)[0] >> 1)


def sample_name(index: int) -> str:
    return f"{index:06d}"


def split_of(dataset_seed: int, index: int, ratios: tuple[int, int, int] = (6, 2, 2)) -> str:
    """Split of a sample: exactly ``ratios`` in every block of ``sum(ratios)`` consecutive
    indices, so the split of a sample never depends on N. Within a block, the first indices
    take one sample of every split with a non-zero ratio (in a seeded order), the rest follow
    in a seeded order: a dataset of as few samples as there are splits has none empty."""
    block = sum(ratios)
    rng = np.random.default_rng(np.random.SeedSequence([int(dataset_seed), 7, index // block]))
    head = [k for k, r in enumerate(ratios) if r > 0]
    rest = [k for k, r in enumerate(ratios) for _ in range(r - 1 if r > 0 else 0)]
    order = [head[i] for i in rng.permutation(len(head))] + [rest[i] for i in rng.permutation(len(rest))]
    return SPLITS[order[index % block]]


def ndisp_for(cfg: GenerateConfig, rig: StereoRig) -> int:
    _, d_max = rig.disparity_range_px(*cfg.scene.z_range_m)
    m = cfg.export.ndisp_multiple
    return int(math.ceil(d_max / m) * m)


def _disparity_bounds(disp: np.ndarray) -> tuple[float, float]:
    finite = disp[np.isfinite(disp)]
    if finite.size == 0:
        return 0.0, 0.0
    return float(np.floor(finite.min())), float(np.ceil(finite.max()))


def versions() -> dict[str, str]:
    import drjit
    import mitsuba

    from synth.render.backend import variant_name

    return {
        "synth": synth.__version__,
        "mitsuba": mitsuba.__version__,
        "drjit": drjit.__version__,
        "mitsuba_variant": variant_name(),
        "numpy": np.__version__,
        "python": platform.python_version(),
    }


def write_sample_files(
    folder: Path,
    ctx: GenerationContext,
    spec: SceneSpec,
    rendered: RenderedSample,
    images: tuple[CameraImages, CameraImages],
) -> None:
    """Write the image-independent GT files and the images of one sample into ``folder``."""
    ex = ctx.cfg.export
    rig = ctx.rig
    for i, gt in enumerate(rendered.gt):
        write_pfm(folder / f"disp{i}.pfm", gt.disparity_px)
        write_exr(folder / f"depth{i}.exr", {"Z": gt.depth_m})
        write_mask_png(folder / f"mask{i}nocc.png", gt.nonoccluded)
        write_mask_png(folder / f"mask{i}lit.png", gt.lit)
        if ex.write_normals:
            write_exr(folder / f"normal{i}.exr", {"normal": gt.normal.astype(np.float32)})
        if ex.write_linear_passes:
            prim = rendered.projector_primaries[i] if (ex.write_projector_primaries and rendered.projector_primaries) else None
            write_pass(folder / f"proj{i}.exr", rendered.projector[i], prim, **ctx.pass_storage(i, projector=True))
            write_pass(folder / f"amb{i}.exr", rendered.ambient[i], None, **ctx.pass_storage(i, projector=False))
    write_images(folder, images, ex.write_raw, ex.write_ppn, ex.ppn_exr_precision == "half")
    vmin, vmax = _disparity_bounds(rendered.gt[0].disparity_px)
    write_calib(
        folder / "calib.txt",
        rig.left.K,
        rig.right.K,
        baseline_mm=rig.baseline_m * 1000.0,
        width=rig.left.width_px,
        height=rig.left.height_px,
        ndisp=ndisp_for(ctx.cfg, rig),
        vmin=vmin,
        vmax=vmax,
    )
    save_scene(spec, folder / "scene.yaml")


def write_images(folder: Path, images: tuple[CameraImages, CameraImages], write_raw: bool, write_ppn: bool,
                 ppn_half: bool = True) -> None:
    """The files that depend on the sensor/ISP/PPN parameters (what a sweep rewrites).

    The encoders (OpenCV's PNG, OpenEXR's ZIP) release the GIL, so the files are written by a
    small thread pool; each file's bytes do not depend on it."""
    from concurrent.futures import ThreadPoolExecutor

    jobs = []
    for i, im in enumerate(images):
        jobs.append((write_png_u8, folder / f"im{i}.png", im.rgb_u8))
        if write_raw:
            jobs.append((write_png_u16, folder / f"raw{i}.png", im.raw_u16))
        if write_ppn:
            jobs.append((write_png_u8, folder / f"ppn{i}.png", im.ppn_u8))
            jobs.append((functools.partial(write_exr, half=ppn_half), folder / f"ppn{i}.exr",
                         {"phase": im.ppn.phase_rad, "modulation": im.ppn.modulation}))
    with ThreadPoolExecutor(max_workers=min(4, len(jobs))) as pool:
        for fut in [pool.submit(fn, path, data) for fn, path, data in jobs]:
            fut.result()  # re-raise the first failure


def image_meta(images: tuple[CameraImages, CameraImages], ctx_cfg: GenerateConfig,
               setups: tuple[CameraSetup, CameraSetup], disparity_px: np.ndarray, nonoccluded: np.ndarray) -> dict[str, Any]:
    """The image-dependent part of meta.json (what a sweep rewrites): every camera stage's
    parameters, and the vertical disparity the rectification leaves (0 with an exact
    calibration), from the left GT disparity and the two cameras' residual maps."""
    from synth.camera.optics import rectification_residual, vertical_disparity_residual

    res = [rectification_residual(s.camera, s.optics) for s in setups]
    return {
        "image_source": "simulated lens + sensor (EMVA 1288) + ISP + rectification; see cameras[i].optics / "
                        ".sensor / .isp",
        "ppn_decoder": ctx_cfg.ppn.decoder,
        "ppn_encoding": ctx_cfg.ppn.encoding,
        "rectification_vertical_disparity_px": vertical_disparity_residual(
            res[0]["dy"], res[1]["dy"], disparity_px, nonoccluded),
        "cameras": [im.info for im in images],
    }


def sample_meta(ctx: GenerationContext, index: int | None, seed: int, spec: SceneSpec, rendered: RenderedSample, check, images) -> dict[str, Any]:
    rig = ctx.rig
    gt0 = rendered.gt[0]
    finite = np.isfinite(gt0.disparity_px)
    return {
        "format_version": FORMAT_VERSION,
        "index": index,
        "seed": seed,
        "scene_seed": spec.seed,
        "versions": versions(),
        "rig": {
            "K0": rig.left.K,
            "K1": rig.right.K,
            "baseline_m": rig.baseline_m,
            "width_px": rig.left.width_px,
            "height_px": rig.left.height_px,
            "resolution_scale": rig.resolution_scale,
            "projector": {
                "centre_m": rig.projector.centre_m,
                "fov_x_deg": rig.projector.fov_x_deg,
                "principal_point_px": list(rig.projector.principal_point_px),
                "width_px": rig.projector.width_px,
                "height_px": rig.projector.height_px,
                "power_w": rig.projector.power_w,
                "response": ctx.cfg.rig.projector.response.model_dump(mode="json"),
                "black_level": ctx.cfg.rig.projector.response.black_level,
                "pattern_precompensated": ctx.cfg.pattern.precompensate,
                "bit_depth": ctx.cfg.rig.projector.bit_depth,
                "quantisation_phase_error_rad": ctx.quantisation_phase_error_rad,
                "quantisation_phase_error_pattern_rad": ctx.quantisation_phase_error_pattern_rad,
                "sequence": ctx.cfg.rig.projector.sequence.model_dump(mode="json"),
                "optics": ctx.cfg.rig.projector.optics.model_dump(mode="json"),
                "defocus_coc_px_at_z_range": [ctx.cfg.rig.projector.optics.circle_of_confusion_px(z, rig.projector.fx_px)
                                              for z in ctx.cfg.scene.z_range_m],
            },
            "frame": "rig frame = left camera, OpenCV axes (x right, y down, z forward), metres",
        },
        "ground_truth": {
            "check": check.as_dict(),
            "disparity": "d = fx*B/Z, positive, +inf where no surface",
            "valid_fraction": float(finite.mean()),
            "nonoccluded_fraction": float(gt0.nonoccluded.mean()),
            "lit_fraction": float(gt0.lit.mean()),
            "disparity_range_px": list(_disparity_bounds(gt0.disparity_px)),
        },
        "linear_passes": {
            "units": "QE-weighted photon radiance, photons s^-1 m^-2 sr^-1, channels R,G,B",
            "passes": ["projector", "ambient"],
        },
        **image_meta(images, ctx.cfg, ctx.camera_setups(), gt0.disparity_px, gt0.nonoccluded),
        "config": config_to_dict(ctx.cfg),
        "timing_s": rendered.timing_s,
    }


def write_sample(ctx: GenerationContext, samples_dir: Path, index: int, seed: int, spec: SceneSpec,
                 rendered: RenderedSample, check, images: tuple[CameraImages, CameraImages],
                 t_start: float | None = None) -> dict[str, Any]:
    """Write one sample atomically into ``samples_dir/NNNNNN`` (every file into
    ``.tmp-NNNNNN-<pid>``, meta.json last, then a rename); returns its manifest record.

    Raises
    ------
    SampleWriteError
        A file could not be written; the partial folder is removed, complete samples untouched.
    """
    from synth.io.atomic import FolderExistsError, atomic_folder

    final = samples_dir / sample_name(index)
    name = sample_name(index)
    try:
        with atomic_folder(final, tmp_name=f"{TMP_PREFIX}{name}-{os.getpid()}", policy="keep_complete",
                           complete=is_complete) as folder:
            tmp = folder.tmp
            write_sample_files(tmp, ctx, spec, rendered, images)
            injected_failure_hook(index)
            if t_start is not None:
                rendered.timing_s["total_s"] = time.perf_counter() - t_start
            meta = sample_meta(ctx, index, seed, spec, rendered, check, images)
            write_json(tmp / "meta.json", meta)  # written last: its presence marks a complete folder
            pause_before_rename_hook(index, tmp)
    except FolderExistsError:
        _refuse_existing(final)
    except OSError as exc:
        raise SampleWriteError(f"sample {name}: {os_error_message(exc, 'write', final)}",
                               fatal=_is_fatal(exc)) from exc
    if folder.kept_existing:  # an identical sample (same config, seed, index) won the race
        return record_of(final, json.loads((final / "meta.json").read_text(encoding="utf-8")))
    return record_of(final, meta)


def _is_fatal(exc: OSError) -> bool:
    return isinstance(exc, PermissionError) or exc.errno in FATAL_ERRNOS


def _refuse_existing(final: Path) -> None:
    raise DatasetError(f"{final} exists but is incomplete (no meta.json); remove it and rerun with --resume")


def record_of(folder: Path, meta: dict[str, Any]) -> dict[str, Any]:
    return {
        "name": folder.name,
        "index": meta["index"],
        "seed": meta["seed"],
        "gt_max_reprojection_error_px": meta["ground_truth"]["check"]["max_reprojection_error_px"],
        "disparity_range_px": meta["ground_truth"]["disparity_range_px"],
        "seconds": meta["timing_s"].get("total_s"),
    }


def is_complete(folder: Path) -> bool:
    return folder.is_dir() and not folder.name.startswith(".") and (folder / "meta.json").is_file()


def existing_samples(out_dir: Path) -> dict[int, Path]:
    d = out_dir / SAMPLES_DIR
    if not d.is_dir():
        return {}
    return {int(p.name): p for p in d.iterdir() if p.name.isdigit() and is_complete(p)}


def clean_partial(out_dir: Path) -> list[str]:
    """Remove leftovers of killed runs (``samples/.tmp-*``); returns their names."""
    d = out_dir / SAMPLES_DIR
    removed = []
    if d.is_dir():
        for p in d.iterdir():
            if p.name.startswith(TMP_PREFIX):
                shutil.rmtree(p, ignore_errors=True)
                removed.append(p.name)
    return removed


def config_differences(theirs: Any, mine: Any, prefix: str = "") -> list[tuple[str, Any, Any]]:
    """``(key path, value in mine, value in theirs)`` of every leaf where two config dicts differ."""
    if isinstance(theirs, dict) and isinstance(mine, dict):
        out: list[tuple[str, Any, Any]] = []
        for k in sorted(set(theirs) | set(mine), key=str):
            out += config_differences(theirs.get(k), mine.get(k), f"{prefix}{k}.")
        return out
    return [] if theirs == mine else [(prefix.rstrip("."), mine, theirs)]


def _is_own_dataset(root: Path) -> bool:
    return (root / "dataset.json").is_file() and not (root / "sweep.json").is_file()


def check_output(out_dir: Path, cfg: GenerateConfig, resume: bool, *, holding_lock: bool = False) -> int:
    """What :func:`open_dataset` refuses, checked without writing anything (``--dry-run``
    runs it too); returns the number of complete samples already in ``out_dir``.

    Raises
    ------
    ConfigError
        ``out_dir`` is a file or lies inside another dataset; ``resume`` into a folder that does
        not exist or holds no dataset; a dataset made with another config (the message names the
        differing keys and both values).
    DatasetError
        ``out_dir`` holds a dataset (without ``resume``) or files of the user's.
    """
    from synth.io.outputs import check_output_place
    from synth.io.text import read_json_mapping

    if (out_dir.exists() or out_dir.is_symlink()) and not out_dir.is_dir():
        raise ConfigError(f"--out {out_dir} is a file, not a dataset folder; choose another --out")
    check_output_place(out_dir, (), "--out", own_dataset=_is_own_dataset)
    from synth.io.lock import refuse_if_locked

    if not holding_lock:
        refuse_if_locked(out_dir, "--out")
    ds = out_dir / "dataset.json"
    if ds.exists() or ds.is_symlink():
        old = read_json_mapping(ds, "synth dataset.json")
        if not resume:
            raise DatasetError(f"{out_dir} already holds a dataset; use --resume to finish it or choose another --out")
        if isinstance(old.get("sweep"), dict):
            raise ConfigError(f"--out {out_dir}: is a variant of a sweep (written by `synth sweep`), not a dataset "
                              f"`synth generate` can resume; finish it with `synth sweep --resume`")
        theirs = old.get("config") if isinstance(old.get("config"), dict) else {}
        diff = config_differences(theirs, config_to_dict(cfg))
        if diff:
            shown = "; ".join(f"{k}: {mine!r} in this run, {their!r} in the dataset" for k, mine, their in diff[:4])
            more = f" (and {len(diff) - 4} more)" if len(diff) > 4 else ""
            raise ConfigError(f"--resume {out_dir}: the config differs from the dataset's in {shown}{more}; --resume "
                              f"needs the dataset's own config: leave out --config, --seed and --set to use "
                              f"{out_dir / 'config.yaml'}")
    elif out_dir.is_dir() and any(out_dir.iterdir()):
        if resume:
            raise ConfigError(f"--resume {out_dir}: holds no dataset (no dataset.json) but other files; there is "
                              f"nothing to resume, and synth never writes into a folder of yours: choose an empty or "
                              f"new --out (without --resume)")
        raise DatasetError(f"{out_dir} is not empty and holds no dataset; choose an empty or new --out")
    elif resume:
        state = "is empty" if out_dir.is_dir() else "does not exist"
        raise ConfigError(f"--resume {out_dir}: {state}; there is no dataset to resume (leave out --resume to "
                          f"start a new one)")
    return len(existing_samples(out_dir))


def _write_root(folder: Path, cfg: GenerateConfig, pattern: Pattern | None) -> None:
    """The root files of a dataset; dataset.json last (it marks the folder as a dataset)."""
    from synth.io.files import naming_file

    (folder / SAMPLES_DIR).mkdir(exist_ok=True)
    if not (folder / "config.yaml").exists():
        with naming_file(folder / "config.yaml"):
            save_config(cfg, folder / "config.yaml")
    if pattern is not None and not all((folder / n).is_file() for n in PATTERN_FILES):
        save_pattern(pattern, folder)
    if not (folder / "dataset.json").exists():
        write_json(folder / "dataset.json", {"format_version": FORMAT_VERSION, "synth_version": synth.__version__,
                                             "config": config_to_dict(cfg), "sample_files": SAMPLE_FILES})


@contextlib.contextmanager
def open_dataset(out_dir: Path, cfg: GenerateConfig, resume: bool, pattern: Pattern | None = None) -> Iterator[None]:
    """Create (or, with ``resume``, re-open) a dataset folder and hold its lock for the block.

    A new dataset appears whole: its root files (config.yaml, the pattern, dataset.json) are
    written into a temporary sibling that is renamed into place with its lock already held, so
    a second run into the same ``--out`` at the same time is refused, naming the holder
    (:mod:`synth.io.lock`). A re-opened dataset is locked first and checked again under the
    lock; leftovers of killed runs (``samples/.tmp-*``) are removed then.

    Raises
    ------
    ConfigError, DatasetError
        As :func:`check_output`.
    FolderLockedError
        Another run holds the dataset.
    OSError
        From the storage (a new dataset's temporary folder is removed first).
    """
    from synth.io.lock import folder_lock, new_locked_folder

    check_output(out_dir, cfg, resume)
    if not resume and not (out_dir / "dataset.json").exists():
        with new_locked_folder(out_dir, "--out", "synth generate", lambda tmp: _write_root(tmp, cfg, pattern)):
            yield
        return
    with folder_lock(out_dir, "--out", "synth generate"):
        check_output(out_dir, cfg, resume, holding_lock=True)  # again, now that no other run can change it
        _write_root(out_dir, cfg, pattern)  # only what is missing
        clean_partial(out_dir)
        yield


#: The pattern files at a dataset root (:func:`synth.rig.pattern.save_pattern`).
PATTERN_FILES = ("pattern.png", "pattern_phase.exr", "pattern_phase.npy", "pattern.yaml")


def write_pattern_files(out_dir: Path, pattern: Pattern) -> None:
    save_pattern(pattern, out_dir)


def _record_line(rec: dict[str, Any]) -> str:
    from synth.io.text import json_text

    return json_text(rec, indent=None)


def rebuild_manifest(out_dir: Path, cfg: GenerateConfig) -> dict[str, Any]:
    """Manifest and split lists from the complete sample folders on disk; returns the manifest
    without its ``samples`` list (``num_samples``, ``splits``, ``worst_gt_reprojection_error_px``,
    ``data_disparity_range_px``, ``scene_statistics``, ...).

    One pass over the samples that never holds their records: each record goes to a temporary
    file as it is read, and the split lists are written line by line, so memory does not grow
    with the number of samples. Every file is written under a temporary name and renamed.
    """
    from synth.io.files import naming_file
    from synth.io.text import json_text, read_json_mapping
    from synth.scene.stats import SceneStatistics

    counts = {s: 0 for s in SPLITS}
    worst: float | None = None
    d_lo, d_hi, n_gt = math.inf, -math.inf, 0
    scenes = SceneStatistics()
    splits_dir = out_dir / "splits"
    splits_dir.mkdir(exist_ok=True)
    pid = os.getpid()
    tmp_records = out_dir / f".manifest-records.{pid}.tmp"
    tmp_splits = {s: splits_dir / f".{s}.txt.{pid}.tmp" for s in SPLITS}
    tmp_manifest = out_dir / f".manifest.json.{pid}.tmp"
    n = 0
    try:
        with contextlib.ExitStack() as files:
            rec_f = files.enter_context(open(tmp_records, "w", encoding="utf-8"))
            split_f = {s: files.enter_context(open(p, "w", encoding="utf-8")) for s, p in tmp_splits.items()}
            for index, folder in sorted(existing_samples(out_dir).items()):
                hint = f"remove {folder} and rerun `synth generate --resume` to render it again"
                try:
                    meta = read_json_mapping(folder / "meta.json", "sample meta.json")
                    rec = record_of(folder, meta)
                except InputFileError as exc:
                    raise InputFileError(f"{exc}; {hint}") from None
                except (KeyError, TypeError, IndexError) as exc:
                    raise InputFileError(f"{folder / 'meta.json'}: incomplete (no {exc}); {hint}") from None
                rec["split"] = split_of(cfg.seed, index, cfg.export.split_ratios)
                with naming_file(tmp_records):
                    rec_f.write(("," if n else "") + "\n    " + _record_line(rec))
                rel = f"{SAMPLES_DIR}/{folder.name}"
                with naming_file(splits_dir / f"{rec['split']}.txt"):
                    split_f[rec["split"]].write(f"{rel}/im0.png {rel}/im1.png {rel}/disp0.pfm\n")
                counts[rec["split"]] += 1
                err = rec["gt_max_reprojection_error_px"]
                if err is not None:
                    worst = err if worst is None else max(worst, err)
                rng = rec.get("disparity_range_px")
                if rng and len(rng) == 2 and rng[1] is not None and rng[1] > 0 and math.isfinite(rng[0]) \
                        and math.isfinite(rng[1]):
                    d_lo, d_hi, n_gt = min(d_lo, rng[0]), max(d_hi, rng[1]), n_gt + 1
                scenes.add(load_scene(folder / "scene.yaml"))
                n += 1
        manifest = {
            "format_version": FORMAT_VERSION,
            "num_samples": n,
            "splits": counts,
            "worst_gt_reprojection_error_px": worst,
            "data_disparity_range_px": [d_lo, d_hi] if n_gt else None,
            "num_samples_with_gt": n_gt,
            "ppn_decoder": cfg.ppn.decoder,
            "scene_statistics": scenes.result(),
        }
        head = json_text(manifest).rstrip().removesuffix("}").rstrip()
        with naming_file(out_dir / "manifest.json"), open(tmp_manifest, "w", encoding="utf-8") as out, \
                open(tmp_records, encoding="utf-8") as rec_in:
            out.write(head + ',\n  "samples": [')
            while chunk := rec_in.read(1 << 20):
                out.write(chunk)
            out.write(("\n  " if n else "") + "]\n}\n")
        for s, p in tmp_splits.items():
            os.replace(p, splits_dir / f"{s}.txt")
        os.replace(tmp_manifest, out_dir / "manifest.json")
    finally:
        for p in (tmp_records, tmp_manifest, *tmp_splits.values()):
            with contextlib.suppress(OSError):
                p.unlink()
    return manifest
