"""Render one stereo sample: light passes per camera and the exact GT pass.

Rendering is linear in light, so the projector and the ambient light are rendered in separate
passes, stored as linear camera responses, and recombined later with any weights by the sensor
stage (:mod:`synth.camera.sensor`), without re-rendering.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from synth.render.backend import mitsuba
from synth.render.config import RenderConfig
from synth.render.ground_truth import CameraGroundTruth, camera_ground_truth, surface_hits
from synth.render.compile import (
    AOV_INDEX_LIMIT,
    PHOTONS_PER_J_AT_REF,
    SpectralInputs,
    aov_shape_lookup,
    build_meshes,
    compile_scene,
    light_pass_renders,
    sensor_index,
)
from synth.rig.geometry import StereoRig
from synth.rig.lens import CameraOpticsConfig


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


def _indirect(mi, cfg: RenderConfig):
    """``(spp, path at projector_max_depth, path at depth 2)``: the interreflections' integrators."""
    return (cfg.projector_indirect_spp,
            mi.load_dict({"type": "path", "max_depth": int(cfg.projector_max_depth), "hide_emitters": True}),
            mi.load_dict({"type": "path", "max_depth": 2, "hide_emitters": True}))


def _camera_light(mi, scene, texture, renders, i: int, spp: int, seed: int, stream: int, indirect=None):
    """One camera's pass: the sum of its renders (camera channels, float32 [H, W, 3]) and, for the
    projector, its split by primary (float32 [3, H, W, 3]; None for the ambient pass).

    One seed per camera and pass, shared by its renders: every band sees the same sub-pixel
    positions and light paths, so the Monte Carlo error is common to the channels (an edge
    slightly misplaced, a path more or less) instead of independent per channel, which would
    scramble the R:G:B ratios that code φ."""
    acc = None
    acc_k = None
    for j, r in enumerate(renders):
        if r.primary is not None:
            texture.set_primary(r.primary)
        m = r.to_camera()
        sensor = sensor_index(len(renders), i, j)
        img = _render(mi, scene, sensor, spp, _seed32(seed, stream, i))[..., : m.shape[0]].astype(np.float64)
        if indirect is not None:
            # interreflections: path(depth) - path(2) with one seed share every first vertex and
            # its direct light sample, which cancel exactly
            spp_i, deep, shallow = indirect
            s_i = _seed32(seed, 4, i)
            img += (_render(mi, scene, sensor, spp_i, s_i, integrator=deep)[..., : m.shape[0]].astype(np.float64)
                    - _render(mi, scene, sensor, spp_i, s_i, integrator=shallow)[..., : m.shape[0]])
        if acc is None:
            acc = np.zeros((*img.shape[:2], 3), np.float64)
            acc_k = np.zeros((3, *acc.shape), np.float64) if texture is not None else None
        acc += img @ m
        if acc_k is not None:
            if r.band_primaries is None:
                acc_k[r.primary] += img @ m
            else:  # one render of every primary: its bands sorted by primary
                for k in range(3):
                    sel = [b for b, kk in enumerate(r.band_primaries) if kk == k]
                    acc_k[k] += img[..., sel] @ m[sel]
    if texture is not None:
        texture.set_primary(None)
    total = (acc * PHOTONS_PER_J_AT_REF).astype(np.float32)
    return total, None if acc_k is None else (acc_k * PHOTONS_PER_J_AT_REF).astype(np.float32)


