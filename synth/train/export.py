"""Export a synth dataset as a FlyingThings3D-shaped tree for RAFT-Stereo / IGEV.

Layout written under ``OUT`` (``S`` = the sample folder name, e.g. ``000042``)::

    OUT/FlyingThings3D/frames_finalpass/{TRAIN,TEST}/A/S/{left,right}/0000.png
    OUT/FlyingThings3D/frames_cleanpass/...      (same images; RAFT-Stereo trains on both passes)
    OUT/FlyingThings3D/disparity/{TRAIN,TEST}/A/S/{left,right}/0000.pfm   (disp0 / disp1)
    OUT/export.json                               what was exported, from where, and why

``TRAIN`` is the ``train`` split; ``TEST`` is ``val`` + ``test`` (their loaders only know two
FlyingThings splits; RAFT-Stereo validates on a seeded random 400 of TEST, IGEV on all of it).

Both loaders glob ``<root>/<dstype>/<split>/*/*/left/*.png`` and find the rest by string
substitution: right = ``left`` -> ``right``, disparity = ``<dstype>`` -> ``disparity`` and
``.png`` -> ``.pfm``. IGEV's root is the folder *holding* ``frames_finalpass`` (its default
``/data/sceneflow/``, so point it at ``OUT/FlyingThings3D``); RAFT-Stereo's root holds
``FlyingThings3D`` (default ``datasets``, so point it at ``OUT``). The monkaa
(``<split>/*/left``) and driving (``<split>/*/*/*/left``) globs of IGEV match nothing here.
Disparity is the PFM as generated (little endian, +inf = no GT): their ``readPFM`` reads it and
their ``valid = |d| < 512`` / ``mag < max_disp`` drop the +inf pixels. Their occlusion /
projector masks are not used (they have none); that is a difference from ``synth eval``.
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from synth.errors import ConfigError
from synth.train.samples import SPLIT_NAMES, read_split

#: synth split -> FlyingThings3D split
SCENEFLOW_SPLITS = {"train": "TRAIN", "val": "TEST", "test": "TEST"}
SCENEFLOW_IMAGES = {"rgb": "im{v}.png", "ppn": "ppn{v}.png"}
FRAME = "0000"
IMAGE_PASSES = ("frames_finalpass", "frames_cleanpass")


def _check_source(src: Path) -> None:
    """A file to export must exist and be whole (a PFM is read, a PNG checked for its signature
    and end chunk): a corrupt source is refused before anything is written, instead of being
    linked into the export."""
    from synth.errors import InputFileError
    from synth.io import read_pfm
    from synth.io.png import check_png_complete

    if not src.exists():
        raise InputFileError(f"export: {src} is missing")
    read_pfm(src) if src.suffix == ".pfm" else check_png_complete(src)


def _check_meta(folder: Path) -> None:
    """A sample's ``meta.json`` must be a synth record (an empty or foreign one means the
    sample is damaged, even though the export itself does not copy it)."""
    from synth.io.text import read_json_mapping, require_key

    meta = read_json_mapping(folder / "meta.json", "sample meta.json")
    require_key(meta, folder / "meta.json", "rig", "width_px")


#: The smallest side, in pixels, an exported view may have: RAFT-Stereo and IGEV-Stereo match
#: 1/4-resolution features (and pad their input to a multiple of 32), so below 16 px a view has
#: fewer than 4 feature columns or rows left to correlate: nothing a network can learn from.
MIN_EXPORT_SIDE_PX = 16


def _check_useful_size(image: Path, scale: float, crop_hw: tuple[int, int] | None) -> None:
    """Refuse a ``--scale`` / ``--crop`` that leaves less than :data:`MIN_EXPORT_SIDE_PX` a side."""
    from synth.io import read_png

    h, w = read_png(image).shape[:2]
    plan = resample_plan(w, h, scale, crop_hw)
    ch, cw = plan["crop_hw"]
    if min(ch, cw) < MIN_EXPORT_SIDE_PX:
        what = f"--scale {scale:g}" + (f" and --crop {crop_hw[0]} {crop_hw[1]}" if crop_hw else "")
        raise ConfigError(f"export {what}: leaves {cw}x{ch} px of the {w}x{h} px views, less than the "
                          f"{MIN_EXPORT_SIDE_PX} px a side a stereo network needs; use a larger --scale or crop")


def _place(src: Path, dst: Path, copy: bool) -> None:
    dst.parent.mkdir(parents=True, exist_ok=True)
    if copy:
        shutil.copyfile(src, dst)
    else:
        os.symlink(os.path.relpath(src.resolve(), dst.parent.resolve()), dst)


def resample_plan(width: int, height: int, scale: float, crop_hw: tuple[int, int] | None) -> dict[str, Any]:
    """Sizes of ``--scale`` then ``--crop`` (a centred window) for a ``width`` x ``height`` view.

    The disparity factor is the exact ratio of the widths (``round(width * scale) / width``):
    disparity scales with the image width, so a scaled export stays exact.
    """
    w2, h2 = max(1, round(width * scale)), max(1, round(height * scale))
    if crop_hw is None:
        ch, cw = h2, w2
    else:
        ch, cw = int(crop_hw[0]), int(crop_hw[1])
        if not (1 <= ch <= h2 and 1 <= cw <= w2):
            raise ConfigError(f"export --crop {ch} {cw}: must fit the (scaled) image of {h2}x{w2} px")
    y0, x0 = (h2 - ch) // 2, (w2 - cw) // 2
    return {"size_hw": (h2, w2), "crop_yx": (y0, x0), "crop_hw": (ch, cw), "disparity_factor": w2 / width}


def resample_image(im: np.ndarray, plan: dict[str, Any]) -> np.ndarray:
    """Area-averaged resize (a box filter, right for reducing) and the centred crop."""
    import cv2

    h2, w2 = plan["size_hw"]
    if (im.shape[0], im.shape[1]) != (h2, w2):
        im = cv2.resize(im, (w2, h2), interpolation=cv2.INTER_AREA)
    (y0, x0), (ch, cw) = plan["crop_yx"], plan["crop_hw"]
    return np.ascontiguousarray(im[y0:y0 + ch, x0:x0 + cw])


def resample_disparity(d: np.ndarray, plan: dict[str, Any]) -> np.ndarray:
    """Each output pixel takes the disparity of the source pixel under its centre (the right /
    lower one where the centre falls on a pixel border), times the width ratio: values are
    never blended across depth edges, and ``+inf`` (no GT) stays."""
    h, w = d.shape
    h2, w2 = plan["size_hw"]
    rows = np.minimum(((np.arange(h2) + 0.5) * h / h2).astype(np.int64), h - 1)
    cols = np.minimum(((np.arange(w2) + 0.5) * w / w2).astype(np.int64), w - 1)
    out = (d[rows][:, cols].astype(np.float64) * plan["disparity_factor"]).astype(np.float32)
    (y0, x0), (ch, cw) = plan["crop_yx"], plan["crop_hw"]
    return np.ascontiguousarray(out[y0:y0 + ch, x0:x0 + cw])


def _write_resampled(src: Path, dst: Path, scale: float, crop_hw: tuple[int, int] | None) -> None:
    from synth.io import read_pfm, read_png, write_pfm, write_png_u8

    dst.parent.mkdir(parents=True, exist_ok=True)
    if src.suffix == ".pfm":
        d = read_pfm(src)
        write_pfm(dst, resample_disparity(d, resample_plan(d.shape[1], d.shape[0], scale, crop_hw)))
    else:
        im = read_png(src)
        if im.ndim == 2:
            im = np.repeat(im[..., None], 3, axis=2)
        im = np.ascontiguousarray(im[..., :3])
        write_png_u8(dst, resample_image(im, resample_plan(im.shape[1], im.shape[0], scale, crop_hw)))


def export_sceneflow(
    dataset: str | Path,
    out: str | Path,
    image: str = "rgb",
    copy: bool = False,
    passes: Sequence[str] = IMAGE_PASSES,
    *,
    scale: float = 1.0,
    crop_hw: tuple[int, int] | None = None,
    force: bool = False,
) -> dict[str, Any]:
    """Write the FlyingThings3D-shaped tree; returns the record also saved as ``export.json``.

    Every source file is checked (it must exist and decode) before anything is written, and the
    tree is written into a temporary sibling of ``out`` that is renamed into place at the end:
    a failed export leaves nothing behind.

    Parameters
    ----------
    dataset
        A synth dataset root.
    out
        Output folder: new, empty, or an earlier export of the same dataset (replaced whole).
        Anything else is refused unless ``force``.
    image
        ``"rgb"`` (im0/im1.png) or ``"ppn"`` (ppn0/ppn1.png) into the ``frames_*`` folders.
    copy
        Copy files instead of relative symlinks.
    passes
        The ``frames_*`` folders to fill (default both: IGEV reads finalpass, RAFT-Stereo both).
    scale
        Resize factor in (0, 1]: images area-averaged, disparity × the width ratio (exact:
        disparity scales with the width). Written as new files (never links) when not 1.
    crop_hw
        A centred crop (H, W) in pixels after the scaling; disparity is unchanged by a crop.
    force
        Replace a non-empty ``out`` that is not an export of this dataset.
    """
    from synth.dataset.verify import require_listed_samples
    from synth.io.atomic import atomic_output_dir
    from synth.io.outputs import OUTPUT_MARKER, check_output_place, is_output_of
    from synth.io.text import read_json_mapping, write_json

    if image not in SCENEFLOW_IMAGES:
        raise ConfigError(f"export --image: {image!r} is not one of {', '.join(SCENEFLOW_IMAGES)}")
    for p in passes:
        if p not in IMAGE_PASSES:
            raise ConfigError(f"export: pass {p!r} is not one of {', '.join(IMAGE_PASSES)}")
    if not (0.0 < scale <= 1.0):
        raise ConfigError(f"export --scale: must lie in (0, 1], got {scale!r}")
    dataset, out = Path(dataset), Path(out)
    if not dataset.is_dir():
        raise ConfigError(f"export: DATASET {dataset} is not a folder")
    check_output_place(out, [("DATASET", dataset)])
    replace = False
    if out.is_dir() and any(out.iterdir()):
        if not is_output_of(out, "export"):
            raise ConfigError(f"export --out {out}: is not empty and holds no earlier export (no {OUTPUT_MARKER} or "
                              f"export.json); choose a new folder (--force replaces only an earlier export: synth "
                              f"never deletes what it did not write)")
        rec_path = out / "export.json"
        old = read_json_mapping(rec_path, "synth export.json") if rec_path.is_file() else {}
        if old.get("dataset") != str(dataset.resolve()) and not force:
            raise ConfigError(f"export --out {out}: holds an export of another dataset ({old.get('dataset')}); "
                              f"choose a new folder, or pass --force to replace that export")
        replace = True
    resampled = scale != 1.0 or crop_hw is not None
    jobs: list[tuple[Path, str, Path]] = []  # (source, its kind, path under the tree)
    counts = {"TRAIN": 0, "TEST": 0}
    samples: list[dict[str, str]] = []
    for split in SPLIT_NAMES:
        sf = SCENEFLOW_SPLITS[split]
        for folder in read_split(dataset, split):
            rel = Path(sf) / "A" / folder.name
            for v, side in ((0, "left"), (1, "right")):
                for p in passes:
                    jobs.append((folder / SCENEFLOW_IMAGES[image].format(v=v), "image",
                                 Path("FlyingThings3D") / p / rel / side / f"{FRAME}.png"))
                jobs.append((folder / f"disp{v}.pfm", "disparity", Path("FlyingThings3D") / "disparity" / rel / side / f"{FRAME}.pfm"))
            counts[sf] += 1
            samples.append({"sample": str(folder), "split": split, "sceneflow": str(rel)})
    if counts["TRAIN"] + counts["TEST"] == 0:
        raise ConfigError(f"export: {dataset} has no samples in its splits")
    require_listed_samples(dataset, "export")
    for s in samples:
        _check_meta(Path(s["sample"]))
    for src in dict.fromkeys(src for src, _, _ in jobs):
        _check_source(src)
    if resampled:
        _check_useful_size(jobs[0][0], scale, crop_hw)
    record = {
        "layout": "sceneflow",
        "dataset": str(dataset.resolve()),
        "image": image,
        "files": "resampled copies" if resampled else ("copies" if copy else "relative symlinks"),
        "passes": list(passes),
        "scale": scale,
        "crop_hw": list(crop_hw) if crop_hw is not None else None,
        "disparity": "as generated" if not resampled else
                     "nearest source pixel x (scaled width / width); +inf = no GT; a crop leaves it unchanged",
        "splits": {"TRAIN": "train", "TEST": "val + test"},
        "counts": counts,
        "igev_root": str((out / "FlyingThings3D").resolve()),
        "raft_stereo_root": str(out.resolve()),
        "samples": samples,
    }
    with atomic_output_dir(out, "--out", command="export", replace=replace) as tmp:
        for src, _, rel in jobs:
            if resampled:
                _write_resampled(src, tmp / rel, scale, crop_hw)
            else:
                _place(src, tmp / rel, copy)
        write_json(tmp / "export.json", record)
    return record
