"""Scoring a split: predictions from files or from a method, per mask set (numpy only).

Prediction files (PFM, left-view disparity in px, same size as the GT) are looked up for the
sample folder ``samples/NNNNNN`` as, in this order:

1. ``PRED/samples/NNNNNN/disp0.pfm`` (a dataset-shaped tree), then
2. ``PRED/NNNNNN.pfm`` (flat).

Non-finite predicted values count as errors of +inf (see :mod:`synth.train.metrics`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from synth.errors import ConfigError
from synth.io import read_calib
from synth.train.metrics import MetricAccumulator
from synth.train.samples import (
    load_ground_truth,
    load_stored_pair,
    parse_masks,
    read_split,
)

#: The mask sets ``synth eval`` reports by default: name -> masks ANDed into valid.
DEFAULT_MASK_SETS = {"all": ("finite",), "nocc": ("nocc",), "lit": ("lit",), "nocc+lit": ("nocc", "lit")}


def prediction_path(pred_dir: str | Path, sample_folder: str | Path) -> Path:
    """The prediction file of a sample (see the module docstring); ConfigError if none exists."""
    name = Path(sample_folder).name
    tried = [Path(pred_dir) / "samples" / name / "disp0.pfm", Path(pred_dir) / f"{name}.pfm"]
    for p in tried:
        if p.is_file():
            return p
    raise ConfigError(f"--pred: no prediction for sample {name}: tried {tried[0]} and {tried[1]}")


def sgbm_predictor(input_mode: str = "rgb", fill: bool = True, **kwargs: Any) -> Callable[[Path], np.ndarray]:
    """A predictor running :func:`~synth.train.baselines.sgbm_disparity` on a sample's stored
    ``rgb`` or ``ppn`` pair (cos/sin channels for ppn), searching ``[0, ndisp)`` of calib.txt."""
    from synth.train.baselines import sgbm_disparity

    channels = (0, 1) if input_mode == "ppn" else None

    def predict(folder: Path) -> np.ndarray:
        left, right = load_stored_pair(folder, input_mode)
        nd = int(read_calib(folder / "calib.txt")["ndisp"])
        return sgbm_disparity(left, right, nd, channels=channels, fill=fill, **kwargs)

    return predict


def evaluate_split(
    dataset: str | Path,
    split: str,
    predict: Callable[[Path], np.ndarray],
    mask_sets: dict[str, Sequence[str]] | None = None,
    max_disp: float | None = None,
) -> dict[str, Any]:
    """Score ``predict(sample_folder) -> float [H, W]`` over a split.

    Returns ``{"split", "num_samples", "max_disp", "metrics": {mask set: aggregate},
    "per_sample": [{"sample", "density", mask set: metrics}, ...]}``; the aggregates follow
    :class:`~synth.train.metrics.MetricAccumulator` (EPE averaged per image as IGEV does, threshold
    rates pooled over pixels, in percent). ``density`` is the finite share of the prediction on
    the ``all`` mask.
    """
    sets = {k: parse_masks(v) for k, v in (mask_sets or DEFAULT_MASK_SETS).items()}
    folders = read_split(dataset, split)
    if not folders:
        raise ConfigError(f"split {split!r} of {dataset} is empty")
    accs = {k: MetricAccumulator() for k in sets}
    per_sample = []
    for folder in folders:
        pred = np.asarray(predict(folder), dtype=np.float32)
        row: dict[str, Any] = {"sample": folder.name}
        for k, masks in sets.items():
            gt = load_ground_truth(folder, 0, masks)
            if pred.shape != gt.disparity_px.shape:
                raise ConfigError(f"prediction of {folder.name}: shape {pred.shape}, GT {gt.disparity_px.shape}")
            row[k] = accs[k].add(pred, gt.disparity_px, gt.valid, max_disp)
            if k == next(iter(sets)):
                row["density"] = float(np.isfinite(pred[gt.valid]).mean()) if gt.valid.any() else float("nan")
        per_sample.append(row)
    metrics = {k: a.result() for k, a in accs.items()}
    first = next(iter(sets))
    if metrics[first]["n_valid"] == 0:
        raise ConfigError(f"split {split!r} of {dataset}: no pixel with valid GT (mask set {first!r}: "
                          f"{'+'.join(sets[first])}) in its {len(folders)} sample(s); there is nothing to score")
    return {
        "dataset": str(Path(dataset).resolve()),
        "split": split,
        "num_samples": len(folders),
        "max_disp": max_disp,
        "mask_sets": {k: list(v) for k, v in sets.items()},
        "metrics": metrics,
        "per_sample": per_sample,
        "non_finite": "null in the JSON: not a finite number (a mask set without valid pixels has no metrics; "
                      "an EPE is +inf when a prediction is missing at a valid pixel)",
    }


def format_table(result: dict[str, Any]) -> str:
    """A plain-text table of :func:`evaluate_split`'s aggregates."""
    cols = [("epe", "EPE px"), ("d1", "D1 >3px %"), ("bad1", "bad-1 %"), ("bad2", "bad-2 %"),
            ("d1_kitti", "D1-KITTI %"), ("n_valid", "pixels")]
    head = f"{'mask':<10}" + "".join(f"{t:>12}" for _, t in cols)
    lines = [f"split {result['split']}: {result['num_samples']} samples", head, "-" * len(head)]
    empty = []
    for k, m in result["metrics"].items():
        if not m["n_valid"]:
            empty.append(k)
            lines.append(f"{k:<10}" + "".join(f"{'n/a':>12}" for _ in cols[:-1]) + f"{0:>12d}")
            continue
        cells = "".join(f"{m[c]:>12d}" if c == "n_valid" else f"{_num(m[c]):>12}" for c, _ in cols)
        lines.append(f"{k:<10}{cells}")
    if empty:
        lines.append(f"(n/a: no valid GT pixel under the mask set(s) {', '.join(empty)})")
    return "\n".join(lines)


def _num(x: float | None) -> str:
    """``1.2345`` as ``'1.2345'``; +inf (a prediction missing at a valid pixel) as ``'inf'``."""
    if x is None:
        return "n/a"
    return "inf" if x == float("inf") else ("n/a" if x != x else f"{x:.4f}")