def render_projector_crop(spec, rig: StereoRig, pattern_rgb: np.ndarray, spectra: SpectralInputs, cfg: RenderConfig,
                          seed: int, crop_px: tuple[int, int, int, int], camera: int = 0,
                          lenses: tuple[CameraOpticsConfig, CameraOpticsConfig] | None = None,
                          with_primaries: bool = False):
    """The projector pass of one camera over the crop ``(x0, y0, width, height)`` (pixels of the
    full image), float32 [height, width, 3], as :func:`render_sample` renders it with ``cfg``
    (the same Monte Carlo samples as the full render where the sampler is per pixel): a cheap
    converged reference at many samples per pixel (:mod:`synth.bench.noise`). With
    ``with_primaries``: ``(pass, its split by primary float32 [3, height, width, 3])``, which a
    camera with per-primary exposure gains (the DLP colour sequence) needs."""
    mi = mitsuba()
    split_indirect = cfg.projector_indirect_spp is not None and cfg.projector_max_depth > 2
    d = compile_scene(spec, rig, pattern_rgb, spectra, "projector", spp=cfg.projector_spp,
                      sampler=cfg.projector_sampler_name, max_depth=2 if split_indirect else cfg.projector_max_depth,
                      projector_filter=cfg.projector_filter, projector_spectral=cfg.projector_spectral, lenses=lenses,
                      ambient_spectral=cfg.ambient_spectral, crop_px=crop_px)
    texture = d["projector"]["irradiance"]
    if cfg.projector_filter == "box":
        texture.set_box(0.5 * rig.projector.fx_px / rig.left.fx_px / math.sqrt(cfg.projector_spp))
    scene = mi.load_dict(d)
    renders = light_pass_renders(spec, spectra, "projector", cfg.projector_spectral)
    total, split = _camera_light(mi, scene, texture, renders, camera, cfg.projector_spp, seed, 1,
                                 _indirect(mi, cfg) if split_indirect else None)
    return (total, split) if with_primaries else total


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
    common = {"projector_spectral": cfg.projector_spectral, "meshes": meshes, "lenses": lenses,
              "ambient_spectral": cfg.ambient_spectral}
    split_indirect = cfg.projector_indirect_spp is not None and cfg.projector_max_depth > 2
    proj_dict = compile_scene(spec, rig, pattern_rgb, spectra, "projector", spp=cfg.projector_spp,
                              sampler=cfg.projector_sampler_name,
                              max_depth=2 if split_indirect else cfg.projector_max_depth,
                              projector_filter=cfg.projector_filter, **common)
    texture = proj_dict["projector"]["irradiance"]
    if cfg.projector_filter == "box":
        # the footprint of one of a pixel's spp strata on a fronto-parallel surface, in projector
        # pixels (cameras and projector share the plane z = 0, so it does not depend on depth)
        texture.set_box(0.5 * rig.projector.fx_px / rig.left.fx_px / math.sqrt(cfg.projector_spp))
    scenes = {"projector": mi.load_dict(proj_dict)}
    if has_ambient:
        scenes["ambient"] = mi.load_dict(
            compile_scene(spec, rig, None, spectra, "ambient", spp=cfg.ambient_spp, max_depth=cfg.ambient_max_depth,
                          sampler=cfg.sampler, light_samples=cfg.ambient_light_samples, **common)
        )
    timing["load_s"] = time.perf_counter() - t0
    zeros = [np.zeros((c.height_px, c.width_px, 3), np.float32) for c in rig.cameras]
    out: dict[str, list[np.ndarray]] = {"projector": list(zeros), "ambient": list(zeros)}
    primaries = [np.zeros((3, *z.shape), np.float32) for z in zeros]
    n_proj = len(light_pass_renders(spec, spectra, "projector", cfg.projector_spectral))
    for light, spp, stream in (("projector", cfg.projector_spp, 1), ("ambient", cfg.ambient_spp, 2)):
        t0 = time.perf_counter()
        if light in scenes and light in passes:
            renders = light_pass_renders(spec, spectra, light, cfg.projector_spectral, cfg.ambient_spectral)
            indirect = _indirect(mi, cfg) if light == "projector" and split_indirect else None
            for i in range(2):
                total, split = _camera_light(mi, scenes[light], texture if light == "projector" else None, renders, i,
                                             spp, seed, stream, indirect)
                out[light][i] = total
                if split is not None:
                    primaries[i] = split
        timing[f"{light}_s"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    # one ray through each pixel centre: which triangle it hits (the hit point is rebuilt from
    # it exactly, surface_hits), Mitsuba's float32 point (for the check) and the shading normal
    aov = mi.load_dict({"type": "aov",
                        "aovs": "pos:position,nrm:sh_normal,dist:depth,sid:shape_index,pid:prim_index"})
    shape_of = aov_shape_lookup(mi, scenes["projector"], len(spec.shapes))
    if max((len(m[1]) for m in meshes), default=0) >= AOV_INDEX_LIMIT:
        raise ValueError(f"a mesh has {max(len(m[1]) for m in meshes)} faces: a float32 AOV cannot index them exactly")
    gts = []
    for i in range(2):
        a = _render(mi, scenes["projector"], sensor_index(n_proj, i, None), 1, 0, integrator=aov)
        hit = a[..., 6] > 0
        hits = surface_hits(rig.cameras[i], meshes, shape_of(a[..., 7]), np.rint(a[..., 8]).astype(np.int64), hit,
                            a[..., 0:3])
        gts.append(camera_ground_truth(scenes["projector"], rig, i, hits, np.ascontiguousarray(a[..., 3:6])))
    timing["gt_s"] = time.perf_counter() - t0
    for light in out:
        for img in out[light]:
            if not np.all(np.isfinite(img)):
                raise FloatingPointError(f"the {light} pass has {int((~np.isfinite(img)).sum())} non-finite values")
    return RenderedSample(tuple(out["projector"]), tuple(out["ambient"]), tuple(gts), timing,
                          (primaries[0], primaries[1]))
