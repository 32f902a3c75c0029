"""The paper's ground-truth method, simulated: Gray code + phase shift, decoded and triangulated.

The paper measures its ground truth by projecting Gray codes (§3.3). This module renders that
capture with the same projector, sensor and ISP as the dataset, decodes projector columns in both
cameras and turns them into a "measured" disparity that is compared with the exact GT: the
label noise of a Gray-code ground truth, as a function of ambient light, albedo and exposure.

Patterns (:func:`graycode_sequence`), all grey (equal drive in R, G, B):

* phase shift with period ``P`` projector pixels (a power of two): ``N`` steps
  ``p_n(x) = ½ + ½ cos(φ(x) − δ_n)``, ``φ(x) = 2π (x + ½)/P``, ``δ_n = 2πn/N``;
* a column Gray code of ``k₂ = ⌊(x + ½)/(P/2)⌋`` (half-period resolution), each bit with its
  inverse; the period index ``k₁ = k₂ >> 1`` and the shifted index ``k₂' = (k₂ + 1) >> 1`` give
  the complementary unwrapping that never reads a code at its own transition (Zhang et al.,
  "complementary Gray code"): ``k = k₂'`` for φ < π/2, ``k₁`` for π/2 ≤ φ < 3π/2, ``k₂' − 1``
  above; the column is ``x = P (k + φ/2π) − ½`` (sub-pixel);
* a white and a black (ambient only) frame, for the saturation and shadow checks.

With ``P = 4`` the code is the full 10-bit (+ phase) code of a 1280-wide projector; the default
chooses ``P`` from the camera footprint (:func:`auto_period_px`), because stripes narrower than a
few camera pixels are blurred away (at 1/3 scale one camera pixel covers 2.25 projector pixels).

Rendering, made affordable by linearity (every frame is a linear combination of a few *basis*
renders; the camera sees one static scene under many projector images):

* a grey pattern has one emission spectrum, the power-weighted white ``W(λ) = Σ_k P_k SPD_k(λ)``,
  so each basis image is rendered once per camera channel with ``W`` folded into the film band
  (:func:`grey_projector_renders`; no per-primary split, noise-free spectrally on neutral
  surfaces) — 3 renders per camera instead of 9 (``exact``);
* the phase steps are combinations of three basis images, constant (white), ``C = ½ + ½ cos φ``
  and ``S = ½ + ½ sin φ``: ``p_n = (½ − ½cos δ_n − ½sin δ_n)·1 + cos δ_n·C + sin δ_n·S``, exact
  because every basis render uses the same Monte Carlo samples (the pattern only scales the
  emitted radiance along identical paths);
* a Gray-code inverse is white − bit: ``n`` bits + white are rendered, not ``2n``;
* the ambient pass is rendered once (the standard pass of :func:`synth.render.passes.render_sample`),
  and ambient level, exposure and every other sensor knob are swept without re-rendering;
  albedo is re-rendered (interreflections make it non-linear in general).

Decoding and triangulation (:data:`TRIANGULATION_METHODS`): ``stereo`` (the paper's, default)
decodes the projector column in both cameras and, for every left pixel, finds the right pixel on
the same row with the same column (linear interpolation of the right column map between
neighbouring pixels), ``d = u_left − u_right``; ``projector`` intersects the left camera's ray
with the projector's column plane (``Z = (p_x − c_x) / ((u − c_x)/f_x − (x_p − c_xp)/f_p)``,
rig with camera and projector at z = 0), ``d = f_x B / Z``.
"""

from __future__ import annotations

import csv
import itertools
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import cv2
import numpy as np
from pydantic import Field, field_validator

from synth.config_base import RegistryName, StrictModel
from synth.errors import ConfigError
from synth.render.compile import (
    PHOTONS_PER_J_AT_REF,
    RadianceRender,
    SpectralInputs,
    build_meshes,
    compile_scene,
    normalised_support,
    qe_bands,
    sensor_dicts,
    sensor_index,
)
from synth.registry import Registry
from synth.render.projector import slide_warps
from synth.rig.geometry import StereoRig

#: failure classes of :func:`classify_failures` (uint8 codes of the failure map)
FAILURE_CLASSES: dict[str, int] = {
    "not_evaluated": 0,
    "ok": 1,
    "dark": 2,
    "specular": 3,
    "occlusion_edge": 4,
    "shadow_edge": 5,
    "other": 6,
}
#: BGR colours of the failure map PNG (written as RGB)
FAILURE_COLOURS_RGB: dict[str, tuple[int, int, int]] = {
    "not_evaluated": (0, 0, 0),
    "ok": (90, 160, 90),
    "dark": (40, 80, 255),
    "specular": (255, 230, 0),
    "occlusion_edge": (255, 120, 0),
    "shadow_edge": (170, 60, 255),
    "other": (230, 20, 20),
}
BAD_THRESHOLDS_PX = (0.5, 1.0, 2.0)

Sampler = Literal["grid", "ldsampler", "stratified", "independent", "multijitter"]


class GraycodeConfig(StrictModel):
    """The simulated Gray-code + phase-shift capture and its decoder."""

    phase_period_px: int | None = Field(
        None, ge=4, le=4096,
        description="phase period P in projector pixels (a power of two); None = auto from the camera footprint "
        "(smallest power of two >= 6 camera pixels); 4 = the full-resolution code",
    )
    phase_steps: int = Field(4, ge=3, le=16, description="N phase-shift steps")
    spp: int = Field(16, ge=1, le=4096, description="samples per pixel of every projector basis render")
    sampler: Sampler = Field(
        "grid", description="'grid' = non-jittered stratified sqrt(spp) x sqrt(spp) (the pixel's box integral "
        "without Monte Carlo noise on smooth patterns), or a Mitsuba sampler name",
    )
    capture: RegistryName("synth.studies.graycode:CAPTURE_METHODS") = Field("sensor", description="frames -> intensities: 'sensor' (sensor + ISP, as generate) or 'ideal' (mean electrons, no noise/mosaic/quantisation)")
    triangulation: RegistryName("synth.studies.graycode:TRIANGULATION_METHODS") = Field("stereo", description="'stereo' (left/right column matching, the paper's) or 'projector' (left camera + projector)")
    min_modulation: float = Field(0.004, gt=0, lt=1, description="decode only where the phase modulation b exceeds this (ISP linear, 1 = raw full scale)")
    dark_modulation: float = Field(0.02, gt=0, lt=1, description="a failure with modulation b below this is classified 'dark'")
    saturation_level: float = Field(0.98, gt=0, le=1, description="white frame at or above this fraction of full scale (raw, 3x3) = 'specular'")
    max_column_step: float = Field(4.0, gt=1, description="largest projector-column step between right neighbours, in camera-pixel footprints")
    edge_radius_px: int = Field(2, ge=0, le=16, description="pixels within this of an occlusion / shadow boundary are edge failures")
    fail_threshold_px: float = Field(1.0, gt=0, description="a measured pixel with |error| above this is a failure")
    metering_target: float = Field(0.45, gt=0, le=1, description="the operator's metering of the white frame (with "
                                   "camera.sensor.auto_exposure): the median lit pixel at this fraction of full scale ...")
    metering_max_saturated: float = Field(0.01, ge=0, lt=0.5, description="... unless more than this fraction of the lit "
                                          "pixels would saturate (the highlight limit, as the dataset's lit_median rule)")
    max_exposure_s: float = Field(1.0, gt=0, le=60, description="longest exposure of the capture (a static scene: not "
                                  "the dataset camera's frame-rate cap)")
    bracket_stops: tuple[float, ...] = Field(
        (-2.0, 0.0, 2.0), min_length=1, max_length=4,
        description="exposures of the capture relative to the metered one, in stops (factor 2^stop), each frame taken at "
        "every one and merged per pixel (merge_brackets: the longest exposure whose white frame is not saturated); "
        "(0,) = one exposure. A fixed exposure (auto_exposure off) is one exposure, as given")

    @field_validator("phase_period_px")
    @classmethod
    def _pow2(cls, v: int | None) -> int | None:
        if v is not None and v & (v - 1):
            raise ValueError(f"phase_period_px={v} must be a power of two (4, 8, 16, ...)")
        return v



