"""The phase error of the DLP colour sequence against exposure time (issue 21.3): models ``dlp``
(a uniform gain per primary) and ``dlp_bitplane`` (each pixel's bit-planes inside the exposure)
on the default pattern, as a markdown table::

    python -m synth.bench.bitplane [--set pattern.precompensate=true]
"""

from __future__ import annotations

import argparse
from typing import Any

import numpy as np

from synth.rig.projector import bitplane_emission, displayed_emission, emission_to_bitplane_level, sequence_gains


def bitplane_phase_error_curve(exposures_s: list[float], projector: Any, drive: np.ndarray, n_phases: int = 64,
                               a: float = 0.5, b: float = 0.5) -> list[dict[str, float]]:
    """RMS three-step phase error the colour sequence adds, per exposure time, over ``n_phases``
    start phases spread evenly over a frame, on the pixels of a pattern's ``drive`` [H, W, 3]:
    with model ``dlp`` (a uniform gain per primary) and ``dlp_bitplane`` (each pixel's bit-planes
    inside the window), both against the whole-cycle light (what a synchronised exposure sees),
    and the part of ``dlp_bitplane`` beyond the uniform gains (its phase minus that of ``dlp``: what
    no per-primary gain calibration removes).
    Evaluated on the pattern's distinct level triplets, weighted by their pixel counts."""
    from synth.camera.ppn import rgb_to_wrapped_phase

    seq_b = projector.sequence.model_copy(update={"model": "dlp_bitplane"})
    seq_d = projector.sequence.model_copy(update={"model": "dlp"})
    pcfg = projector.model_copy(update={"sequence": seq_b})
    whole = displayed_emission(drive, pcfg).astype(np.float64).reshape(-1, 3)
    uniq, counts = np.unique(whole, axis=0, return_counts=True)
    w = counts / counts.sum()
    black = projector.response.black_level
    levels = emission_to_bitplane_level((uniq - black) / (1.0 - black), seq_b)
    ref = rgb_to_wrapped_phase(uniq)
    rows = []
    for t in exposures_s:
        err_d, err_b, err_x = [], [], []
        for i in range(n_phases):
            phase = (i + 0.5) / n_phases
            g = sequence_gains(seq_d, t, phase)
            phi_d = rgb_to_wrapped_phase(uniq * g)
            phi_b = rgb_to_wrapped_phase(bitplane_emission(levels, seq_b, black, t, phase).astype(np.float64))
            err_d.append(np.angle(np.exp(1j * (phi_d - ref))))
            err_b.append(np.angle(np.exp(1j * (phi_b - ref))))
            err_x.append(np.angle(np.exp(1j * (phi_b - phi_d))))
        rms = [float(np.sqrt(np.mean([np.sum(w * e**2) for e in errs]))) for errs in (err_d, err_b, err_x)]
        rows.append({"exposure_s": t, "cycles": t / seq_b.cycle_s, "dlp_rad": rms[0], "dlp_bitplane_rad": rms[1],
                     "bitplane_beyond_gains_rad": rms[2]})
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m synth.bench.bitplane", description=__doc__.split("\n\n")[0])
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="config override, e.g. pattern.precompensate=true")
    args = parser.parse_args(argv)
    from synth.config import load_config
    from synth.rig.pattern import make_pattern

    cfg = load_config(None, args.set)
    pattern = make_pattern(cfg.pattern, cfg.rig.projector.response)
    c = cfg.rig.projector.sequence.cycle_s
    exposures = [0.25 * c, 0.5 * c, 0.75 * c, c, 1.5 * c, 2.5 * c, 4 * c, 4.5 * c, 8.5 * c, 12.5 * c, 24.5 * c]
    print("| exposure (ms) | colour cycles | dlp: uniform gains (mrad RMS) | dlp_bitplane (mrad RMS) "
          "| dlp_bitplane beyond the gains (mrad RMS) |")
    print("|---:|---:|---:|---:|---:|")
    for r in bitplane_phase_error_curve(exposures, cfg.rig.projector, pattern.rgb, a=cfg.pattern.a, b=cfg.pattern.b):
        print(f"| {r['exposure_s'] * 1e3:.3f} | {r['cycles']:.2f} | {r['dlp_rad'] * 1e3:.1f} "
              f"| {r['dlp_bitplane_rad'] * 1e3:.1f} | {r['bitplane_beyond_gains_rad'] * 1e3:.1f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
