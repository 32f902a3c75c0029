"""RGB phase speckle: the projected pattern of the paper (§3.1, eqs. 1-3) and its quality metrics.

The pattern is built the way the paper builds it:

1. a phase map φ^p is laid out on a low-resolution grid of speckle *cells*
   (``cell_px`` × ``cell_px`` projector pixels each);
2. the phase map is scrambled (a registry of methods, :data:`SCRAMBLE_METHODS`). Scrambling φ
   *before* the encoding means that the three channels receive the same scrambling: every cell
   carries one pseudo-random phase, shared by R, G and B;
3. the three phase-shifted channels are encoded (:func:`phase_to_rgb`)::

       B = a + b cos(φ − 2π/3),   G = a + b cos φ,   R = a + b cos(φ + 2π/3);

4. the cell image is upsampled to the projector resolution by nearest neighbour (every cell is a
   constant block) and cropped to ``width_px`` × ``height_px``;
5. an optional permutation of the output channels is applied (the paper's "permutations of
   speckle patterns ... across channels").

Everything is pure numpy and deterministic from :class:`PatternConfig` (PCG64 seeded with
``seed``). Arrays are (R, G, B) in the last axis, rows first (``[H, W, 3]``).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Literal, TypeAlias

import numpy as np
from numpy.typing import NDArray

from synth.rig.config import PatternConfig
from synth.errors import ConfigError
from synth.registry import Registry

__all__ = [
    "SCRAMBLE_METHODS",
    "Pattern",
    "PatternConfig",
    "PatternQuality",
    "ScrambleMethod",
    "fringe_phase_cells",
    "make_pattern",
    "pattern_quality",
    "phase_to_rgb",
    "rgb_to_uint8",
    "save_pattern",
    "wrap_phase",
]

FloatArray: TypeAlias = NDArray[np.floating]
"""Any float array; shapes are given in the docstrings."""

ScrambleMethod: TypeAlias = Callable[
    [tuple[int, int], float, Literal["x", "y"], np.random.Generator], NDArray[np.float64]
]
"""``(shape_cells, period_cells, fringe_axis, rng) -> phase_cells`` (float64 [rows, cols], rad,
in (−π, π])."""

SCRAMBLE_METHODS: Registry[ScrambleMethod] = Registry("scramble method")
"""Ways to turn the cell grid into a pseudo-random phase map φ^p (before the RGB encoding)."""

_TWO_PI_3 = 2.0 * math.pi / 3.0


# --------------------------------------------------------------------------------------------
# Phase helpers and encoding (eqs. 1-3)
# --------------------------------------------------------------------------------------------


def wrap_phase(phase_rad: FloatArray) -> NDArray[np.float64]:
    """Wrap angles to the half-open interval (−π, π].

    >>> wrap_phase(np.array([np.pi, -np.pi, 3 * np.pi / 2])).round(4).tolist()
    [3.1416, 3.1416, -1.5708]
    """
    phase = np.asarray(phase_rad, dtype=np.float64)
    return math.pi - np.mod(math.pi - phase, 2.0 * math.pi)


def _phase_to_float32(phase_rad: NDArray[np.float64]) -> NDArray[np.float32]:
    """Round a wrapped phase to float32 while staying inside (−π, π].

    float32(π) is slightly larger than π and float32(−π) slightly smaller than −π, so the two
    ends are pulled in by one ulp.
    """
    out = phase_rad.astype(np.float32)
    hi = np.nextafter(np.float32(math.pi), np.float32(0.0))
    lo = np.nextafter(np.float32(-math.pi), np.float32(0.0))
    out[out.astype(np.float64) > math.pi] = hi
    out[out.astype(np.float64) <= -math.pi] = lo
    return out


def phase_to_rgb(phase_rad: FloatArray, a: float, b: float) -> NDArray[np.float64]:
    """Encode a phase map into the three phase-shifted channels (paper eqs. 1-3).

    Parameters
    ----------
    phase_rad
        φ^p, any shape ``[...]``, radians.
    a
        Background intensity a^p (0..1, display-referred projector drive).
    b
        Amplitude b^p (same units as ``a``).

    Returns
    -------
    ndarray
        float64 ``[..., 3]`` in (R, G, B) order: ``R = a + b cos(φ + 2π/3)``,
        ``G = a + b cos φ``, ``B = a + b cos(φ − 2π/3)``.

    Examples
    --------
    >>> phase_to_rgb(np.array([0.0]), a=0.5, b=0.5).round(6).tolist()
    [[0.25, 1.0, 0.25]]
    >>> phase_to_rgb(np.array(2 * np.pi / 3), a=0.5, b=0.5).round(6).tolist()
    [0.25, 0.25, 1.0]
    """
    phase = np.asarray(phase_rad, dtype=np.float64)
    r = a + b * np.cos(phase + _TWO_PI_3)
    g = a + b * np.cos(phase)
    bl = a + b * np.cos(phase - _TWO_PI_3)
    return np.stack([r, g, bl], axis=-1)


# --------------------------------------------------------------------------------------------
# Config
# --------------------------------------------------------------------------------------------


# --------------------------------------------------------------------------------------------
# Scramble methods: (shape_cells, period_cells, fringe_axis, rng) -> phase_cells
# --------------------------------------------------------------------------------------------


def fringe_phase_cells(
    shape_cells: tuple[int, int], period_cells: float, fringe_axis: Literal["x", "y"]
) -> NDArray[np.float64]:
    """Unscrambled fringe φ = 2π·x_cell / period_cells (or y_cell), wrapped to (−π, π].

    >>> fringe_phase_cells((1, 4), 4.0, "x").round(4).tolist()
    [[0.0, 1.5708, 3.1416, -1.5708]]
    """
    rows, cols = shape_cells
    if fringe_axis == "x":
        coord = np.broadcast_to(np.arange(cols, dtype=np.float64)[None, :], (rows, cols))
    else:
        coord = np.broadcast_to(np.arange(rows, dtype=np.float64)[:, None], (rows, cols))
    # Reduce the cell coordinate modulo the period first (exact in floating point), so that cells
    # one period apart get bit-identical phases.
    cycles = np.mod(coord, period_cells) / period_cells
    return np.ascontiguousarray(wrap_phase(2.0 * math.pi * cycles))


@SCRAMBLE_METHODS.register("none")
def _scramble_none(
    shape_cells: tuple[int, int],
    period_cells: float,
    fringe_axis: Literal["x", "y"],
    rng: np.random.Generator,
) -> NDArray[np.float64]:
    """The plain fringe (periodic, hence ambiguous for matching; a reference for tests)."""
    return fringe_phase_cells(shape_cells, period_cells, fringe_axis)


@SCRAMBLE_METHODS.register("permute_fringe")
def _scramble_permute_fringe(
    shape_cells: tuple[int, int],
    period_cells: float,
    fringe_axis: Literal["x", "y"],
    rng: np.random.Generator,
) -> NDArray[np.float64]:
    """The paper's scrambling: one random permutation of all cell positions of the fringe.

    The multiset of phases (hence the phase histogram) is exactly the fringe's.
    """
    fringe = fringe_phase_cells(shape_cells, period_cells, fringe_axis)
    order = rng.permutation(fringe.size)
    return fringe.reshape(-1)[order].reshape(fringe.shape)


@SCRAMBLE_METHODS.register("iid_uniform")
def _scramble_iid_uniform(
    shape_cells: tuple[int, int],
    period_cells: float,
    fringe_axis: Literal["x", "y"],
    rng: np.random.Generator,
) -> NDArray[np.float64]:
    """An i.i.d. uniform phase per cell in (−π, π] (``period_cells`` and the axis are unused)."""
    # uniform(0, 2π) is in [0, 2π), so π − u is in (−π, π].
    return math.pi - rng.uniform(0.0, 2.0 * math.pi, size=shape_cells)


# --------------------------------------------------------------------------------------------
# The pattern
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Pattern:
    """A projector pattern and the phase it encodes. Arrays are read-only.

    Attributes
    ----------
    rgb
        float32 ``[H, W, 3]``, (R, G, B) after ``channel_permutation``, 0..1 projector drive.
    phase_rad
        float32 ``[H, W]``, the exact φ^p of every projector pixel, radians in (−π, π]
        (``rgb`` is encoded from exactly these float32 values).
    config
        The config it was made from.
    """

    rgb: NDArray[np.float32]
    phase_rad: NDArray[np.float32]
    config: PatternConfig


def make_pattern(cfg: PatternConfig, response=None) -> Pattern:
    """Build the RGB phase speckle pattern described by ``cfg`` (deterministic from it).

    With ``cfg.precompensate`` the drive values are ``f⁻¹`` of the ideal pattern for the
    projector's ``response`` (:class:`synth.rig.projector.ProjectorResponseConfig`), which must then
    be given; ``phase_rad`` stays the ideal phase either way."""
    scramble = SCRAMBLE_METHODS.get_method(cfg.scramble, key="scramble")
    rng = np.random.default_rng(cfg.seed)
    phase_cells = scramble(cfg.shape_cells, cfg.period_cells, cfg.fringe_axis, rng)
    # Round φ to float32 first, so that phase_rad is exactly the phase that was encoded.
    phase_cells32 = _phase_to_float32(wrap_phase(phase_cells))
    rgb_cells = phase_to_rgb(phase_cells32, cfg.a, cfg.b)
    rgb_cells = rgb_cells[..., list(cfg.channel_permutation)]

    # Nearest-neighbour upsampling: each cell becomes a constant cell_px x cell_px block.
    h, w, c = cfg.height_px, cfg.width_px, cfg.cell_px
    phase = np.repeat(np.repeat(phase_cells32, c, axis=0), c, axis=1)[:h, :w]
    rgb = np.repeat(np.repeat(rgb_cells.astype(np.float32), c, axis=0), c, axis=1)[:h, :w]
    phase = np.ascontiguousarray(phase)
    rgb = np.ascontiguousarray(np.clip(rgb, 0.0, 1.0))
    if cfg.precompensate:
        if response is None:
            raise ConfigError("pattern.precompensate needs the projector's response (rig.projector.response)")
        from synth.rig.projector import emission_to_drive

        rgb = np.ascontiguousarray(emission_to_drive(rgb, response).astype(np.float32))
    phase.setflags(write=False)
    rgb.setflags(write=False)
    return Pattern(rgb=rgb, phase_rad=phase, config=cfg)


def rgb_to_uint8(rgb: FloatArray) -> NDArray[np.uint8]:
    """0..1 float RGB -> 8-bit, ``round(255·rgb)`` (half to even), clipped to 0..255.

    >>> rgb_to_uint8(np.array([0.0, 0.5, 1.0])).tolist()
    [0, 128, 255]
    """
    scaled = np.round(np.asarray(rgb, dtype=np.float64) * 255.0)
    return np.clip(scaled, 0, 255).astype(np.uint8)


def save_pattern(pattern: Pattern, out_dir: str | Path) -> dict[str, str]:
    """Write the pattern, its phase and its config into ``out_dir`` (created if missing).

    Files: ``pattern.png`` (8-bit RGB, ``round(255·rgb)``), ``pattern_phase.exr`` (float32, one
    channel named ``phase``, radians), ``pattern_phase.npy`` (float32 [H, W], radians) and
    ``pattern.yaml`` (the config as plain data).

    Returns
    -------
    dict
        ``{"png", "phase_exr", "phase_npy", "config"}`` -> file name inside ``out_dir``.
    """
    import cv2
    import OpenEXR
    import yaml

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    names = {
        "png": "pattern.png",
        "phase_exr": "pattern_phase.exr",
        "phase_npy": "pattern_phase.npy",
        "config": "pattern.yaml",
    }
    bgr = np.ascontiguousarray(rgb_to_uint8(pattern.rgb)[..., ::-1])  # cv2 wants BGR
    if not cv2.imwrite(str(out / names["png"]), bgr):
        raise OSError(f"cv2 could not write {out / names['png']}")
    phase = np.ascontiguousarray(pattern.phase_rad, dtype=np.float32)
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    OpenEXR.File(header, {"phase": phase}).write(str(out / names["phase_exr"]))
    np.save(out / names["phase_npy"], phase)
    with open(out / names["config"], "w", encoding="utf-8") as fh:
        yaml.safe_dump(pattern.config.model_dump(mode="json"), fh, sort_keys=False)
    return names


# --------------------------------------------------------------------------------------------
# Quality metrics
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class PatternQuality:
    """Phase histogram and row-wise uniqueness of a pattern (see :func:`pattern_quality`).

    Attributes
    ----------
    hist_edges_rad
        float64 ``[n_bins + 1]``, bin edges over (−π, π]; bin i is (edge_i, edge_i+1].
    hist_counts
        int64 ``[n_bins]``, projector pixels per phase bin.
    hist_max_min_ratio
        max / min bin count (1 is flat; ``inf`` when a bin is empty).
    hist_kl_bits
        KL divergence of the histogram to the uniform one, bits (0 is flat).
    n_phase_levels
        Number of distinct phase values in the pattern.
    window_px, min_disp_px, max_disp_px
        The parameters of the uniqueness search.
    second_best_zncc
        float64 ``[n_windows]``, best ZNCC over the wrong shifts, per sampled window.
    ratio
        float64 ``[n_windows]``, best / second-best ZNCC = 1 / max(second_best_zncc, 1e-6).
    ratio_median, ratio_p5
        Median and 5th percentile of ``ratio`` (higher is more unique).
    second_best_median
        Median of ``second_best_zncc``.
    ambiguous_fraction
        Fraction of windows whose second-best ZNCC exceeds ``ambiguous_zncc``.
    ambiguous_zncc
        The threshold used for ``ambiguous_fraction`` (0.9).
    n_flat_windows
        Sampled windows with zero variance, left out of the statistics.
    """

    hist_edges_rad: NDArray[np.float64]
    hist_counts: NDArray[np.int64]
    hist_max_min_ratio: float
    hist_kl_bits: float
    n_phase_levels: int
    window_px: int
    min_disp_px: int
    max_disp_px: int
    second_best_zncc: NDArray[np.float64]
    ratio: NDArray[np.float64]
    ratio_median: float
    ratio_p5: float
    second_best_median: float
    ambiguous_fraction: float
    ambiguous_zncc: float
    n_flat_windows: int

    @property
    def n_windows(self) -> int:
        """Number of windows the uniqueness statistics are over."""
        return int(self.ratio.size)


def _phase_histogram(phase_rad: FloatArray, n_bins: int) -> tuple[NDArray, NDArray]:
    """Counts over ``n_bins`` equal bins (edge_i, edge_i+1] covering (−π, π]."""
    edges = np.linspace(-math.pi, math.pi, n_bins + 1)
    phase = np.asarray(phase_rad, dtype=np.float64).ravel()
    idx = np.ceil((phase + math.pi) / (2.0 * math.pi) * n_bins).astype(np.int64) - 1
    counts = np.bincount(np.clip(idx, 0, n_bins - 1), minlength=n_bins).astype(np.int64)
    return edges, counts


def _normalised_windows(band: NDArray[np.float64], window_px: int) -> tuple[NDArray, NDArray]:
    """Zero-mean, unit-norm window vectors of a ``[window_px, W, 3]`` band.

    Returns ``(F, flat)``: F is ``[W - window_px + 1, 3·window_px²]``, so that the ZNCC of the
    windows at columns i and j is ``F[i] @ F[j]``; ``flat`` marks zero-variance windows (their
    row of F is zero).
    """
    win = np.lib.stride_tricks.sliding_window_view(band, window_px, axis=1)  # [w, X, 3, w]
    feats = win.transpose(1, 0, 3, 2).reshape(win.shape[1], -1)  # [X, w·w·3]
    feats = feats - feats.mean(axis=1, keepdims=True)
    norm = np.linalg.norm(feats, axis=1)
    flat = norm < 1e-9
    feats /= np.where(flat, 1.0, norm)[:, None]
    feats[flat] = 0.0
    return feats, flat


def pattern_quality(
    pattern: Pattern,
    window_px: int = 11,
    min_disp_px: int = 0,
    max_disp_px: int = 256,
    n_rows: int = 16,
    n_cols: int = 32,
    seed: int = 0,
    n_bins: int = 36,
    ambiguous_zncc: float = 0.9,
) -> PatternQuality:
    """Phase histogram and row-wise matching uniqueness of a pattern.

    Uniqueness is measured on the pattern itself, as a block matcher searching along a row would
    see it: for a ``window_px`` × ``window_px`` window at a sampled position (ZNCC over all three
    channels, one mean and one norm over the 3·window_px² values), every candidate window of the
    same row at column ``x − s`` for the shifts ``min_disp_px <= s <= max_disp_px`` is scored.
    The true match is s = 0 (ZNCC = 1 by construction); the second best is the maximum over the
    shifts with ``|s| > cell_px``. Shifts within one cell are left out on purpose: the shifted
    window still overlaps the same cells, so their high ZNCC is the width of the true peak, not
    an ambiguity. The ratio best / second-best is then ``1 / second_best`` (floored at 1e-6).

    Parameters
    ----------
    pattern
        The pattern.
    window_px
        Side of the square matching window, projector pixels (>= 2).
    min_disp_px, max_disp_px
        The shift range searched, projector pixels (integers, min <= max).
    n_rows, n_cols
        Sampled rows, and sampled window columns per row (so ``n_rows·n_cols`` windows).
    seed
        Seed of the sampling of the window positions.
    n_bins
        Bins of the phase histogram over (−π, π].
    ambiguous_zncc
        A window whose second-best ZNCC exceeds this is counted as ambiguous.

    Raises
    ------
    ConfigError
        When the window or the shift range does not fit the pattern or leaves no shift.
    """
    cell_px = pattern.config.cell_px
    h, w = pattern.phase_rad.shape
    if window_px < 2:
        raise ConfigError(f"window_px must be >= 2, got {window_px}")
    if window_px > min(h, w):
        raise ConfigError(f"window_px={window_px} does not fit the {w}x{h} pattern")
    if min_disp_px > max_disp_px:
        raise ConfigError(
            f"min_disp_px must be <= max_disp_px, got min_disp_px={min_disp_px}, "
            f"max_disp_px={max_disp_px}"
        )
    if n_rows < 1 or n_cols < 1:
        raise ConfigError(f"n_rows and n_cols must be >= 1, got n_rows={n_rows}, n_cols={n_cols}")
    if n_bins < 1:
        raise ConfigError(f"n_bins must be >= 1, got {n_bins}")

    shifts = np.arange(min_disp_px, max_disp_px + 1)
    shifts = shifts[np.abs(shifts) > cell_px]
    if shifts.size == 0:
        raise ConfigError(
            f"no shift in [min_disp_px={min_disp_px}, max_disp_px={max_disp_px}] is farther than "
            f"one cell (cell_px={cell_px}); widen the range"
        )
    n_x = w - window_px + 1  # window columns in a row
    # Reference columns x for which every candidate x - s is a whole window in the row.
    x_lo, x_hi = max(0, int(shifts.max())), n_x - 1 + min(0, int(shifts.min()))
    if x_lo > x_hi:
        raise ConfigError(
            f"the shift range [{min_disp_px}, {max_disp_px}] plus window_px={window_px} "
            f"does not fit the pattern width {w}"
        )

    edges, counts = _phase_histogram(pattern.phase_rad, n_bins)
    p = counts / counts.sum()
    nz = p > 0
    kl_bits = float(np.sum(p[nz] * np.log2(p[nz] * n_bins)))
    max_min = float(counts.max() / counts.min()) if counts.min() > 0 else math.inf
    n_levels = int(np.unique(pattern.phase_rad).size)

    rng = np.random.default_rng(seed)
    n_y = h - window_px + 1
    rows = np.sort(rng.choice(n_y, size=min(n_rows, n_y), replace=False))
    rgb = np.asarray(pattern.rgb, dtype=np.float64)
    second: list[NDArray] = []
    n_flat = 0
    for y in rows:
        feats, flat = _normalised_windows(rgb[y : y + window_px], window_px)
        n_avail = x_hi - x_lo + 1
        xs = x_lo + np.sort(rng.choice(n_avail, size=min(n_cols, n_avail), replace=False))
        keep = ~flat[xs]
        n_flat += int((~keep).sum())
        xs = xs[keep]
        if xs.size == 0:
            continue
        gram = feats[xs] @ feats.T  # [n, n_x]: ZNCC of each reference with every column
        zncc = np.take_along_axis(gram, xs[:, None] - shifts[None, :], axis=1)
        second.append(zncc.max(axis=1))
    second_best = np.concatenate(second) if second else np.zeros(0)
    if second_best.size == 0:
        raise ConfigError(
            "every sampled window is flat (zero variance); the pattern has no texture"
        )
    ratio = 1.0 / np.maximum(second_best, 1e-6)
    return PatternQuality(
        hist_edges_rad=edges,
        hist_counts=counts,
        hist_max_min_ratio=max_min,
        hist_kl_bits=kl_bits,
        n_phase_levels=n_levels,
        window_px=window_px,
        min_disp_px=min_disp_px,
        max_disp_px=max_disp_px,
        second_best_zncc=second_best,
        ratio=ratio,
        ratio_median=float(np.median(ratio)),
        ratio_p5=float(np.percentile(ratio, 5)),
        second_best_median=float(np.median(second_best)),
        ambiguous_fraction=float(np.mean(second_best > ambiguous_zncc)),
        ambiguous_zncc=ambiguous_zncc,
        n_flat_windows=n_flat,
    )