# ---------------------------------------------------------------------------------------------
# Patterns
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class GraycodeSequence:
    """Basis drive images and the frames as linear combinations of them.

    ``basis``: name -> float32 [H, W] drive (0..1, grey); names ``white``, ``cos``, ``sin``,
    ``gray_00`` (MSB) ... ``gray_{n-1}``. ``frames``: frame name -> {basis name: weight}
    (``black`` is the empty combination: ambient only)."""

    width_px: int
    height_px: int
    period_px: int
    n_bits: int
    steps: int
    basis: dict[str, np.ndarray]
    frames: dict[str, dict[str, float]]

    @property
    def shifts_rad(self) -> np.ndarray:
        return 2.0 * np.pi * np.arange(self.steps) / self.steps


def auto_period_px(rig: StereoRig, min_camera_px: float = 6.0) -> int:
    """Smallest power of two >= 8 whose period spans ``min_camera_px`` camera pixels (the
    footprint ``f_p/f_x`` projector pixels per camera pixel does not depend on depth when the
    camera and the projector share the plane z = 0)."""
    footprint = rig.projector.fx_px / rig.left.fx_px
    return max(8, 1 << math.ceil(math.log2(min_camera_px * footprint)))


def binary_to_gray(k: np.ndarray) -> np.ndarray:
    """Reflected binary code of integers.

    >>> binary_to_gray(np.arange(8)).tolist()
    [0, 1, 3, 2, 6, 7, 5, 4]
    """
    k = np.asarray(k, dtype=np.int64)
    return k ^ (k >> 1)


def gray_to_binary(g: np.ndarray, n_bits: int) -> np.ndarray:
    """Inverse of :func:`binary_to_gray` for ``n_bits``-bit codes.

    >>> gray_to_binary(binary_to_gray(np.arange(8)), 3).tolist()
    [0, 1, 2, 3, 4, 5, 6, 7]
    """
    b = np.asarray(g, dtype=np.int64).copy()
    shift = 1
    while shift < n_bits:
        b ^= b >> shift
        shift <<= 1
    return b


