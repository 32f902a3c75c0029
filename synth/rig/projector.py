"""The projector as a device: response curve, black level, gains, DLP colour sequence and lens.

Between the pattern file and the light on the scene, a consumer DLP LED projector (the paper's
XGIMI Z6X)

* maps each primary's drive value ``p`` (0..1, the pattern file) to light through a response
  curve ``f`` (gamma-like; :data:`PROJECTOR_RESPONSES`) above a black level set by its contrast
  ratio, times a per-primary gain: ``r_k = gain_k (black + (1 - black) f_k(p_k))``, relative to
  the primary's full white (``rig.projector.power_w``). ``pattern.precompensate`` writes
  ``f⁻¹`` of the ideal pattern into the file, as a careful user does;
* shows its primaries one after another (:func:`sequence_gains`): within each colour cycle the R,
  G and B LEDs take turns, so a camera exposure that is not a whole number of cycles collects
  each primary's light for a slightly different share of its on-time. The share is a gain per
  primary, applied after rendering (the passes are stored per primary);
* has a lens (:class:`ProjectorOpticsConfig`) with a finite depth of field (a thin lens: a scene
  point receives the pattern averaged over the circle of confusion at its distance, rendered by
  :mod:`synth.render.projector`), lateral chromatic aberration per primary and radial distortion
  (warps of the slide, evaluated in the projector texture).

The GT never sees any of this, and the pattern phase saved with a dataset stays the ideal one.

Defaults (labelled approximations; no XGIMI Z6X was measured):

* response ``gamma`` 2.2 (consumer video projectors follow BT.1886/sRGB-like display gammas
  near 2.2 in their standard picture modes); ``contrast_ratio`` 1000 (full-on/full-off of
  small LED DLPs, datasheets 600-1500:1); gains 1;
* sequence ``dlp``: 60 Hz input, 4 colour cycles per frame (240 Hz, the colour rate of TI's LED
  DLP controllers), segments R 0.32, G 0.40, B 0.28 of each cycle (green longest, as LED DLPs
  balance the white point), the start phase of the exposure random per sample;
* lens ``thinlens`` f/1.8 (pico-projector lenses: f/1.7-2.0) with the focal length of a 1.2
  throw ratio on a 0.23" DMD (5.1 mm wide: 6.1 mm), focused at 0.75 m (the harmonic mean of the
  working range, where the blur is equal at 0.5 m and 1.5 m: 3.5 projector pixels), lateral
  colour (R, G, B) = (400, 0, -500) ppm, radial distortion k1 = 0.02 (slight pincushion).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from collections.abc import Callable
from typing import Any

import numpy as np
import numpy.typing as npt

from synth.rig.config import PRIMARIES, ProjectorResponseConfig, ProjectorSequenceConfig
from synth.errors import ConfigError
from synth.registry import Registry

__all__ = [
    "PROJECTOR_RESPONSES",
    "PROJECTOR_SEQUENCES",
    "ProjectorResponseConfig",
    "ProjectorSequenceConfig",
    "displayed_emission",
    "drive_to_emission",
    "emission_to_drive",
    "quantisation_phase_error_rad",
    "quantise_drive",
    "load_response_lut",
    "response_lut",
    "bitplane_emission",
    "bitplane_exposure",
    "bitplane_timeline",
    "emission_to_bitplane_level",
    "sequence_gains",
]

F32Array = npt.NDArray[np.float32]


# --------------------------------------------------------------------------------------------
# Response: drive -> relative light per primary
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ResponseModel:
    """A response curve family: ``forward(p, cfg, k)`` maps drive 0..1 to relative light 0..1
    (f(0) = 0, f(1) = 1, monotone) for primary k, ``inverse`` undoes it."""

    forward: Any
    inverse: Any
    identity: bool = False


def _gamma_of(cfg: ProjectorResponseConfig, k: int) -> float:
    g = cfg.gamma
    return float(g[k]) if isinstance(g, tuple) else float(g)


@functools.lru_cache(maxsize=8)
def load_response_lut(name: str) -> tuple[np.ndarray, np.ndarray]:
    """A per-primary response table from ``spectra/``: (drive [N] 0..1, light [N, 3] 0..1), the
    columns ``drive, r, g, b`` of the CSV ``name`` (header as the spectra tables: name, kind,
    provenance, units). Monotone increasing from (0, 0) to (1, 1) per primary."""
    from synth.rig.spectra import spectra_dir

    path = spectra_dir() / f"{name}.csv"
    if not path.is_file():
        avail = sorted(p.stem for p in spectra_dir().glob("projector_response_*.csv"))
        raise ConfigError(f"rig.projector.response.lut: no table {name!r} in {spectra_dir()}; available: {avail}")
    rows = []
    header_cols = None
    for line in path.read_text(encoding="utf-8").splitlines():
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        if header_cols is None:
            header_cols = [c.strip() for c in s.split(",")]
            continue
        rows.append([float(x) for x in s.split(",")])
    if header_cols != ["drive", "r", "g", "b"]:
        raise ConfigError(f"{path}: a response table has the columns drive,r,g,b; got {header_cols}")
    a = np.asarray(rows, dtype=np.float64)
    drive, light = a[:, 0], a[:, 1:4]
    _check_lut_rows(drive, light, str(path))
    drive.setflags(write=False)
    light.setflags(write=False)
    return drive, light


LutRows = tuple[tuple[float, float, float, float], ...]


def _check_lut_rows(drive: np.ndarray, light: np.ndarray, where: str) -> None:
    if (drive.shape[0] < 2 or np.any(np.diff(drive) <= 0) or np.any(np.diff(light, axis=0) < 0)
            or abs(drive[0]) > 1e-12 or abs(drive[-1] - 1) > 1e-12
            or np.any(np.abs(light[0]) > 1e-12) or np.any(np.abs(light[-1] - 1) > 1e-12)):
        raise ConfigError(f"{where}: the response must rise monotonically from (0, 0) to (1, 1) in every primary")


@functools.lru_cache(maxsize=8)
def response_lut(lut: str | LutRows) -> tuple[np.ndarray, np.ndarray]:
    """(drive [N], light [N, 3]) of ``rig.projector.response.lut``: a table name in ``spectra/``
    (:func:`load_response_lut`) or inline rows ``(drive, r, g, b)`` (as ``synth fit`` writes a
    measured curve into its ``fitted.yaml``)."""
    if isinstance(lut, str):
        return load_response_lut(lut)
    a = np.asarray(lut, dtype=np.float64)
    drive, light = a[:, 0].copy(), a[:, 1:4].copy()
    drive.setflags(write=False)
    light.setflags(write=False)
    return drive, light


PROJECTOR_RESPONSES: Registry[ResponseModel] = Registry("projector response model")
PROJECTOR_RESPONSES.add("linear", ResponseModel(lambda p, cfg, k: p, lambda y, cfg, k: y, identity=True))
PROJECTOR_RESPONSES.add("gamma", ResponseModel(
    lambda p, cfg, k: np.power(np.clip(p, 0.0, 1.0), _gamma_of(cfg, k)),
    lambda y, cfg, k: np.power(np.clip(y, 0.0, 1.0), 1.0 / _gamma_of(cfg, k))))
PROJECTOR_RESPONSES.add("lut", ResponseModel(
    lambda p, cfg, k: np.interp(p, response_lut(cfg.lut)[0], response_lut(cfg.lut)[1][:, k]),
    lambda y, cfg, k: np.interp(y, response_lut(cfg.lut)[1][:, k], response_lut(cfg.lut)[0])))


def drive_to_emission(drive: npt.ArrayLike, cfg: ProjectorResponseConfig) -> F32Array:
    """Relative emitted light of each primary, ``black + (1 - black) f_k(p_k)`` (float32
    ``[..., 3]``), for drive values ``[..., 3]`` in 0..1; the identity curve returns the input
    (bit for bit). The per-primary gains are not included (they scale the rendered passes)."""
    d = np.asarray(drive)
    if cfg.is_identity_curve:
        return d
    model = PROJECTOR_RESPONSES.get_method(cfg.model, key="rig.projector.response.model")
    b = cfg.black_level
    out = np.empty(d.shape, dtype=np.float64)
    for k in range(3):
        out[..., k] = b + (1.0 - b) * model.forward(d[..., k].astype(np.float64), cfg, k)
    return out.astype(np.float32)


def emission_to_drive(light: npt.ArrayLike, cfg: ProjectorResponseConfig) -> np.ndarray:
    """The drive that makes the response curve emit ``light`` (``f⁻¹``, float64 ``[..., 3]``):
    the precompensation of ``pattern.precompensate``. The black level stays (a constant the
    pattern cannot remove; PPN cancels an offset equal in the three channels)."""
    y = np.asarray(light, dtype=np.float64)
    model = PROJECTOR_RESPONSES.get_method(cfg.model, key="rig.projector.response.model")
    out = np.empty(y.shape, dtype=np.float64)
    for k in range(3):
        out[..., k] = model.inverse(y[..., k], cfg, k)
    return np.clip(out, 0.0, 1.0)


def quantise_drive(drive: npt.ArrayLike, bit_depth: int | None) -> np.ndarray:
    """The drive the projector displays: ``round(p (2^b - 1)) / (2^b - 1)`` (half to even; the
    8-bit input of a projector, ``rig.projector.bit_depth``), float32; ``None`` hands the drive
    back untouched (a continuous drive)."""
    if bit_depth is None:
        return np.asarray(drive)
    n = float(2 ** int(bit_depth) - 1)
    d = np.clip(np.asarray(drive, dtype=np.float64), 0.0, 1.0)
    return (np.round(d * n) / n).astype(np.float32)


def displayed_emission(drive: npt.ArrayLike, projector: Any) -> F32Array:
    """What the projector emits per primary for the pattern's drive, relative to its full white
    (float32 ``[..., 3]``): the drive shown at ``projector.bit_depth`` (:func:`quantise_drive`),
    then the response curve and black level (:func:`drive_to_emission`). ``projector``: a
    :class:`synth.rig.config.ProjectorConfig`."""
    shown = quantise_drive(drive, projector.bit_depth)
    seq = projector.sequence
    if not seq.renders_bitplanes:
        return drive_to_emission(shown, projector.response)
    # a DLP shows linear light as pulse-width modulation: the light at the DMD's levels
    levels = emission_to_bitplane_level(drive_to_light(shown, projector.response), seq)
    b = projector.response.black_level
    return (b + (1.0 - b) * levels / float(2**seq.bitplanes - 1)).astype(np.float32)


def drive_to_light(drive: npt.ArrayLike, cfg: ProjectorResponseConfig) -> np.ndarray:
    """The response curve alone, ``f_k(p_k)`` (float64 ``[..., 3]``, 0..1, no black level)."""
    d = np.asarray(drive, dtype=np.float64)
    model = PROJECTOR_RESPONSES.get_method(cfg.model, key="rig.projector.response.model")
    out = np.empty(d.shape, dtype=np.float64)
    for k in range(3):
        out[..., k] = model.forward(d[..., k], cfg, k)
    return out


def quantisation_phase_error_rad(bit_depth: int, response: ProjectorResponseConfig, a: float = 0.5, b: float = 0.5,
                                 precompensate: bool = True, n_phi: int = 4096) -> float:
    """The RMS three-step phase error of showing the drive at ``bit_depth`` bits, in closed form.

    Each primary's displayed drive is off by ``e_k``, uniform on ``±q/2`` (``q = 1/(2^b - 1)``,
    variance ``q²/12``), independent between primaries. Through the response the light is off by
    ``(1 - black) f'(p_k) e_k``, and the three-step decoder (emitted light ``I_k = A + B cos(φ + δ_k)``,
    ``δ_k = 2π/3, 0, -2π/3`` for R, G, B in the order of :func:`synth.rig.pattern.phase_to_rgb`) moves by
    ``∂φ/∂I_k = -(2 / 3B) sin(φ + δ_k)``, so

        σ²(φ) = (q² / 12) · (4 / 9B²) · Σ_k sin²(φ + δ_k) f'(p_k)²,   B = (1 - black) · b_light,

    averaged over φ (the scrambled pattern takes every phase equally). For a linear response
    (``f' = 1``, ``B = b``) it is ``q / (b √18)``: 1.85 mrad at 8 bits, b = 0.5. With
    ``precompensate`` the light is the ideal ``a + b cos`` and ``p_k = f⁻¹(I_k)``, so
    ``f'(p_k) = 1 / (f⁻¹)'(I_k)``; without it ``p_k = a + b cos`` and the light is ``f(p_k)``
    (its own phase error, :mod:`tests.test_projector`, comes on top; this is the part the bit
    depth adds, to first order). The black level cancels. Derivatives by central differences
    (step 1e-6) of :data:`PROJECTOR_RESPONSES`.
    """
    q = 1.0 / (2 ** int(bit_depth) - 1)
    phi = (np.arange(n_phi) + 0.5) / n_phi * 2.0 * np.pi
    shifts = np.array([2.0 * np.pi / 3.0, 0.0, -2.0 * np.pi / 3.0])  # R, G, B
    model = PROJECTOR_RESPONSES.get_method(response.model, key="rig.projector.response.model")
    h = 1e-6
    total = np.zeros_like(phi)
    for k in range(3):
        c = np.cos(phi + shifts[k])
        if precompensate:
            light = a + b * c
            p = model.inverse(light, response, k)
            amp = b
        else:
            p = a + b * c
            amp = None
        dp = np.clip(p + h, 0, 1) - np.clip(p - h, 0, 1)
        slope = (model.forward(np.clip(p + h, 0, 1), response, k) - model.forward(np.clip(p - h, 0, 1), response, k)) / dp
        if amp is None:  # the light's own first harmonic amplitude (the decoder's B)
            lk = model.forward(p, response, k)
            amp = 2.0 * float(np.mean(lk * c))
        total += np.sin(phi + shifts[k]) ** 2 * slope**2 / amp**2
    var = q * q / 12.0 * 4.0 / 9.0 * total
    return float(np.sqrt(np.mean(var)))


# --------------------------------------------------------------------------------------------
# DLP colour sequence
# --------------------------------------------------------------------------------------------


def _on_time(seq: ProjectorSequenceConfig, t0_s: float, t1_s: float) -> np.ndarray:
    """Seconds each primary (R, G, B) is on within [t0, t1]: whole cycles plus the partial ones."""
    cyc = seq.cycle_s
    bounds = np.cumsum([0.0] + [f for _, f in seq.segments])

    def cumulative(t: float) -> np.ndarray:  # on-time of each primary in [0, t]
        n, r = divmod(t / cyc, 1.0)
        c = np.zeros(3)
        for (p, f), s, e in zip(seq.segments, bounds[:-1], bounds[1:]):
            c[PRIMARIES.index(p)] += n * f + min(max(r - s, 0.0), e - s)
        return c * cyc

    return cumulative(t1_s) - cumulative(t0_s)


SequenceFn = Callable[[ProjectorSequenceConfig, float, float], np.ndarray]
#: ``fn(seq, exposure_s, start_phase) -> gains (R, G, B)``
PROJECTOR_SEQUENCES: Registry[SequenceFn] = Registry("projector sequence model")


@PROJECTOR_SEQUENCES.register("continuous")
def _continuous(seq: ProjectorSequenceConfig, exposure_s: float, start_phase: float) -> np.ndarray:
    return np.ones(3)


@PROJECTOR_SEQUENCES.register("dlp")
def _dlp(seq: ProjectorSequenceConfig, exposure_s: float, start_phase: float) -> np.ndarray:
    t0 = start_phase / seq.frame_rate_hz
    return _on_time(seq, t0, t0 + exposure_s) / (seq.duty() * exposure_s)


@PROJECTOR_SEQUENCES.register("dlp_bitplane")
def _dlp_bitplane(seq: ProjectorSequenceConfig, exposure_s: float, start_phase: float) -> np.ndarray:
    # the render carries the exposure's light per pixel (bitplane_emission): nothing after it
    return np.ones(3)


def bitplane_timeline(seq: ProjectorSequenceConfig) -> list[tuple[float, float, int, int]]:
    """The bit-planes of one colour cycle: ``(start, end, primary k, plane j)`` as fractions of the
    cycle. Each segment ``(primary, f)`` shows that primary's ``b = seq.bitplanes`` planes in
    ``seq.bitplane_order``, plane j lasting ``f · 2^j / (2^b - 1)`` of the cycle (binary-weighted
    pulse-width modulation: a level L is on during the planes of its set bits)."""
    b = seq.bitplanes
    order = range(b - 1, -1, -1) if seq.bitplane_order == "msb_first" else range(b)
    out, t = [], 0.0
    for p, f in seq.segments:
        k = PRIMARIES.index(p)
        for j in order:
            d = f * 2.0**j / (2.0**b - 1.0)
            out.append((t, t + d, k, j))
            t += d
    return out


def bitplane_exposure(seq: ProjectorSequenceConfig, exposure_s: float, start_phase: float) -> tuple[np.ndarray, np.ndarray]:
    """``(O [3, b], on [3])``: seconds of each bit-plane j of each primary k inside the exposure
    ``[t0, t0 + exposure_s]`` (``t0 = start_phase / frame_rate_hz``), and each primary's on-time.
    Raises :class:`ConfigError` naming ``camera.sensor.exposure_s`` for an exposure shorter than
    every bit-plane (it holds no whole plane whatever its start: the collected light is then a
    sliver of one plane, not a level)."""
    cyc = seq.cycle_s
    planes = bitplane_timeline(seq)
    shortest = min(e - s for s, e, _, _ in planes) * cyc
    if exposure_s < shortest:
        raise ConfigError(f"camera.sensor.exposure_s: {exposure_s:g} s holds no whole bit-plane of "
                          f"rig.projector.sequence (model dlp_bitplane: the shortest plane lasts {shortest:.3g} s)")
    t0 = float(start_phase) / seq.frame_rate_hz
    t1 = t0 + exposure_s
    o = np.zeros((3, seq.bitplanes))
    n0, n1 = int(np.floor(t0 / cyc)), int(np.floor(t1 / cyc))
    whole = max(n1 - n0 - 1, 0)  # cycles strictly inside the exposure
    for s, e, k, j in planes:
        o[k, j] += whole * (e - s) * cyc
        for n in {n0, n1}:
            a, z = (n + s) * cyc, (n + e) * cyc
            o[k, j] += max(0.0, min(z, t1) - max(a, t0))
    on = _on_time(seq, t0, t1)
    return o, on


def emission_to_bitplane_level(light: npt.ArrayLike, seq: ProjectorSequenceConfig) -> np.ndarray:
    """The DMD level of relative light ``light`` (0..1, before the black level): ``round(l (2^b - 1))``,
    int64."""
    n = 2**seq.bitplanes - 1
    return np.rint(np.clip(np.asarray(light, dtype=np.float64), 0.0, 1.0) * n).astype(np.int64)


def bitplane_emission(levels: np.ndarray, seq: ProjectorSequenceConfig, black_level: float, exposure_s: float,
                      start_phase: float) -> F32Array:
    """The light each pixel sends during one camera exposure, relative to what an exposure of the
    same length collects on average from full white (float32 ``[..., 3]``; the normalisation of
    :func:`sequence_gains`, so a whole number of colour cycles gives back the displayed light
    ``black + (1 - black) L / (2^b - 1)`` exactly)::

        ê_k = black · on_k / (d_k T) + (1 - black) · Σ_j bit_j(L_k) · O_kj / (d_k T)

    ``levels``: the DMD levels ``L_k`` (:func:`emission_to_bitplane_level`), ``O_kj`` the
    seconds of plane j of primary k inside the exposure (:func:`bitplane_exposure`), ``on_k``
    the primary's on-time (the black level leaks through the whole segment), ``d_k`` its duty
    and ``T = exposure_s``."""
    o, on = bitplane_exposure(seq, exposure_s, start_phase)
    norm = seq.duty() * exposure_s
    lv = np.asarray(levels, dtype=np.int64)
    out = np.empty(lv.shape, dtype=np.float64)
    for k in range(3):
        acc = np.zeros(lv.shape[:-1])
        for j in range(seq.bitplanes):
            acc += ((lv[..., k] >> j) & 1) * o[k, j]
        out[..., k] = (black_level * on[k] + (1.0 - black_level) * acc) / norm[k]
    return out.astype(np.float32)


#: relative tolerance below which a colour-sequence gain is 1 (float64 sums of on-times over
#: whole cycles differ from 1 by a few 1e-16)
SEQUENCE_GAIN_EXACT = 1e-9


def sequence_gains(seq: ProjectorSequenceConfig, exposure_s: float, start_phase: float) -> np.ndarray:
    """Gain of each primary (R, G, B) for an exposure of ``exposure_s`` starting at ``start_phase``
    (fraction of a frame): its on-time inside the exposure over the on-time an exposure of the
    same length sees on average (``duty_k · exposure_s``). 1 for the 'continuous' model and for
    any exposure of a whole number of colour cycles; the rendered passes carry the average light
    (``power_w`` is the average radiant power of each primary). A gain within
    ``SEQUENCE_GAIN_EXACT`` of 1 (the rounding of the on-time sums over whole cycles) is exactly
    1, so a synchronised exposure leaves the frame the average light, bit for bit."""
    g = np.asarray(PROJECTOR_SEQUENCES.get_method(seq.model, key="rig.projector.sequence.model")(seq, exposure_s, start_phase),
                   dtype=np.float64)
    return np.where(np.abs(g - 1.0) <= SEQUENCE_GAIN_EXACT, 1.0, g)


# --------------------------------------------------------------------------------------------
# The lens
# --------------------------------------------------------------------------------------------



# --------------------------------------------------------------------------------------------
# The shipped response table
# --------------------------------------------------------------------------------------------

#: Per-primary display gammas of the shipped LUT: a projector calibrated to an sRGB-like
#: curve, with the small per-primary spread of factory calibrations.
RESPONSE_LUT_GAMMAS = (2.30, 2.20, 2.10)


def _srgb_eotf(p: np.ndarray) -> np.ndarray:
    return np.where(p <= 0.04045, p / 12.92, ((p + 0.055) / 1.055) ** 2.4)


def response_lut_csv(n: int = 256) -> str:
    """The shipped ``projector_response_dlp_approx`` table: for 8-bit drive levels, the sRGB
    EOTF raised to ``γ_k / 2.2`` per primary (an approximation, not a measurement)."""
    drive = np.arange(n, dtype=np.float64) / (n - 1)
    cols = [_srgb_eotf(drive) ** (g / 2.2) for g in RESPONSE_LUT_GAMMAS]
    lines = [
        "# name: projector_response_dlp_approx",
        "# kind: approximation",
        "# provenance: PARAMETRIC APPROXIMATION of a consumer DLP LED projector's per-primary response "
        "(not measured); generated by synth.rig.projector.response_lut_csv "
        "(python -m synth.rig.projector --write-lut spectra/).",
        "# provenance: model: f_k(p) = sRGB_EOTF(p) ** (gamma_k / 2.2), gamma_k = "
        + ", ".join(f"{c} {g:g}" for c, g in zip("rgb", RESPONSE_LUT_GAMMAS)) + "; 256 drive levels.",
        "# units: drive 0..1 (8-bit level / 255) -> relative light of the primary 0..1 (before black level and gain)",
        "drive,r,g,b",
    ]
    for i in range(n):
        lines.append(f"{drive[i]:.8f}," + ",".join(f"{c[i]:.8f}" for c in cols))
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    import argparse
    import sys
    from pathlib import Path

    parser = argparse.ArgumentParser(prog="python -m synth.rig.projector",
                                     description="Regenerate the shipped projector response table (the phase error "
                                     "of the DLP colour sequence against exposure: python -m synth.bench.bitplane).")
    parser.add_argument("--write-lut", metavar="DIR", type=Path, help="output directory (spectra/)")
    args = parser.parse_args(argv)
    if args.write_lut is None:
        parser.error("give --write-lut DIR")
    args.write_lut.mkdir(parents=True, exist_ok=True)
    path = args.write_lut / "projector_response_dlp_approx.csv"
    path.write_text(response_lut_csv(), encoding="utf-8")
    print(path, file=sys.stdout)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
