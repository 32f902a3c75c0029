"""Render one stereo sample: light passes per camera and the exact GT pass.

Rendering is linear in light, so the projector and the ambient light are rendered in separate
passes, stored as linear camera responses, and recombined later with any weights by the sensor
stage (:mod:`synth.camera.sensor`), without re-rendering.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from pydantic import Field, field_validator, model_validator

from synth.render.backend import mitsuba
from synth.config_base import StrictModel
from synth.render.ground_truth import CameraGroundTruth, camera_ground_truth
from synth.render.compile import (
    PHOTONS_PER_J_AT_REF,
    PROJECTOR_SPECTRAL_METHODS,
    SpectralInputs,
    build_meshes,
    compile_scene,
    light_pass_renders,
    sensor_index,
)
from synth.rig.geometry import StereoRig
from synth.rig.lens import CameraOpticsConfig

SamplerName = Literal["ldsampler", "multijitter", "orthogonal", "stratified", "independent"]


class RenderConfig(StrictModel):
    """Monte Carlo settings. Both light passes render their spectra without spectral noise on
    neutral surfaces (see :mod:`synth.render.compile`), so samples go to the pixel footprint,
    the speckle edges and the light transport. The projector pass carries the signal and most of
    the noise (a camera pixel straddles speckle-cell edges; at 1/3 resolution nearly all do), so
    it gets the samples: measured on a sampled scene at 640x400, the decoded phase is off a
    256-spp reference by 0.28 rad RMS at 4 spp and 0.10 rad at 16 spp. The ambient pass, a smooth
    3-30 % of the signal, is rendered with direct light at few samples (its render noise is 0.4x
    the sensor shot noise at 4 spp there)."""

    projector_spp: int = Field(16, ge=1, le=4096, description="samples per pixel, projector pass (per render)")
    ambient_spp: int = Field(4, ge=1, le=4096, description="samples per pixel, ambient pass (per render)")
    sampler: SamplerName = Field(
        "multijitter", description="Mitsuba sampler for the radiance passes. 'multijitter' (correlated "
        "multi-jittered) is the default: 'ldsampler' draws every 2-D dimension from one scrambled (0,2) point "
        "set, only permuted, which correlates the thin lenses' aperture samples with the pixel samples and "
        "biases defocus (measured: a thin-lens projector's blur came out 25 % too weak)")
    projector_max_depth: int = Field(3, ge=2, le=64, description="path length in the projector pass (2 = direct light only)")
    ambient_max_depth: int = Field(
        2, ge=2, le=64, description="path length in the ambient pass (2 = direct light only, the default: ambient interreflections are a small, smooth term)"
    )
    projector_spectral: str = Field(
        "primary",
        description="how the projector pass is split into renders: 'exact' (9 per camera, primary x channel; "
        "no spectral noise on neutral surfaces), 'primary' (3 per camera, one per LED with a three-band film; "
        "unbiased, 2-6 % per-pixel spectral noise at 4 spp) or 'factorised' (3 per camera; up to ~5 % bias on "
        "saturated colours); see synth.render.compile",
    )
    gt_tolerance_px: float = Field(0.01, gt=0, le=1.0, description="largest allowed GT reprojection error")

    @field_validator("projector_spectral")
    @classmethod
    def _check_method(cls, v: str) -> str:
        PROJECTOR_SPECTRAL_METHODS.get_method(v, key="render.projector_spectral")
        return v

    @model_validator(mode="after")
    def _check_pow2(self) -> "RenderConfig":
        if self.sampler in ("ldsampler",):
            for key in ("projector_spp", "ambient_spp"):
                n = getattr(self, key)
                if n < 4 or n & (n - 1) or (n.bit_length() - 1) % 2:
                    raise ValueError(f"{key}={n}: the {self.sampler} sampler needs a power of four >= 4 (4, 16, 64, ...)")
        if self.sampler == "stratified" or self.sampler == "orthogonal":
            for key in ("projector_spp", "ambient_spp"):
                n = getattr(self, key)
                r = int(round(n**0.5))
                if r * r != n:
                    raise ValueError(f"{key}={n}: the {self.sampler} sampler needs a square number")
        return self


@dataclass
class RenderedSample:
    """Linear passes (QE-weighted photon radiance, photons s⁻¹ m⁻² sr⁻¹, float32 [H, W, 3] with
    camera channels R, G, B) and the GT of both cameras. ``projector_primaries`` splits each
    camera's projector pass by the primary that emitted the light, float32 [3, H, W, 3] (primary
    R, G, B first); ``projector`` is their sum (accumulated in float64 over every render, then
    rounded once, as round one stored it)."""

    projector: tuple[np.ndarray, np.ndarray]
    ambient: tuple[np.ndarray, np.ndarray]
    gt: tuple[CameraGroundTruth, CameraGroundTruth]
    timing_s: dict[str, float] = field(default_factory=dict)
    projector_primaries: tuple[np.ndarray, np.ndarray] | None = None


def _render(mi, scene, sensor: int, spp: int, seed: int, integrator=None) -> np.ndarray:
    kw = {} if integrator is None else {"integrator": integrator}
    img = mi.render(scene, sensor=sensor, spp=spp, seed=seed, **kw)
    return np.array(img, dtype=np.float32)


def _seed32(seed: int, *keys: int) -> int:
    return int(np.random.SeedSequence([seed, *keys]).generate_state(1, dtype=np.uint32)[0])


def render_sample(
    spec,
    rig: StereoRig,
    pattern_rgb: np.ndarray,
    spectra: SpectralInputs,
    cfg: RenderConfig,
    seed: int,
    *,
    passes: tuple[str, ...] = ("projector", "ambient"),
    lenses: tuple[CameraOpticsConfig, CameraOpticsConfig] | None = None,
) -> RenderedSample:
    """Render the projector and ambient passes of both cameras and their GT.

    ``seed`` fixes every Monte Carlo sample: the same spec, config and seed give identical
    arrays. ``lenses``: the cameras' lenses; a thin-lens model renders the radiance passes through
    Mitsuba's ``thinlens`` (defocus); the GT pass is always the pinhole (None: pinholes).
    """
    mi = mitsuba()
    timing: dict[str, float] = {}
    t0 = time.perf_counter()
    meshes = build_meshes(spec)
    timing["meshes_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    has_ambient = "ambient" in passes and spec.ambient.is_on()
    common = {"sampler": cfg.sampler, "projector_spectral": cfg.projector_spectral, "meshes": meshes, "lenses": lenses}
    proj_dict = compile_scene(spec, rig, pattern_rgb, spectra, "projector", spp=cfg.projector_spp,
                              max_depth=cfg.projector_max_depth, **common)
    texture = proj_dict["projector"]["irradiance"]
    scenes = {"projector": mi.load_dict(proj_dict)}
    if has_ambient:
        scenes["ambient"] = mi.load_dict(
            compile_scene(spec, rig, None, spectra, "ambient", spp=cfg.ambient_spp, max_depth=cfg.ambient_max_depth, **common)
        )
    timing["load_s"] = time.perf_counter() - t0
    zeros = [np.zeros((c.height_px, c.width_px, 3), np.float32) for c in rig.cameras]
    out: dict[str, list[np.ndarray]] = {"projector": list(zeros), "ambient": list(zeros)}
    primaries = [np.zeros((3, *z.shape), np.float32) for z in zeros]
    n_proj = len(light_pass_renders(spec, spectra, "projector", cfg.projector_spectral))
    for light, spp, stream in (("projector", cfg.projector_spp, 1), ("ambient", cfg.ambient_spp, 2)):
        t0 = time.perf_counter()
        if light in scenes and light in passes:
            renders = light_pass_renders(spec, spectra, light, cfg.projector_spectral)
            # One seed per camera and pass, shared by its single-band renders: every band sees
            # the same sub-pixel positions and light paths, so the Monte Carlo error is common
            # to the channels (an edge slightly misplaced, a path more or less) instead of
            # independent per channel, which would scramble the R:G:B ratios that code φ.
            for i in range(2):
                acc = np.zeros(zeros[i].shape, dtype=np.float64)
                acc_k = np.zeros((3, *zeros[i].shape), dtype=np.float64) if light == "projector" else None
                for j, r in enumerate(renders):
                    if r.primary is not None:
                        texture.set_primary(r.primary)
                    m = r.to_camera()
                    img = _render(mi, scenes[light], sensor_index(len(renders), i, j), spp, _seed32(seed, stream, i))
                    contrib = img[..., : m.shape[0]].astype(np.float64) @ m
                    acc += contrib
                    if acc_k is not None:
                        acc_k[r.primary] += contrib
                out[light][i] = (acc * PHOTONS_PER_J_AT_REF).astype(np.float32)
                if acc_k is not None:
                    primaries[i] = (acc_k * PHOTONS_PER_J_AT_REF).astype(np.float32)
            texture.set_primary(None)
        timing[f"{light}_s"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    aov = mi.load_dict({"type": "aov", "aovs": "pos:position,nrm:sh_normal,dist:depth"})
    gts = []
    for i in range(2):
        a = _render(mi, scenes["projector"], sensor_index(n_proj, i, None), 1, 0, integrator=aov)
        hit = a[..., 6] > 0
        nrm = a[..., 3:6]
        gts.append(camera_ground_truth(scenes["projector"], rig, i, a[..., 0:3], nrm, hit))
    timing["gt_s"] = time.perf_counter() - t0
    for light in out:
        for img in out[light]:
            if not np.all(np.isfinite(img)):
                raise FloatingPointError(f"the {light} pass has {int((~np.isfinite(img)).sum())} non-finite values")
    return RenderedSample(tuple(out["projector"]), tuple(out["ambient"]), tuple(gts), timing,
                          (primaries[0], primaries[1]))