def graycode_sequence(width_px: int, height_px: int, period_px: int, steps: int = 4) -> GraycodeSequence:
    """Gray code of the half-period index plus ``steps`` phase shifts (see the module docstring)."""
    if period_px < 4 or period_px & (period_px - 1):
        raise ConfigError(f"graycode.phase_period_px={period_px} must be a power of two >= 4")
    half = period_px // 2
    n_half = math.ceil(width_px / half)
    n_bits = max(1, math.ceil(math.log2(n_half)))
    x = np.arange(width_px, dtype=np.float64)
    phi = 2.0 * np.pi * (x + 0.5) / period_px
    g = binary_to_gray(np.arange(width_px) // half)
    def rows(v):
        return np.ascontiguousarray(np.broadcast_to(v.astype(np.float32), (height_px, width_px)))
    basis = {"white": np.ones((height_px, width_px), np.float32), "cos": rows(0.5 + 0.5 * np.cos(phi)), "sin": rows(0.5 + 0.5 * np.sin(phi))}
    frames: dict[str, dict[str, float]] = {"white": {"white": 1.0}, "black": {}}
    for b in range(n_bits):
        name = f"gray_{b:02d}"
        basis[name] = rows(((g >> (n_bits - 1 - b)) & 1).astype(np.float64))
        frames[name] = {name: 1.0}
        frames[f"{name}_inv"] = {"white": 1.0, name: -1.0}
    for n, d in enumerate(2.0 * np.pi * np.arange(steps) / steps):
        c, s = math.cos(d), math.sin(d)
        frames[f"phase_{n:02d}"] = {"white": 0.5 - 0.5 * c - 0.5 * s, "cos": c, "sin": s}
    return GraycodeSequence(width_px, height_px, period_px, n_bits, steps, basis, frames)


def frame_drive(seq: GraycodeSequence, frame: str) -> np.ndarray:
    """The drive image [H, W] a frame projects (what a direct render of it would use)."""
    out = np.zeros((seq.height_px, seq.width_px), np.float64)
    for name, w in seq.frames[frame].items():
        out += w * seq.basis[name]
    return out.astype(np.float32)


def combine_frames(basis_passes: dict[str, np.ndarray], seq: GraycodeSequence, frames: tuple[str, ...] | None = None) -> dict[str, np.ndarray]:
    """Linear passes of the frames (default: all) from the basis renders (arrays of one shape)."""
    ref = next(iter(basis_passes.values()))
    out = {}
    for frame in seq.frames if frames is None else frames:
        acc = np.zeros(ref.shape, np.float64)
        for name, w in seq.frames[frame].items():
            acc += w * basis_passes[name]
        out[frame] = np.maximum(acc, 0.0).astype(np.float32)  # white - bit can round to -1 ulp
    return out


# ---------------------------------------------------------------------------------------------
# Rendering
# ---------------------------------------------------------------------------------------------


def white_spd(rig: StereoRig, spectra: SpectralInputs) -> np.ndarray:
    """``W(λ) = Σ_k P_k SPD_k(λ)`` [N], W nm⁻¹: the projector's emission at full grey drive."""
    return spectra.projector_spd @ np.asarray(rig.projector.power_w, dtype=np.float64)


def grey_projector_renders(rig: StereoRig, spectra: SpectralInputs) -> list[RadianceRender]:
    """Three renders (one per camera channel c), band ``W/max W · QE_c·λ/λ_ref``: a grey pattern's
    spectrum is fixed, so no per-primary split is needed. Needs the texture of
    :func:`configure_grey_texture` (not a method of the standard projector texture, hence not in
    ``PROJECTOR_SPECTRAL_METHODS``: there it would silently mis-render)."""
    shape, _ = normalised_support(white_spd(rig, spectra))
    q = qe_bands(spectra)
    return [RadianceRender(shape * q[:, c], 0, tuple(float(c == j) for j in range(3))) for c in range(3)]


def configure_grey_texture(texture, drive: np.ndarray, rig: StereoRig, spectra: SpectralInputs) -> None:
    """Load a grey drive image [H, W] into the projector texture: slot 0 carries
    ``p(uv) · max W / (π A_1m)`` on W's support, so that with the band of
    :func:`grey_projector_renders` the product is the physical ``p · W(λ) / (π A_1m)``."""
    w = white_spd(rig, spectra)
    _, on = normalised_support(w)
    coeffs = np.zeros((w.shape[0], 3), np.float64)
    coeffs[:, 0] = np.where(on, w.max() / (math.pi * rig.projector.image_plane_area_m2), 0.0)
    wl = spectra.wavelength_nm
    pattern = np.repeat(np.asarray(drive, np.float32)[..., None], 3, axis=2)
    proj = rig.projector
    # the lens's distortion and defocus stay as compiled; its lateral colour, one magnification
    # per primary, becomes the power-weighted mean magnification of the grey light (slot 0)
    warps = slide_warps(proj.optics, proj.width_px, proj.height_px, proj.fov_x_deg)
    if warps is not None:
        (per_primary, fx), weights = warps, np.asarray(proj.power_w, np.float64)
        inv_mag = float(np.dot(weights, [w[0] for w in per_primary]) / weights.sum())
        warps = (tuple((inv_mag, *per_primary[0][1:]) for _ in range(3)), fx)
    texture.configure(pattern, float(wl[0]), float(wl[1] - wl[0]), coeffs, warps)
    texture.set_primary(0)


def _seed32(seed: int, *keys: int) -> int:
    return int(np.random.SeedSequence([int(seed), *keys]).generate_state(1, dtype=np.uint32)[0])


@dataclass
class BasisRenders:
    """Projector basis passes (photon radiance [H, W, 3] per camera) and the render bookkeeping."""

    passes: dict[str, tuple[np.ndarray, np.ndarray]]
    n_renders: int
    seconds: float


def render_projector_basis(
    spec,
    rig: StereoRig,
    spectra: SpectralInputs,
    drives: dict[str, np.ndarray],
    *,
    spp: int = 16,
    sampler: str = "grid",
    max_depth: int = 3,
    seed: int = 0,
    meshes: list | None = None,
    lenses=None,
    progress: bool = False,
) -> BasisRenders:
    """Render grey drive images [H, W] (projector resolution) in both cameras: one scene load,
    3 renders per image and camera, the same Monte Carlo samples for every image (so that sums
    of renders equal renders of sums). Units as :func:`synth.render.passes.render_sample`'s projector
    pass (QE-weighted photon radiance, photons s⁻¹ m⁻² sr⁻¹). ``lenses``: the cameras' lenses
    (a thin lens renders defocus, as in the dataset's passes). ``progress``: a progress bar over
    the renders on stderr."""
    import sys

    from tqdm import tqdm

    from synth.render.backend import mitsuba

    mi = mitsuba()
    t0 = time.perf_counter()
    first = next(iter(drives.values()))
    rgb0 = np.repeat(np.asarray(first, np.float32)[..., None], 3, axis=2)
    sc = compile_scene(spec, rig, rgb0, spectra, "projector", spp=spp, sampler="independent" if sampler == "grid" else sampler,
                       max_depth=max_depth, projector_spectral="factorised", meshes=meshes if meshes is not None else build_meshes(spec))
    renders = grey_projector_renders(rig, spectra)
    for k in [k for k in sc if k.startswith("sensor_")]:
        del sc[k]
    mi_sampler = sampler
    if sampler == "grid":
        root = round(math.sqrt(spp))
        if root * root != spp:
            raise ConfigError(f"graycode.spp={spp}: the 'grid' sampler needs a square number (4, 16, 64, ...)")
        mi_sampler = "stratified"
    for i, sd in enumerate(sensor_dicts(rig, spectra, renders, spp, mi_sampler, lenses)):
        if sampler == "grid" and sd["film"]["type"] == "specfilm":
            sd["sampler"] = {"type": "stratified", "sample_count": int(spp), "jitter": False}
        sc[f"sensor_{i:02d}"] = sd
    texture = sc["projector"]["irradiance"]
    scene = mi.load_dict(sc)
    out: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    n = 0
    bar = tqdm(total=len(drives) * 2 * len(renders), desc="Gray-code renders", unit="render", disable=not progress,
               file=sys.stderr, dynamic_ncols=True)
    for name, drive in drives.items():
        if drive.shape != first.shape:
            raise ConfigError(f"drive {name!r}: shape {drive.shape} differs from {first.shape}")
        configure_grey_texture(texture, drive, rig, spectra)
        cams = []
        for i in range(2):
            acc = np.zeros((rig.cameras[i].height_px, rig.cameras[i].width_px, 3), np.float64)
            for j, r in enumerate(renders):
                img = mi.render(scene, sensor=sensor_index(len(renders), i, j), spp=spp, seed=_seed32(seed, 11, i, j))
                acc += np.array(img, dtype=np.float64)[..., 0:1] * np.asarray(r.to_camera_rgb)
                n += 1
                bar.update(1)
            cams.append((acc * PHOTONS_PER_J_AT_REF).astype(np.float32))
        out[name] = (cams[0], cams[1])
    bar.close()
    texture.set_primary(None)
    for name, (a, b) in out.items():
        if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
            raise FloatingPointError(f"the projector basis render {name!r} has non-finite values")
    return BasisRenders(out, n, time.perf_counter() - t0)


@dataclass
class GraycodeRenders:
    """Everything rendered for one scene: basis passes, ambient passes, exact GT, and the cost."""

    seq: GraycodeSequence
    basis: BasisRenders
    ambient: tuple[np.ndarray, np.ndarray]
    gt: tuple[Any, Any]
    ambient_illuminant: str
    cost: dict[str, Any] = field(default_factory=dict)

    def frame_passes(self) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        per_cam = [combine_frames({k: v[i] for k, v in self.basis.passes.items()}, self.seq) for i in range(2)]
        return {f: (per_cam[0][f], per_cam[1][f]) for f in self.seq.frames}


def render_graycode(ctx, spec, gc: GraycodeConfig, seed: int, progress: bool = False) -> GraycodeRenders:
    """Render the basis of the Gray-code sequence, the ambient pass and the GT of a scene.

    ``ctx`` is a :class:`synth.dataset.writer.GenerationContext` (rig, spectra, render config);
    ``progress``: a progress bar over the basis renders."""
    from synth.render.passes import render_sample

    rig, spectra, rcfg = ctx.rig, ctx.spectra, ctx.cfg.render
    period = gc.phase_period_px or auto_period_px(rig)
    seq = graycode_sequence(rig.projector.width_px, rig.projector.height_px, period, gc.phase_steps)
    t0 = time.perf_counter()
    meshes = build_meshes(spec)
    basis = render_projector_basis(spec, rig, spectra, seq.basis, spp=gc.spp, sampler=gc.sampler,
                                   max_depth=rcfg.projector_max_depth, seed=seed, meshes=meshes,
                                   lenses=ctx.cfg.camera.lenses(), progress=progress)
    t1 = time.perf_counter()
    white = np.ones((rig.projector.height_px, rig.projector.width_px, 3), np.float32)
    has_ambient = spec.ambient.radiance_w_m2_sr_nm > 0
    rs = render_sample(spec, rig, white, spectra, rcfg, seed, passes=("ambient",) if has_ambient else (),
                       lenses=ctx.cfg.camera.lenses())
    t2 = time.perf_counter()
    n_frames_lit = sum(1 for f in seq.frames if seq.frames[f])
    cost = {
        "renders": {
            "projector_basis": basis.n_renders,
            "ambient": 6 if has_ambient else 0,
            "gt": 2,
            "total": basis.n_renders + (6 if has_ambient else 0) + 2,
            "naive_projector_grey": n_frames_lit * 6,
            "naive_projector_exact": n_frames_lit * 18,
        },
        "basis_images": len(seq.basis),
        "frames": len(seq.frames),
        "render_projector_s": t1 - t0,
        "render_ambient_and_gt_s": t2 - t1,
        "render_s": t2 - t0,
        "resolution": [rig.left.width_px, rig.left.height_px],
        "spp": gc.spp,
    }
    return GraycodeRenders(seq, basis, rs.ambient, rs.gt, spec.ambient.illuminant, cost)


# ---------------------------------------------------------------------------------------------
# Capture: linear frames -> intensities
# ---------------------------------------------------------------------------------------------


@dataclass
class Capture:
    """Grey intensities per frame and camera (float32 [H, W], 1.0 = raw full scale) and, per
    camera, the white frame's peak [H, W] (largest raw channel in the 3x3 neighbourhood, as a
    fraction of full scale above black: 1 = saturated)."""

    intensity: dict[str, tuple[np.ndarray, np.ndarray]]
    white_peak: tuple[np.ndarray, np.ndarray]
    seconds: float


CaptureFn = Callable[..., Capture]
#: ``fn(frames, ambient, setups, illuminant, seed, depths) -> Capture`` (``setups``: the two
#: cameras' :class:`synth.camera.pipeline.CameraSetup`; ``depths``: their GT z-depth, for a lens
#: whose defocus comes from the depth)
CAPTURE_METHODS: Registry[CaptureFn] = Registry("Gray-code capture method")


def _frame_rng(seed: int, frame_index: int, camera: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([int(seed), 5, int(frame_index), int(camera)]))


@CAPTURE_METHODS.register("sensor")
def _capture_sensor(frames, ambient, setups, illuminant, seed: int, depths=(None, None)) -> Capture:
    """Every frame through the lens (:func:`synth.camera.optics.optical_image`),
    :func:`synth.camera.sensor.simulate_raw`, :func:`synth.camera.isp.process_raw` and the
    rectification (independent temporal noise per frame, the cameras' fixed patterns), grey = mean
    of the ISP's linear R, G, B."""
    import functools

    from synth.camera.isp import process_raw
    from synth.camera.optics import optical_image, optics_plan, rectify
    from synth.camera.sensor import simulate_raw

    plans = [optics_plan(s.camera, s.optics, s.qe_name) for s in setups]
    lens = [functools.partial(optical_image, plan=p, depth_m=d) if p.forms_image else None for p, d in zip(plans, depths)]
    resample = [None if p.rect_maps is None else functools.partial(rectify, plan=p) for p in plans]

    t0 = time.perf_counter()
    out: dict[str, list[np.ndarray]] = {}
    sat = [None, None]
    for fi, (name, pair) in enumerate(frames.items()):
        out[name] = []
        for i in range(2):
            s = setups[i].sensor
            proj = pair[i] if np.any(pair[i]) else None
            amb = ambient[i] if np.any(ambient[i]) else None
            if proj is None and amb is None:
                proj = pair[i]
            raw, _ = simulate_raw(proj, amb, s, _frame_rng(seed, fi, i) if s.noise else None,
                                  setups[i].etendue_m2_sr, lens[i])
            _, linear, _ = process_raw(raw, s, setups[i].isp, illuminant, resample[i])
            out[name].append(linear.mean(axis=2).astype(np.float32))
            if name == "white":
                frac = (raw.astype(np.float32) - np.float32(s.black_level_dn)) / np.float32(s.full_scale_dn - s.black_level_dn)
                sat[i] = cv2.dilate(frac, np.ones((3, 3), np.uint8))
    return Capture({k: (v[0], v[1]) for k, v in out.items()}, (sat[0], sat[1]), time.perf_counter() - t0)


@CAPTURE_METHODS.register("ideal")
def _capture_ideal(frames, ambient, setups, illuminant, seed: int, depths=(None, None)) -> Capture:
    """Mean electrons / saturation capacity, grey = mean of R, G, B: no lens, noise, mosaic, ISP
    or quantisation (the decoder's own error)."""
    from synth.camera.sensor import passes_to_electrons

    t0 = time.perf_counter()
    out = {}
    sat = []
    for name, pair in frames.items():
        cams = []
        for i in range(2):
            s = setups[i].sensor
            e = passes_to_electrons(pair[i], ambient[i], s, setups[i].etendue_m2_sr) / np.float32(s.saturation_e)
            cams.append(np.minimum(e, 1.0).mean(axis=2).astype(np.float32))
            if name == "white":
                sat.append(np.minimum(e.max(axis=2), 1.0))
        out[name] = (cams[0], cams[1])
    return Capture(out, (sat[0], sat[1]), time.perf_counter() - t0)


# ---------------------------------------------------------------------------------------------
# Decoding
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ColumnDecode:
    """Decoded projector column of one camera: ``column_px`` float64 [H, W] (NaN where not
    decoded), phase modulation ``modulation`` (b, ISP linear) and mean ``offset`` (a)."""

    column_px: np.ndarray
    modulation: np.ndarray
    offset: np.ndarray
    valid: np.ndarray


def decode_columns(intensity: dict[str, np.ndarray], seq: GraycodeSequence, min_modulation: float) -> ColumnDecode:
    """One camera's frames (frame name -> [H, W]) -> projector columns (see the module docstring)."""
    d = seq.shifts_rad
    stack = np.stack([intensity[f"phase_{n:02d}"].astype(np.float64) for n in range(seq.steps)])
    s = np.tensordot(np.sin(d), stack, axes=1)
    c = np.tensordot(np.cos(d), stack, axes=1)
    phi = np.mod(np.arctan2(s, c), 2.0 * np.pi)
    b = 2.0 / seq.steps * np.hypot(s, c)
    a = stack.mean(axis=0)
    g = np.zeros(phi.shape, np.int64)
    for bit in range(seq.n_bits):
        name = f"gray_{bit:02d}"
        g = (g << 1) | (intensity[name] > intensity[f"{name}_inv"]).astype(np.int64)
    k2 = gray_to_binary(g, seq.n_bits)
    k1, k2s = k2 >> 1, (k2 + 1) >> 1
    k = np.where(phi < 0.5 * np.pi, k2s, np.where(phi < 1.5 * np.pi, k1, k2s - 1))
    col = seq.period_px * (k + phi / (2.0 * np.pi)) - 0.5
    valid = (b > min_modulation) & (col > -0.5) & (col < seq.width_px - 0.5)
    return ColumnDecode(np.where(valid, col, np.nan), b.astype(np.float32), a.astype(np.float32), valid)


# ---------------------------------------------------------------------------------------------
# Triangulation
# ---------------------------------------------------------------------------------------------

TriangulationFn = Callable[[ColumnDecode, ColumnDecode, StereoRig, GraycodeConfig], np.ndarray]
#: ``fn(left, right, rig, cfg) -> disparity [H, W] float32 (NaN where not measured)``
TRIANGULATION_METHODS: Registry[TriangulationFn] = Registry("Gray-code triangulation method")


@TRIANGULATION_METHODS.register("stereo")
def stereo_disparity(left: ColumnDecode, right: ColumnDecode, rig: StereoRig, cfg: GraycodeConfig) -> np.ndarray:
    """For each left pixel, the right pixel on the same row whose projector column equals the
    left's: between right neighbours u, u+1 (both decoded, column step below
    ``max_column_step`` footprints) the column map is interpolated linearly; ``d = u_L − u_R``,
    kept when ``d > 0``. Several crossings (a non-monotone row) within one pixel of each other
    are averaged; farther apart, the pixel is left unmeasured (ambiguous)."""
    xl, xr = left.column_px, right.column_px
    h, w = xl.shape
    max_step = cfg.max_column_step * rig.projector.fx_px / rig.left.fx_px
    out = np.full((h, w), np.nan, np.float64)
    u = np.arange(w, dtype=np.float64)
    for v in range(h):
        r0, r1 = xr[v, :-1], xr[v, 1:]
        ok = np.isfinite(r0) & np.isfinite(r1) & (np.abs(r1 - r0) < max_step) & (r1 != r0)
        if not ok.any():
            continue
        idx = np.flatnonzero(ok)
        a, b = r0[idx], r1[idx]
        lo, hi = np.minimum(a, b), np.maximum(a, b)
        lrow = xl[v]
        lv = np.flatnonzero(np.isfinite(lrow))
        if lv.size == 0:
            continue
        x = lrow[lv][:, None]
        hit = (x >= lo[None, :]) & (x < hi[None, :])
        t = (x - a[None, :]) / (b - a)[None, :]
        ur = idx[None, :] + t
        disp = u[lv][:, None] - ur
        hit &= disp > 0
        n = hit.sum(axis=1)
        ur_sum = np.where(hit, ur, 0.0).sum(axis=1)
        ur_max = np.where(hit, ur, -np.inf).max(axis=1)
        ur_min = np.where(hit, ur, np.inf).min(axis=1)
        good = (n > 0) & (ur_max - ur_min <= 1.0)
        out[v, lv[good]] = u[lv[good]] - ur_sum[good] / n[good]
    return out.astype(np.float32)


@TRIANGULATION_METHODS.register("projector")
def projector_disparity(left: ColumnDecode, right: ColumnDecode, rig: StereoRig, cfg: GraycodeConfig) -> np.ndarray:
    """Left camera + calibrated projector: the camera ray meets the projector's column plane at
    ``Z = (p_x − c_x) / ((u − c_x)/f_x − (x_p − c_xp)/f_p)`` (camera and projector at z = 0);
    ``d = f_x B / Z``. With a projector lens that warps the slide (radial distortion, lateral
    colour: the grey light's power-weighted mean magnification), a column is no longer a plane:
    ``Z`` then solves ``column(Z) = x_p`` along the camera ray with the calibrated lens model
    (secant iterations from the pinhole solution). The right camera is not used."""
    cam, proj = rig.left, rig.projector
    if abs(proj.centre_m[2] - cam.centre_m[2]) > 1e-12:
        raise ConfigError("triangulation 'projector' needs the projector in the camera plane z = 0")
    h, w = left.column_px.shape
    u = np.broadcast_to(np.arange(w, dtype=np.float64), (h, w))
    v = np.broadcast_to(np.arange(h, dtype=np.float64)[:, None], (h, w))
    cxp = (proj.width_px - 1) / 2.0
    col = left.column_px.astype(np.float64)
    ray_x, ray_y = (u - cam.cx_px) / cam.fx_px, (v - cam.cy_px) / cam.fy_px
    with np.errstate(divide="ignore", invalid="ignore"):
        z = (proj.centre_m[0] - cam.centre_m[0]) / (ray_x - (col - cxp) / proj.fx_px)
        warps = slide_warps(proj.optics, proj.width_px, proj.height_px, proj.fov_x_deg)
        if warps is not None:
            per_primary, _ = warps
            weights = np.asarray(proj.power_w, np.float64)
            inv_mag = float(np.dot(weights, [p[0] for p in per_primary]) / weights.sum())
            k1, k2 = per_primary[0][1], per_primary[0][2]

            def residual(zz: np.ndarray) -> np.ndarray:  # the slide column lit towards the point at zz
                xd = (zz * ray_x + cam.centre_m[0] - proj.centre_m[0]) / zz * inv_mag
                yd = (zz * ray_y + cam.centre_m[1] - proj.centre_m[1]) / zz * inv_mag
                sx, sy = xd, yd
                for _ in range(12):
                    r2 = sx * sx + sy * sy
                    d = 1.0 + r2 * (k1 + k2 * r2)
                    sx, sy = xd / d, yd / d
                return sx * proj.fx_px + cxp - col

            z0, z1 = z, z * 1.001
            f0, f1 = residual(z0), residual(z1)
            for _ in range(12):
                step = f1 * (z1 - z0) / (f1 - f0)
                z0, f0 = z1, f1
                z1 = z1 - np.where(np.isfinite(step), step, 0.0)
                f1 = residual(z1)
            z = z1
        d = cam.fx_px * rig.baseline_m / z
    return np.where(np.isfinite(d) & (z > 0), d, np.nan).astype(np.float32)


# ---------------------------------------------------------------------------------------------
# Evaluation against the exact GT
# ---------------------------------------------------------------------------------------------


def _boundary(mask: np.ndarray) -> np.ndarray:
    m = mask.astype(np.uint8)
    k = np.ones((3, 3), np.uint8)
    return (cv2.dilate(m, k) != cv2.erode(m, k))


def _near(mask: np.ndarray, radius: int) -> np.ndarray:
    if radius <= 0:
        return mask
    k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))
    return cv2.dilate(mask.astype(np.uint8), k) > 0


