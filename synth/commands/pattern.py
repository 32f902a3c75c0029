"""``synth pattern``: write the projected RGB phase speckle and report its quality.

Example::

    synth pattern --out out/pattern
    synth pattern --config render_configs/paper.yaml --out out/pattern --max-disp 192
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from synth.config_base import validation_error_to_config_error
from synth.rig.pattern import PatternQuality, make_pattern, pattern_quality, save_pattern
from synth.rig.config import PatternConfig

DEFAULT_WINDOW_PX = 11
DEFAULT_MIN_DISP_PX = 0
DEFAULT_MAX_DISP_PX = 256


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register the ``pattern`` subcommand on an ``argparse`` subparsers object."""
    p = subparsers.add_parser(
        "pattern",
        help="write the projected RGB phase speckle pattern and report its quality",
        description=(
            "Build the RGB phase speckle pattern (paper eqs. 1-3), write pattern.png, "
            "pattern_phase.exr, pattern_phase.npy and pattern.yaml into --out, and print its "
            "phase histogram and how unique its windows are along a row over the disparity "
            "search range."
        ),
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument(
        "--config",
        metavar="YAML",
        type=Path,
        default=None,
        help=(
            "a synth config (render_configs/*.yaml, a dataset's config.yaml: its pattern section and "
            "projector response) or a bare pattern mapping (width_px, cell_px, scramble, ...); "
            "default: the built-in defaults"
        ),
    )
    p.add_argument("--out", metavar="DIR", type=Path, required=True, help="output folder")
    p.add_argument(
        "--window",
        metavar="PX",
        type=int,
        default=DEFAULT_WINDOW_PX,
        help="side of the square ZNCC matching window, projector pixels",
    )
    p.add_argument(
        "--min-disp",
        metavar="PX",
        type=int,
        default=DEFAULT_MIN_DISP_PX,
        help="smallest shift searched along a row, projector pixels",
    )
    p.add_argument(
        "--max-disp",
        metavar="PX",
        type=int,
        default=DEFAULT_MAX_DISP_PX,
        help="largest shift searched along a row, projector pixels",
    )
    return p


def load_pattern_config(path: Path | None) -> tuple[PatternConfig, Any]:
    """The :class:`PatternConfig` (and the projector response it is built for) of ``--config``.

    The file is either a full ``synth generate`` config (any shipped ``render_configs/*.yaml``
    or a dataset's ``config.yaml``; validated whole, its ``pattern`` section and
    ``rig.projector.response`` are used) or a bare pattern mapping (``width_px``, ``cell_px``,
    ...). Without a file: the built-in defaults.

    Raises
    ------
    ConfigError
        When the file cannot be read or parsed, or the config is invalid.
    """
    from synth.config import GenerateConfig, load_config, read_yaml

    if path is None:
        cfg = load_config(None)
        return cfg.pattern, cfg.rig.projector.response
    data = read_yaml(path)
    keys = set(data)
    full, bare = set(GenerateConfig.model_fields), set(PatternConfig.model_fields)
    if "pattern" in keys or (keys <= full and keys - bare):
        cfg = load_config(path)
        return cfg.pattern, cfg.rig.projector.response
    try:
        return PatternConfig.model_validate(data), None
    except ValidationError as exc:
        raise validation_error_to_config_error(exc, PatternConfig, str(path)) from None


def _histogram_chart(q: PatternQuality, width: int = 40) -> list[str]:
    peak = max(int(q.hist_counts.max()), 1)
    total = max(int(q.hist_counts.sum()), 1)
    lines = []
    for lo, hi, n in zip(q.hist_edges_rad[:-1], q.hist_edges_rad[1:], q.hist_counts):
        bar = "#" * int(round(width * int(n) / peak))
        lines.append(
            f"  ({math.degrees(lo):+7.1f}, {math.degrees(hi):+7.1f}] deg "
            f"{100.0 * int(n) / total:5.2f}% {bar}"
        )
    return lines


def format_report(q: PatternQuality, cfg: PatternConfig) -> str:
    """A readable text report of :func:`synth.rig.pattern.pattern_quality`'s figures."""
    ratio_txt = "inf (a bin is empty)" if math.isinf(q.hist_max_min_ratio) else (
        f"{q.hist_max_min_ratio:.3f}"
    )
    lines = [
        f"pattern {cfg.width_px}x{cfg.height_px} px, cell {cfg.cell_px} px, "
        f"scramble {cfg.scramble!r}, period {cfg.period_cells:g} cells, seed {cfg.seed}",
        "",
        f"phase histogram ({q.hist_counts.size} bins over (-180, 180] deg; "
        f"{q.n_phase_levels} distinct phase levels):",
        *_histogram_chart(q),
        f"  flatness: max/min bin = {ratio_txt}, KL to uniform = {q.hist_kl_bits:.4f} bits",
        "",
        f"row uniqueness: {q.n_windows} windows of {q.window_px}x{q.window_px} px, "
        f"shifts {q.min_disp_px}..{q.max_disp_px} px (|s| <= {cfg.cell_px} px is the true peak)",
        f"  best/second-best ZNCC: median {q.ratio_median:.3f}, 5th percentile {q.ratio_p5:.3f}",
        f"  second-best ZNCC: median {q.second_best_median:.3f}",
        f"  ambiguous (second best > {q.ambiguous_zncc:g}): {100.0 * q.ambiguous_fraction:.1f}%",
    ]
    if q.n_flat_windows:
        lines.append(f"  flat windows left out: {q.n_flat_windows}")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    """Write the pattern into ``args.out`` and print its quality report."""
    from synth.io.atomic import atomic_output_dir

    cfg, response = load_pattern_config(args.config)
    pattern = make_pattern(cfg, response)
    quality = pattern_quality(
        pattern,
        window_px=args.window,
        min_disp_px=args.min_disp,
        max_disp_px=args.max_disp,
    )
    with atomic_output_dir(args.out, "--out", merge=True) as tmp:
        names = save_pattern(pattern, tmp)
    print(format_report(quality, cfg))
    print("")
    print(f"wrote {', '.join(names.values())} into {args.out}")
    return 0
