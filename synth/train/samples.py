"""Sample folders of a dataset root as the trainer sees them (numpy only, no torch).

A *dataset root* is a folder with ``splits/{train,val,test}.txt`` and ``samples/NNNNNN/`` (see
:mod:`synth.dataset.writer`). A sweep writes one such root per variant (same layout, other images), so
everything here takes a list of roots; :func:`dataset_roots` expands a sweep folder into them.

``valid`` masks are built from named masks (:data:`MASK_NAMES`), combined with a logical AND:

``finite``  GT disparity is finite (a surface was hit); always included
``nocc``    ``mask{v}nocc.png``: seen by the other camera (non-occluded)
``lit``     ``mask{v}lit.png``: inside the projector frustum and not in its shadow
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from synth.errors import ConfigError, InputFileError
from synth.io import read_pfm, read_png

#: Mask names accepted by :func:`parse_masks` (``"all"`` is an alias of ``"finite"``).
MASK_NAMES = ("finite", "nocc", "lit")
_MASK_FILES = {"nocc": "mask{v}nocc.png", "lit": "mask{v}lit.png"}
_MASK_ALIASES = {"all": "finite", "noc": "nocc", "nonoccluded": "nocc"}

#: Stored 8-bit inputs: mode -> (left file, right file) patterns (``{v}`` = view 0/1).
STORED_INPUTS = {"rgb": "im{v}.png", "ppn": "ppn{v}.png"}

SPLIT_NAMES = ("train", "val", "test")


def parse_masks(masks: str | Iterable[str]) -> tuple[str, ...]:
    """Normalise a mask selection: ``"nocc+lit"``, ``"nocc,lit"`` or ``["nocc", "lit"]``.

    >>> parse_masks("lit+nocc")
    ('finite', 'nocc', 'lit')
    >>> parse_masks("all")
    ('finite',)
    """
    items = masks.replace(",", "+").split("+") if isinstance(masks, str) else list(masks)
    out = {"finite"}
    for m in items:
        m = _MASK_ALIASES.get(m.strip(), m.strip())
        if not m:
            continue
        if m not in MASK_NAMES:
            import difflib

            close = difflib.get_close_matches(m, MASK_NAMES, n=1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise ConfigError(f"masks: unknown mask {m!r} (choose from {', '.join(MASK_NAMES)}){hint}")
        out.add(m)
    return tuple(n for n in MASK_NAMES if n in out)


def dataset_roots(paths: str | Path | Sequence[str | Path]) -> list[Path]:
    """Dataset roots from one or several paths; a folder without ``splits/`` whose subfolders
    are dataset roots (a sweep output) expands into those subfolders, sorted by name."""
    items = [paths] if isinstance(paths, (str, Path)) else list(paths)
    if not items:
        raise ConfigError("roots: give at least one dataset root")
    roots: list[Path] = []
    for p in map(Path, items):
        if (p / "splits").is_dir():
            roots.append(p)
            continue
        subs = sorted(q for q in p.iterdir() if (q / "splits").is_dir()) if p.is_dir() else []
        if not subs:
            raise ConfigError(f"roots: {p} is neither a dataset root (no splits/) nor a sweep folder of them")
        roots.extend(subs)
    return roots


def read_split(root: str | Path, split: str) -> list[Path]:
    """Sample folders of ``split`` in ``root`` in the order of ``splits/{split}.txt``.

    Each line is ``left right disp`` relative to the root; the sample folder is the folder of
    the left image.
    """
    if split not in SPLIT_NAMES:
        raise ConfigError(f"split: {split!r} is not one of {', '.join(SPLIT_NAMES)}")
    from synth.io.text import read_text_file

    if not Path(root).is_dir():
        raise ConfigError(f"dataset {root}: not a folder (expected a synth dataset root)")
    f = Path(root) / "splits" / f"{split}.txt"
    if not f.exists():
        raise ConfigError(f"split: {f} does not exist (is {root} a synth dataset root?)")
    folders = []
    for lineno, line in enumerate(read_text_file(f, "split list").splitlines(), start=1):
        parts = line.split()
        if not parts:
            continue
        if os.path.isabs(parts[0]) or ".." in Path(parts[0]).parts:
            raise InputFileError(f"{f}:{lineno}: expected 'left right disp' paths inside the dataset, got {line[:120]!r}")
        folders.append((Path(root) / parts[0]).parent)
    return folders


@dataclass(frozen=True)
class GroundTruth:
    """GT of one view. ``disparity_px``: float32 [H, W], positive, +inf where no GT;
    ``valid``: bool [H, W], finite and passing every selected mask."""

    disparity_px: np.ndarray
    valid: np.ndarray


def load_ground_truth(folder: str | Path, view: int = 0, masks: Iterable[str] = ("finite",)) -> GroundTruth:
    """Disparity of view ``view`` (``disp{view}.pfm``) and its ``valid`` mask."""
    folder = Path(folder)
    disp = read_pfm(folder / f"disp{view}.pfm")
    valid = np.isfinite(disp) & (disp > 0)
    for m in parse_masks(masks):
        if m in _MASK_FILES:
            valid &= read_png(folder / _MASK_FILES[m].format(v=view)) > 127
    return GroundTruth(disp, valid)


def load_stored_pair(folder: str | Path, mode: str) -> tuple[np.ndarray, np.ndarray]:
    """The stored 8-bit pair of ``mode`` (``rgb``: im0/im1.png, ``ppn``: ppn0/ppn1.png),
    uint8 [H, W, 3] each (grey images are repeated to 3 channels)."""
    if mode not in STORED_INPUTS:
        raise ConfigError(f"input: {mode!r} is not a stored input ({', '.join(STORED_INPUTS)})")
    out = []
    for v in (0, 1):
        p = Path(folder) / STORED_INPUTS[mode].format(v=v)
        if not p.is_file():
            raise ConfigError(f"input {mode!r}: {p} is missing (was the dataset written with it?)")
        im = read_png(p)
        if im.ndim == 2:
            im = np.repeat(im[..., None], 3, axis=2)
        out.append(np.ascontiguousarray(im[..., :3]))
    return out[0], out[1]