def classify_failures(
    disparity: np.ndarray, gt_left, decode_left: ColumnDecode, white_peak_left: np.ndarray, cfg: GraycodeConfig
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(failure map uint8 [H, W] of :data:`FAILURE_CLASSES`, evaluated mask, |error| px).

    Evaluated: GT finite, non-occluded and lit (what a Gray-code capture can measure). A failure
    is an evaluated pixel that is unmeasured or off by more than ``fail_threshold_px``; its class,
    first match: ``specular`` (white frame saturated, 3x3), ``occlusion_edge`` (within
    ``edge_radius_px`` of a mask0nocc, surface or 1-px depth-discontinuity boundary),
    ``shadow_edge`` (same, of mask0lit: partly lit pixels), ``dark`` (modulation below
    ``dark_modulation``), ``other``."""
    gt_d = gt_left.disparity_px.astype(np.float64)
    evaluated = np.isfinite(gt_d) & gt_left.nonoccluded & gt_left.lit
    err = np.abs(disparity.astype(np.float64) - gt_d)
    measured = np.isfinite(err)
    fail = evaluated & (~measured | (err > cfg.fail_threshold_px))
    finite_d = np.where(np.isfinite(gt_d), gt_d, 0.0)
    jump = np.zeros(gt_d.shape, bool)
    jump[:, 1:] |= np.abs(np.diff(finite_d, axis=1)) > 1.0
    jump[1:, :] |= np.abs(np.diff(finite_d, axis=0)) > 1.0
    occ_edge = _near(_boundary(gt_left.nonoccluded) | _boundary(gt_left.hit) | jump, cfg.edge_radius_px)
    shadow_edge = _near(_boundary(gt_left.lit), cfg.edge_radius_px)
    fm = np.full(gt_d.shape, FAILURE_CLASSES["not_evaluated"], np.uint8)
    fm[evaluated] = FAILURE_CLASSES["ok"]
    rest = fail.copy()
    for name, m in (("specular", white_peak_left >= cfg.saturation_level), ("occlusion_edge", occ_edge), ("shadow_edge", shadow_edge),
                    ("dark", decode_left.modulation < cfg.dark_modulation), ("other", np.ones_like(fail))):
        sel = rest & m
        fm[sel] = FAILURE_CLASSES[name]
        rest &= ~sel
    return fm, evaluated, err


def disparity_metrics(disparity: np.ndarray, gt_left, failure_map: np.ndarray, evaluated: np.ndarray, err: np.ndarray) -> dict[str, Any]:
    """EPE, RMS and bad-0.5/1/2 over the evaluated pixels that were measured (``bad_*``) and
    with unmeasured pixels counted as bad (``bad_*_incl_missing``); coverage; class fractions."""
    n_eval = int(evaluated.sum())
    m = evaluated & np.isfinite(err)
    e = err[m]
    out: dict[str, Any] = {
        "evaluated_px": n_eval,
        "measured_px": int(m.sum()),
        "coverage": float(m.sum() / n_eval) if n_eval else float("nan"),
        "epe_px": float(e.mean()) if e.size else float("nan"),
        "rms_px": float(np.sqrt((e**2).mean())) if e.size else float("nan"),
        "median_error_px": float(np.median(e)) if e.size else float("nan"),
    }
    for t in BAD_THRESHOLDS_PX:
        key = f"{t:g}".replace(".", "p")
        out[f"bad_{key}"] = float((e > t).mean()) if e.size else float("nan")
        out[f"bad_{key}_incl_missing"] = float(((e > t).sum() + n_eval - e.size) / n_eval) if n_eval else float("nan")
    out["failure_fraction"] = {
        name: float((failure_map == code).sum() / n_eval) if n_eval else float("nan")
        for name, code in FAILURE_CLASSES.items() if name != "not_evaluated"
    }
    return out


def failure_map_to_rgb(failure_map: np.ndarray) -> np.ndarray:
    """uint8 [H, W, 3] (R, G, B) with :data:`FAILURE_COLOURS_RGB`."""
    lut = np.zeros((256, 3), np.uint8)
    for name, code in FAILURE_CLASSES.items():
        lut[code] = FAILURE_COLOURS_RGB[name]
    return lut[failure_map]


# ---------------------------------------------------------------------------------------------
# The whole measurement, sweeps and files
# ---------------------------------------------------------------------------------------------


@dataclass
class GraycodeResult:
    """One simulated Gray-code measurement of a scene and its comparison with the exact GT."""

    disparity_px: np.ndarray  # float32 [H, W], NaN = not measured
    decodes: tuple[ColumnDecode, ColumnDecode]
    failure_map: np.ndarray  # uint8 [H, W]
    metrics: dict[str, Any]
    cost: dict[str, Any]


def sequence_exposure(setups, white, ambient, depths=(None, None), lits=(None, None), gc: GraycodeConfig | None = None):
    """One reference exposure per camera for the whole sequence, as a structured-light operator
    fixes it: with ``camera.sensor.auto_exposure`` the white frame is metered through the lens once
    with the operator's own rule (``lit_median`` over the lit pixels ``lits``: the median at
    ``gc.metering_target`` of full scale, at most ``gc.metering_max_saturated`` saturated, up to
    ``gc.max_exposure_s``), not the dataset camera's; every frame is then captured at that exposure
    (auto exposure off). Without auto exposure the configured ``exposure_s`` is used as is."""
    import dataclasses

    from synth.camera.optics import optical_image, optics_plan
    from synth.camera.sensor import metered_exposure, passes_to_electrons

    gc = gc or GraycodeConfig()
    out = []
    for i, s in enumerate(setups):
        if not s.sensor.auto_exposure:
            out.append(s)
            continue
        operator = s.sensor.model_copy(update={"auto_exposure_metering": "lit_median", "auto_exposure_target": gc.metering_target,
                                               "auto_exposure_max_saturated": gc.metering_max_saturated,
                                               "exposure_s": gc.max_exposure_s, "auto_gain_max": 1.0})
        rate = passes_to_electrons(white[i], ambient[i], operator.model_copy(update={"exposure_s": 1.0}), s.etendue_m2_sr)
        plan = optics_plan(s.camera, s.optics, s.qe_name)
        metered, _ = metered_exposure(optical_image(rate, plan, depths[i]) if plan.forms_image else rate, operator,
                                      meter_mask=lits[i])
        out.append(dataclasses.replace(s, sensor=s.sensor.model_copy(update={"exposure_s": metered.exposure_s,
                                                                             "auto_exposure": False})))
    return tuple(out)


def bracket_setups(setups, stops: tuple[float, ...]) -> list[tuple]:
    """The camera set-ups of each bracketed exposure: the reference exposure times ``2^stop``."""
    import dataclasses

    return [tuple(dataclasses.replace(s, sensor=s.sensor.model_copy(update={"exposure_s": s.sensor.exposure_s * 2.0 ** st}))
                  for s in setups) for st in stops]


def merge_brackets(captures: list[Capture], saturation_level: float) -> tuple[Capture, tuple[np.ndarray, np.ndarray]]:
    """Per pixel and camera, the frames of the longest exposure whose white frame is not saturated
    (white peak, 3x3, below ``saturation_level``), else of the shortest: the decoder works per
    pixel (phase, Gray-code comparisons), so each pixel keeps its own exposure's values and its
    modulation is judged at the exposure it was taken with. ``captures`` in increasing exposure.
    Returns the merged capture (its white peak: the chosen exposure's) and the chosen index per
    pixel [H, W] (int8) of each camera."""
    if len(captures) == 1:
        z = tuple(np.zeros(p.shape, np.int8) for p in captures[0].white_peak)
        return captures[0], z  # type: ignore[return-value]
    choice = []
    for i in range(2):
        ok = np.stack([c.white_peak[i] < saturation_level for c in captures])  # [K, H, W]
        longest_ok = len(captures) - 1 - np.argmax(ok[::-1], axis=0)
        choice.append(np.where(ok.any(axis=0), longest_ok, 0).astype(np.int8))

    def pick(arrays: list[np.ndarray], i: int) -> np.ndarray:
        return np.take_along_axis(np.stack(arrays), choice[i][None].astype(np.intp), axis=0)[0]

    intensity = {f: tuple(pick([c.intensity[f][i] for c in captures], i) for i in range(2)) for f in captures[0].intensity}
    peak = tuple(pick([c.white_peak[i] for c in captures], i) for i in range(2))
    merged = Capture(intensity, peak, sum(c.seconds for c in captures))  # type: ignore[arg-type]
    return merged, (choice[0], choice[1])


def measure(renders: GraycodeRenders, setups, illuminant, gc: GraycodeConfig, rig: StereoRig, seed: int) -> GraycodeResult:
    """Capture (sensor stage only: no rendering), decode, triangulate and evaluate. With auto
    exposure, the operator meters the white frame (:func:`sequence_exposure`) and captures every
    frame at each of ``gc.bracket_stops`` around it, merged per pixel (:func:`merge_brackets`)."""
    t0 = time.perf_counter()
    frames = renders.frame_passes()
    depths = tuple(g.depth_m for g in renders.gt)
    auto = any(s.sensor.auto_exposure for s in setups)
    setups = sequence_exposure(setups, frames["white"], renders.ambient, depths, tuple(g.lit for g in renders.gt), gc)
    stops = tuple(sorted(gc.bracket_stops)) if auto else (0.0,)
    capture = CAPTURE_METHODS.get_method(gc.capture, key="graycode.capture")
    caps = [capture(frames, renders.ambient, b, illuminant, seed if st == 0.0 else _seed32(seed, 17, k), depths)
            for k, (st, b) in enumerate(zip(stops, bracket_setups(setups, stops)))]
    cap, choice = merge_brackets(caps, gc.saturation_level)
    t1 = time.perf_counter()
    dec = tuple(decode_columns({f: cap.intensity[f][i] for f in cap.intensity}, renders.seq, gc.min_modulation) for i in range(2))
    disp = TRIANGULATION_METHODS.get_method(gc.triangulation, key="graycode.triangulation")(dec[0], dec[1], rig, gc)
    t2 = time.perf_counter()
    fm, evaluated, err = classify_failures(disp, renders.gt[0], dec[0], cap.white_peak[0], gc)
    metrics = disparity_metrics(disp, renders.gt[0], fm, evaluated, err)
    metrics["decode_coverage_left"] = float(dec[0].valid[renders.gt[0].lit].mean()) if renders.gt[0].lit.any() else float("nan")
    lit0 = renders.gt[0].lit if renders.gt[0].lit.any() else np.ones(choice[0].shape, bool)
    metrics["exposure"] = {
        "reference_exposure_s": [s.sensor.exposure_s for s in setups],
        "bracket_stops": list(stops),
        "exposures_s_left": [setups[0].sensor.exposure_s * 2.0 ** st for st in stops],
        "chosen_fraction_left_lit": [float((choice[0][lit0] == k).mean()) for k in range(len(stops))],
        "metering": "operator: white frame, lit median" if auto else "fixed (camera.sensor.exposure_s)",
    }
    cost = {**renders.cost, "capture_s": t1 - t0, "decode_s": t2 - t1, "evaluate_s": time.perf_counter() - t2}
    cost["total_s"] = cost["render_s"] + cost["capture_s"] + cost["decode_s"] + cost["evaluate_s"]
    return GraycodeResult(disp, dec, fm, metrics, cost)


def camera_configs(ctx, overrides: dict[str, Any] | None = None):
    """The two cameras' setups (:class:`synth.camera.pipeline.CameraSetup`: lens, sensor, ISP) of
    the dataset config, with sensor-field overrides applied to both."""
    import dataclasses

    setups = ctx.camera_setups()
    if overrides:
        from synth.camera.config import SensorConfig

        bad = sorted(set(overrides) - set(SensorConfig.model_fields))
        if bad:
            raise ConfigError(f"unknown sensor key(s) {bad}; sweepable: albedo or a camera.sensor field")
        setups = tuple(dataclasses.replace(s, sensor=SensorConfig.model_validate({**s.sensor.model_dump(), **overrides}))
                       for s in setups)
    return setups


def with_albedo(spec, albedo: float):
    """The spec with every shape's reflectance set flat to ``albedo``."""
    from synth.scene.spec import SpectrumSpec

    if not 0 <= albedo <= 1:
        raise ConfigError(f"albedo={albedo} must lie in [0, 1]")
    shapes = [s.model_copy(update={"material": s.material.model_copy(update={"reflectance": SpectrumSpec.flat(float(albedo)),
                                                                             "label": f"flat:{albedo:g}"})}) for s in spec.shapes]
    return spec.model_copy(update={"shapes": shapes})


def simulate_graycode(ctx, spec, gc: GraycodeConfig | None = None, seed: int | None = None,
                      sensor_overrides: dict[str, Any] | None = None,
                      progress: bool = False) -> tuple[GraycodeResult, GraycodeRenders]:
    """Render, capture, decode and evaluate one scene (``ctx``: a GenerationContext;
    ``progress``: a progress bar over the renders)."""
    from synth.camera.pipeline import resolve_illuminant

    gc = gc or GraycodeConfig()
    seed = spec.seed if seed is None else int(seed)
    renders = render_graycode(ctx, spec, gc, seed, progress=progress)
    setups = camera_configs(ctx, sensor_overrides)
    illum = resolve_illuminant(ctx.cfg.camera.wb_illuminant, spec.ambient.illuminant, ctx.projector_white)
    return measure(renders, setups, illum, gc, ctx.rig, seed), renders


def sweep_keys() -> tuple[str, ...]:
    """The keys :func:`sweep` takes: ``albedo`` and the numeric ``camera.sensor`` fields."""
    from synth.camera.config import SensorConfig

    numeric = [n for n, f in SensorConfig.model_fields.items() if f.annotation in (float, int, float | None)]
    return ("albedo", *sorted(numeric))


def parse_sweep(text: str) -> tuple[str, list[float]]:
    """``"ambient_level=0,0.5,1"`` -> ("ambient_level", [0.0, 0.5, 1.0]); an unknown key is a
    :class:`ConfigError` that lists the valid ones (checked before anything renders)."""
    import difflib

    if "=" not in text:
        raise ConfigError(f"--sweep {text!r}: expected KEY=V1,V2,..., e.g. ambient_level=0,0.5,1,2")
    key, values = text.split("=", 1)
    key = key.strip()
    valid = sweep_keys()
    if key not in valid:
        close = difflib.get_close_matches(key, valid, n=1)
        hint = f"did you mean {close[0]!r}? " if close else ""
        raise ConfigError(f"--sweep {key}: unknown key; {hint}valid keys: {', '.join(valid)}")
    try:
        vals = [float(v) for v in values.split(",") if v.strip()]
    except ValueError:
        raise ConfigError(f"--sweep {key}: values {values!r} must be numbers separated by commas") from None
    if not vals:
        raise ConfigError(f"--sweep {key}: no values")
    if not all(math.isfinite(v) for v in vals):
        raise ConfigError(f"--sweep {key}: values must be finite, got {values!r}")
    return key, vals


CURVE_KEYS = ("epe_px", "rms_px", "bad_0p5", "bad_1", "bad_2", "coverage")


def sweep(ctx, spec, key: str, values: list[float], gc: GraycodeConfig | None = None, seed: int | None = None,
          renders: GraycodeRenders | None = None, progress: bool = False) -> list[dict[str, Any]]:
    """The label-noise curve: one row per value. ``albedo`` re-renders (every shape flat);
    every other key is a ``camera.sensor`` field (``ambient_level``, ``exposure_s``, ...) and
    re-uses one set of renders (``renders``, from :func:`render_graycode` of the same spec,
    config and seed, or rendered here once). ``seconds`` is the row's own cost (a row that
    renders includes the render time)."""
    from synth.camera.pipeline import resolve_illuminant

    gc = gc or GraycodeConfig()
    seed = spec.seed if seed is None else int(seed)
    illum = resolve_illuminant(ctx.cfg.camera.wb_illuminant, spec.ambient.illuminant, ctx.projector_white)
    rows = []
    for v in values:
        rendered_now = key == "albedo" or renders is None
        if key == "albedo":
            renders = render_graycode(ctx, with_albedo(spec, v), gc, seed, progress=progress)
            setups = camera_configs(ctx)
        else:
            renders = renders or render_graycode(ctx, spec, gc, seed, progress=progress)
            setups = camera_configs(ctx, {key: v})
        res = measure(renders, setups, illum, gc, ctx.rig, seed)
        c = res.cost
        rows.append({key: v, **{k: res.metrics[k] for k in CURVE_KEYS},
                     **{f"fail_{k}": f for k, f in res.metrics["failure_fraction"].items() if k != "ok"},
                     "renders": c["renders"]["total"] if rendered_now else 0,
                     "seconds": c["capture_s"] + c["decode_s"] + c["evaluate_s"] + (c["render_s"] if rendered_now else 0.0)})
    return rows


def plot_curve_png(path: Path, key: str, rows: list[dict[str, Any]], y_keys: tuple[str, ...] = ("epe_px", "bad_1")) -> None:
    """A small line plot (OpenCV primitives; matplotlib is not a dependency): EPE (px, left axis
    scale) and bad-1 (fraction, right axis scale) against the swept value."""
    w, h, m = 640, 400, 60
    img = np.full((h, w, 3), 255, np.uint8)
    labels = np.array([r[key] for r in rows], np.float64)
    log_x = bool(np.all(labels > 0) and labels.max() >= 10 * labels.min())
    xs = np.log10(labels) if log_x else labels
    x0, x1 = float(xs.min()), float(xs.max()) if xs.max() > xs.min() else float(xs.min()) + 1.0
    colours = [(40, 40, 200), (200, 90, 40)]  # BGR: red, blue
    cv2.rectangle(img, (m, m // 2), (w - m, h - m), (0, 0, 0), 1)
    for j, yk in enumerate(y_keys):
        ys = np.array([r[yk] for r in rows], np.float64)
        fin = np.isfinite(ys)
        top = float(np.nanmax(ys)) if fin.any() and np.nanmax(ys) > 0 else 1.0
        pts = [(int(m + (x - x0) / (x1 - x0) * (w - 2 * m)), int(h - m - y / top * (h - 1.5 * m))) for x, y in zip(xs[fin], ys[fin])]
        for p, q in itertools.pairwise(pts):
            cv2.line(img, p, q, colours[j], 2, cv2.LINE_AA)
        for p in pts:
            cv2.circle(img, p, 4, colours[j], -1, cv2.LINE_AA)
        cv2.putText(img, f"{yk} (max {top:.3g})", (m + 5 + 220 * j, m // 2 - 8), cv2.FONT_HERSHEY_SIMPLEX, 0.5, colours[j], 1, cv2.LINE_AA)
    for x, lab in zip(xs, labels):
        px = int(m + (x - x0) / (x1 - x0) * (w - 2 * m))
        cv2.putText(img, f"{lab:g}", (px - 10, h - m + 18), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(img, key + (" (log scale)" if log_x else ""), (w // 2 - 60, h - 15), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (0, 0, 0), 1, cv2.LINE_AA)
    if not cv2.imwrite(str(path), img):
        raise OSError(f"cannot write {path}")


def write_curve(out_dir: Path, key: str, rows: list[dict[str, Any]]) -> list[Path]:
    """``curve_<key>.csv``, ``.json`` and ``.png`` in ``out_dir``."""
    from synth.io.text import write_json

    out_dir.mkdir(parents=True, exist_ok=True)
    stem = out_dir / f"curve_{key}"
    with open(stem.with_suffix(".csv"), "w", newline="", encoding="utf-8") as fh:
        wr = csv.DictWriter(fh, fieldnames=list(rows[0]))
        wr.writeheader()
        wr.writerows(rows)
    write_json(stem.with_suffix(".json"), {"key": key, "rows": rows})
    plot_curve_png(stem.with_suffix(".png"), key, rows)
    return [stem.with_suffix(s) for s in (".csv", ".json", ".png")]


def write_result(out_dir: Path, result: GraycodeResult, renders: GraycodeRenders, gc: GraycodeConfig, extra: dict[str, Any] | None = None) -> list[Path]:
    """``report.json``, ``failure_map.png``, ``disp_graycode.pfm`` (measured, +inf = none),
    ``error.png`` (|error| 0..2 px as grey) in ``out_dir``."""
    from synth.io.text import write_json
    from synth.io import write_pfm, write_png_u8

    out_dir.mkdir(parents=True, exist_ok=True)
    seq = renders.seq
    report = {
        "method": "Gray code (complementary) + phase shift, " + gc.triangulation,
        "sequence": {"period_px": seq.period_px, "gray_bits": seq.n_bits, "phase_steps": seq.steps,
                     "frames": list(seq.frames), "basis": list(seq.basis)},
        "config": gc.model_dump(mode="json"),
        "metrics": result.metrics,
        "cost": result.cost,
        "failure_classes": FAILURE_CLASSES,
        "failure_colours_rgb": FAILURE_COLOURS_RGB,
        **(extra or {}),
    }
    write_json(out_dir / "report.json", report)
    write_png_u8(out_dir / "failure_map.png", failure_map_to_rgb(result.failure_map))
    write_pfm(out_dir / "disp_graycode.pfm", np.where(np.isfinite(result.disparity_px), result.disparity_px, np.inf).astype(np.float32))
    err = np.abs(result.disparity_px.astype(np.float64) - renders.gt[0].disparity_px)
    grey = np.where(np.isfinite(err), 255 - np.clip(err / 2.0, 0, 1) * 255, 0).astype(np.uint8)
    write_png_u8(out_dir / "error.png", np.repeat(grey[..., None], 3, axis=2))
    return [out_dir / n for n in ("report.json", "failure_map.png", "disp_graycode.pfm", "error.png")]
