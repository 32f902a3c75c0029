"""What the optics cost and how far the cheap defocus is from the thin-lens render.

* :func:`camera_effect_costs`: seconds per full-resolution pair that each camera-lens effect adds
  to the camera stage (each alone on an otherwise ideal lens, against the pinhole), on real
  rendered passes of a sampled scene;
* :func:`projector_effect_costs`: seconds the projector lens (prefiltered defocus, per-primary
  slide warps) and the box pattern filter add to the projector pass of a full-resolution pair;
* :func:`thin_lens_render_cost`: the thin lens rendered by Mitsuba's ``thinlens`` sensor
  (``defocus: render``) against the pinhole render (whose defocus comes from the depth) at equal
  render noise: the render noise of each (two seeds), and the samples and seconds the thin-lens
  render needs to match the pinhole's noise (by the 1/√spp law from its measured noise);
* :func:`depth_defocus_error`: the camera stage's depth-layered defocus (``defocus: depth``)
  against a converged thin-lens render of a sampled scene with depth edges: the image error over
  all lit pixels and within a few pixels of the depth edges, and the phase error.

Run ``python -m synth.bench --only optics``.
"""

from __future__ import annotations

import dataclasses
import math
import time
from typing import Any

import numpy as np

#: the depth-edge band of :func:`depth_defocus_error`: pixels within this distance of a jump in
#: depth larger than ``EDGE_JUMP_M``
EDGE_RADIUS_PX = 4
EDGE_JUMP_M = 0.05


def _context(config: str, overrides: list[str]):
    from synth.config import load_config
    from synth.dataset.writer import sample_seed
    from synth.pipeline import GenerationContext
    from synth.scene.sampler import sample_scene

    cfg = load_config(config, overrides)
    ctx = GenerationContext.build(cfg)
    seed = sample_seed(cfg.seed, 0)
    return ctx, sample_scene(ctx.cfg.scene, seed, ctx.scene_rig), seed


#: camera-lens effects, each alone on an ideal thin lens (everything else off)
CAMERA_EFFECTS: dict[str, dict[str, Any]] = {
    "diffraction + aberration blur (PSF)": {"diffraction": True, "blur_sigma_px": 0.35},
    "lateral chromatic aberration": {"lateral_ca_ppm": (300.0, 0.0, -350.0)},
    "vignetting (cos^4 + mechanical)": {"natural_vignetting": True, "vignetting": 0.08},
    "distortion + OpenCV rectification": {"distortion": (-0.05, 0.02, 1e-4, -1e-4)},
    "defocus from depth": {"defocus": "depth"},
}
_IDEAL_THIN = {"model": "thinlens", "diffraction": False, "blur_sigma_px": 0.0, "lateral_ca_ppm": (0.0, 0.0, 0.0),
               "natural_vignetting": False, "vignetting": 0.0, "distortion": (0.0, 0.0, 0.0, 0.0), "defocus": "none"}


def camera_effect_costs(config: str = "render_configs/paper.yaml", repeats: int = 2) -> dict[str, Any]:
    """Seconds per pair of the camera stage (both cameras, noise on) for the pinhole, each effect
    alone and the preset's own lens, on the passes of one rendered sample of ``config``."""
    from synth.camera.pipeline import develop_pair, resolve_illuminant
    from synth.rig.lens import CameraOpticsConfig
    from synth.render.passes import render_sample

    ctx, spec, seed = _context(config, [])
    r = render_sample(spec, ctx.rig, ctx.projector_image, ctx.spectra, ctx.cfg.render, seed, lenses=ctx.cfg.camera.lenses())
    illum = resolve_illuminant(ctx.cfg.camera.wb_illuminant, spec.ambient.illuminant, ctx.projector_white)
    depths = (r.gt[0].depth_m, r.gt[1].depth_m)
    base = ctx.camera_setups()

    def pair_s(optics: CameraOpticsConfig | None) -> float:
        setups = base if optics is None else tuple(dataclasses.replace(s, optics=optics) for s in base)
        times = []
        for _ in range(repeats + 1):  # the first call builds the lens's kernels and maps (cached)
            t0 = time.perf_counter()
            develop_pair(r.projector, r.ambient, setups, ctx.cfg.ppn, illum, seed, r.projector_primaries, depths)
            times.append(time.perf_counter() - t0)
        return float(np.median(times[1:]))

    out = {"resolution": f"{ctx.rig.left.width_px}x{ctx.rig.left.height_px}",
           "pinhole_s": pair_s(CameraOpticsConfig(model="pinhole"))}
    out["effects_s"] = {name: pair_s(CameraOpticsConfig(**{**_IDEAL_THIN, **kw})) - out["pinhole_s"]
                        for name, kw in CAMERA_EFFECTS.items()}
    out["preset_lens_s"] = pair_s(None) - out["pinhole_s"]
    return out


def projector_effect_costs(config: str = "render_configs/paper.yaml") -> dict[str, Any]:
    """Seconds of the projector pass of one pair (both cameras) with the preset's projector lens
    and pattern filter, against a pinhole projector and against the point-lookup pattern."""
    from synth.render.passes import render_sample

    out: dict[str, Any] = {}
    for name, sets in (("preset", []), ("pinhole projector", ["rig.projector.optics.model=pinhole"]),
                       ("nearest pattern lookup", ["render.projector_filter=nearest"])):
        ctx, spec, seed = _context(config, sets)
        times = []
        for k in range(2):  # the first render compiles the kernels
            rr = render_sample(spec, ctx.rig, ctx.projector_image, ctx.spectra, ctx.cfg.render, seed + k,
                               passes=("projector",), lenses=ctx.cfg.camera.lenses())
            times.append(rr.timing_s["projector_s"])
        out[name] = times[-1]
        out["resolution"] = f"{ctx.rig.left.width_px}x{ctx.rig.left.height_px}"
    return out


def _projector_phase(rgb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    from synth.bench.noise import _decode

    return _decode(rgb)


def _selected(ctx, gt, mod: np.ndarray) -> np.ndarray:
    from synth.bench.noise import MODULATED_FRACTION

    base = gt.lit & gt.nonoccluded & np.isfinite(gt.disparity_px)
    return base & (mod > MODULATED_FRACTION * np.percentile(mod[base], 99)) if base.any() else base


def _developed(ctx, spec, passes, gt, optics) -> np.ndarray:
    """The left camera's linear rectified image, every random sensor term off."""
    from synth.camera.pipeline import develop_camera, resolve_illuminant, temporal_noise_rng

    s = ctx.camera_setups()[0]
    s = dataclasses.replace(s, sensor=s.sensor.model_copy(update={"noise": False}), optics=optics)
    illum = resolve_illuminant(ctx.cfg.camera.wb_illuminant, spec.ambient.illuminant, ctx.projector_white)
    proj, amb, prim = passes
    return develop_camera(proj, amb, s, ctx.cfg.ppn, illum, temporal_noise_rng(0, 0), prim, 0.25, gt.depth_m)


def thin_lens_render_cost(config: str = "render_configs/default.yaml", spp_factor: int = 4) -> dict[str, Any]:
    """Render noise (two seeds, linear projector pass, phase RMS) and seconds of the projector pass
    of the pinhole camera render (the preset) and of the camera's thin lens rendered by Mitsuba
    (``defocus: render``, multi-jittered sampler and point-lookup pattern: the aperture needs
    random samples) at the preset's samples and ``spp_factor`` times them."""
    from synth.bench.noise import _wrapped
    from synth.render.passes import render_sample

    def measure(sets: list[str]) -> dict[str, Any]:
        ctx, spec, seed = _context(config, sets)
        rr = [render_sample(spec, ctx.rig, ctx.projector_image, ctx.spectra, ctx.cfg.render, seed + k,
                            passes=("projector",), lenses=ctx.cfg.camera.lenses()) for k in range(2)]
        phi = [_projector_phase(x.projector[0]) for x in rr]
        sel = _selected(ctx, rr[0].gt[0], phi[0][1])
        return {"spp": ctx.cfg.render.projector_spp, "noise_rad": float(np.sqrt(np.mean(_wrapped(phi[0][0] - phi[1][0])[sel] ** 2))),
                "seconds": rr[1].timing_s["projector_s"]}

    ctx, _, _ = _context(config, [])
    spp = ctx.cfg.render.projector_spp
    thin = ["camera.optics.defocus=render", "render.projector_sampler=multijitter", "render.projector_filter=nearest"]
    out = {"pinhole": measure([]), "thin_lens": measure(thin),
           "thin_lens_more": measure([*thin, f"render.projector_spp={spp * spp_factor}"])}
    t = out["thin_lens_more"]
    need = t["spp"] * (t["noise_rad"] / out["pinhole"]["noise_rad"]) ** 2
    out["thin_lens_spp_for_pinhole_noise"] = need
    out["thin_lens_seconds_for_pinhole_noise"] = t["seconds"] * need / t["spp"]
    out["cost_ratio_at_equal_noise"] = out["thin_lens_seconds_for_pinhole_noise"] / out["pinhole"]["seconds"]
    return out


def depth_defocus_error(config: str = "render_configs/default.yaml", reference_spp: int = 256,
                        overrides: list[str] | None = None) -> dict[str, Any]:
    """The depth-layered defocus of the camera stage against a thin-lens render at
    ``reference_spp`` (multi-jittered, point-lookup pattern) of the first sampled scene of
    ``config``; both through the same camera stage with the noise off and the rest of the lens
    as configured. Errors relative to the mean lit signal."""
    from synth.bench.noise import _wrapped
    from synth.render.passes import render_projector_crop, render_sample

    ctx, spec, seed = _context(config, list(overrides or []))
    lens = ctx.cfg.camera.lenses()[0]
    if not lens.thin_lens:
        raise ValueError(f"{config}: camera.optics is not a thin lens; nothing to compare")
    r = render_sample(spec, ctx.rig, ctx.projector_image, ctx.spectra, ctx.cfg.render, seed, passes=("projector",),
                      lenses=ctx.cfg.camera.lenses())
    gt = r.gt[0]
    w, h = ctx.rig.left.width_px, ctx.rig.left.height_px
    rendered_lens = lens.model_copy(update={"defocus": "render"})
    ref_cfg = ctx.cfg.render.model_copy(update={"projector_spp": reference_spp, "projector_sampler": "multijitter",
                                                "projector_filter": "nearest"})
    t0 = time.perf_counter()
    ref, ref_prim = render_projector_crop(spec, ctx.rig, ctx.projector_image, ctx.spectra, ref_cfg, seed + 3,
                                          (0, 0, w, h), lenses=(rendered_lens, rendered_lens), with_primaries=True)
    ref_s = time.perf_counter() - t0
    zero = np.zeros_like(ref)
    # the thin-lens render already holds the defocus: the camera stage adds the rest of the lens
    ref_img = _developed(ctx, spec, (ref, zero, ref_prim), gt, rendered_lens)
    dep_img = _developed(ctx, spec, (r.projector[0], zero, r.projector_primaries[0]), gt, lens)
    lit = gt.lit & np.isfinite(gt.depth_m)
    z = np.where(np.isfinite(gt.depth_m), gt.depth_m, 1e3)
    jump = np.zeros_like(lit)
    jump[:, 1:] |= np.abs(np.diff(z, axis=1)) > EDGE_JUMP_M
    jump[1:, :] |= np.abs(np.diff(z, axis=0)) > EDGE_JUMP_M
    import cv2

    k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * EDGE_RADIUS_PX + 1,) * 2)
    edge = cv2.dilate(jump.astype(np.uint8), k) > 0
    a, b = dep_img.linear_rgb.astype(np.float64), ref_img.linear_rgb.astype(np.float64)
    scale = float(np.mean(b[lit]))
    diff = np.sqrt(np.mean((a - b) ** 2, axis=-1)) / scale

    def rms(m: np.ndarray) -> float:
        return float(np.sqrt(np.mean(diff[m] ** 2))) if m.any() else float("nan")

    sel = _selected(ctx, gt, ref_img.ppn.modulation.astype(np.float64))
    dphi = _wrapped(dep_img.ppn.phase_rad.astype(np.float64) - ref_img.ppn.phase_rad.astype(np.float64))
    return {
        "resolution": f"{w}x{h}", "reference_spp": reference_spp, "reference_s": ref_s,
        "image_rel_rms_lit": rms(lit), "image_rel_rms_edges": rms(lit & edge), "image_rel_rms_away_from_edges": rms(lit & ~edge),
        "edge_pixels": int((lit & edge).sum()), "lit_pixels": int(lit.sum()),
        "phase_rms_rad": float(np.sqrt(np.mean(dphi[sel] ** 2))) if sel.any() else math.nan,
        "phase_rms_rad_edges": float(np.sqrt(np.mean(dphi[sel & edge] ** 2))) if (sel & edge).any() else math.nan,
    }


def _plane_passes(scale: float, sets: list[str]) -> tuple[Any, dict[str, np.ndarray]]:
    """The left camera's projector pass of ``scenes/plane_1m.yaml`` under ``default.yaml`` at
    ``scale`` with a linear projector (and ``sets``)."""
    from synth.config import load_config
    from synth.data import data_dir
    from synth.pipeline import GenerationContext
    from synth.render.passes import render_sample
    from synth.scene.spec import load_scene

    cfg = load_config("render_configs/default.yaml", [f"rig.resolution_scale={scale!r}",
                                                      "rig.projector.response.model=linear", *sets])
    ctx = GenerationContext.build(cfg)
    spec = load_scene(data_dir("scenes") / "plane_1m.yaml")
    r = render_sample(spec, ctx.rig, ctx.projector_image, ctx.spectra, ctx.cfg.render, 1234, passes=("projector",),
                      lenses=ctx.cfg.camera.lenses())
    return ctx, {"proj": r.projector[0], "prim": r.projector_primaries[0] if r.projector_primaries else None,
                 "depth": r.gt[0].depth_m, "lit": r.gt[0].lit}


def _develop_quiet(ctx, d: dict[str, np.ndarray], repeats: int = 1, **sensor) -> tuple[Any, float]:
    """The left camera's images of the projector pass alone (ambient off), every random sensor
    term off; the median seconds of ``repeats`` calls after a first one (caches)."""
    from synth.camera.pipeline import develop_camera, temporal_noise_rng

    s = ctx.camera_setups()[0]
    s = dataclasses.replace(s, sensor=s.sensor.model_copy(update={"noise": False, **sensor}))
    zero = np.zeros_like(d["proj"])
    times = []
    for _ in range(repeats + 1):
        t0 = time.perf_counter()
        im = develop_camera(d["proj"], zero, s, ctx.cfg.ppn, "D65", temporal_noise_rng(0, 0), d["prim"], 0.25, d["depth"])
        times.append(time.perf_counter() - t0)
    return im, float(np.median(times[1:])) if repeats else times[0]


def native_pitch_phase_error(scale: float = 1.0 / 3.0, border_px: int = 8, repeats: int = 2) -> dict[str, Any]:
    """Issue 20.1: the PPN phase error against the ideal pass (the rendered projector pass decoded
    without a camera) on ``scenes/plane_1m.yaml``, ``default.yaml`` with a linear projector, noise
    and ambient off, left camera: at ``scale`` with the mosaic at the native pitch (each upsampler
    of :data:`synth.camera.pitch.PITCH_UPSAMPLERS`) and at the binned pitch, against a
    full-resolution render developed by the native camera and then area-downsampled by 1/scale.
    Pixels: lit, modulated, ``border_px`` away from the frame. Also the seconds of one camera's
    development (``repeats`` after a warm-up)."""
    from synth.bench.noise import _decode, _wrapped
    from synth.camera.pitch import PITCH_UPSAMPLERS, native_factor, native_to_render

    ctx_s, d_s = _plane_passes(scale, [])
    ctx_1, d_1 = _plane_passes(1.0, [])
    b = native_factor(ctx_s.rig.left.pixel_pitch_um, ctx_s.rig.left.native_pixel_pitch_um)
    phi_s, mod_s = _decode(d_s["proj"])
    sel = d_s["lit"] & (mod_s > 0.1 * np.percentile(mod_s, 99))
    sel[:border_px] = sel[-border_px:] = False
    sel[:, :border_px] = sel[:, -border_px:] = False

    def err(linear: np.ndarray, ref: np.ndarray) -> float:
        return float(np.sqrt(np.mean(_wrapped(_decode(linear)[0] - ref)[sel] ** 2)))

    full, full_s = _develop_quiet(ctx_1, d_1, repeats)
    full_ds = native_to_render(full.linear_rgb, b)
    out: dict[str, Any] = {"resolution": f"{ctx_s.rig.left.width_px}x{ctx_s.rig.left.height_px}", "native_factor": b,
                           "pixels": int(sel.sum()),
                           "full_res_downsampled_rad": err(full_ds, phi_s),
                           "full_res_downsampled_vs_its_own_ideal_rad": err(full_ds, _decode(native_to_render(d_1["proj"], b))[0]),
                           "full_res_camera_s": full_s}
    im, t = _develop_quiet(ctx_s, d_s, repeats, mosaic_pitch="binned")
    out["binned"] = {"phase_rad": err(im.linear_rgb, phi_s), "camera_s": t}
    for name in PITCH_UPSAMPLERS:
        im, t = _develop_quiet(ctx_s, d_s, repeats, mosaic_pitch="native", native_upsample=name)
        out[f"native_{name}"] = {"phase_rad": err(im.linear_rgb, phi_s), "camera_s": t}
    for v in out.values():
        if isinstance(v, dict):
            v["ratio_to_full_res"] = v["phase_rad"] / out["full_res_downsampled_rad"]
    return out


def lens_warp_error(repeats: int = 2) -> dict[str, Any]:
    """Issue 22.2: each lens-warp interpolation (``camera.optics.warp_interpolation``) against
    ``spline3`` (scipy's cubic B-spline, the method before) on the full-resolution projector pass
    of ``scenes/plane_1m.yaml`` after the PSF blur, the default lens (lateral colour + distortion),
    all three channels: image RMS relative to the mean and phase RMS over the modulated pixels
    (16 px from the frame), and seconds per camera (three channels)."""
    import cv2

    from synth.bench.noise import _decode, _wrapped
    from synth.camera import optics as opt

    ctx, d = _plane_passes(1.0, [])
    s = ctx.camera_setups()[0]
    plan = opt.optics_plan(s.camera, s.optics, s.qe_name)
    img = np.asarray(d["proj"], np.float32) / np.float32(d["proj"].mean())
    blur = [cv2.filter2D(np.ascontiguousarray(img[..., c]), -1, plan.kernels[c], borderType=cv2.BORDER_REFLECT)
            for c in range(3)]

    def warp(name: str) -> tuple[np.ndarray, float]:
        fn = opt.WARP_METHODS[name]
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            out = np.stack([fn(blur[c], plan.raw_maps[c]) for c in range(3)], -1)
            times.append(time.perf_counter() - t0)
        return out, float(np.median(times))

    ref, ref_s = warp("spline3")
    phi, mod = _decode(ref)
    sel = mod > 0.1 * np.percentile(mod, 99)
    sel[:16] = sel[-16:] = False
    sel[:, :16] = sel[:, -16:] = False
    out: dict[str, Any] = {"resolution": f"{s.camera.width_px}x{s.camera.height_px}", "spline3_s": ref_s}
    for name in opt.WARP_METHODS:
        if name == "spline3":
            continue
        w, t = warp(name)
        out[name] = {"seconds": t, "image_rel_rms": float(np.sqrt(np.mean((w - ref)[sel] ** 2)) / float(ref[sel].mean())),
                     "phase_rms_rad": float(np.sqrt(np.mean(_wrapped(_decode(w)[0] - phi)[sel] ** 2)))}
    return out


def checker_edge_images(coc_fg_px: float, coc_bg_px: float, checker: bool = True, n: int = 1024
                        ) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]]:
    """Two equal-mean planes meeting at a vertical edge (a half-plane foreground at the left of
    column 56 over a background; 8 px checkers, or flat): (the pinhole image [48, 112], the exact
    thin lens with the aperture sampled at ``n`` points, {depth-defocus method: its result}) for
    the signed circles of confusion of the foreground and the background."""
    from synth.camera import optics as opt

    h, w, x0, period = 48, 112, 56, 8
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)

    def tex(uu: np.ndarray, vv: np.ndarray, phase: float) -> np.ndarray:
        if not checker:
            return np.ones_like(uu)
        return 0.5 + 0.4 * np.sign(np.sin(np.pi * (uu + phase) / period) * np.sin(np.pi * (vv + 0.5 * phase) / period))

    r, th = np.sqrt((np.arange(n) + 0.5) / n), np.arange(n) * math.pi * (3 - math.sqrt(5))
    ax, ay = r * np.cos(th), r * np.sin(th)
    ss = (np.arange(8) + 0.5) / 8 - 0.5
    pin = sum(np.where(u + dx < x0, tex(u + dx, v + dy, 0.0), tex(u + dx, v + dy, 3.0)) for dx in ss for dy in ss) / 64.0
    rng = np.random.default_rng(0)
    ref = np.zeros((h, w))
    cf, cb = coc_fg_px, coc_bg_px
    for k in range(0, n, 256):
        uu, vv = u[..., None] + rng.random(256) - 0.5, v[..., None] + rng.random(256) - 0.5
        uf, vf, ub, vb = uu + ax[k:k + 256] * cf / 2, vv + ay[k:k + 256] * cf / 2, uu + ax[k:k + 256] * cb / 2, vv + ay[k:k + 256] * cb / 2
        ref += np.where(uf < x0, tex(uf, vf, 0.0), tex(ub, vb, 3.0)).sum(-1)
    ref /= n
    img = np.repeat(pin[..., None], 3, axis=2).astype(np.float32)
    coc = np.where(u < x0, cf, cb)
    return pin, ref, {name: fn(img, coc)[..., 0].astype(np.float64) for name, fn in opt.DEPTH_DEFOCUS_METHODS.items()}


def checker_edge_bands(coc_px: float = 8.0, n: int = 1024) -> dict[str, Any]:
    """Issue 20.2: the bands at the edge of two equal-mean checker planes
    (:func:`checker_edge_images`), each depth-defocus method against the exact thin lens (see
    ``tests/test_defocus_layers.py``): the largest deviation of the row-mean profile across the
    edge, for a blurred foreground over a sharp background, a sharp foreground over a blurred
    background and flat (equal radiance) planes."""
    out: dict[str, Any] = {"coc_px": coc_px}
    for case, (cf, cb) in {"blurred foreground": (coc_px, 0.0), "blurred background": (0.0, -coc_px)}.items():
        for checker in (True, False):
            _, ref, results = checker_edge_images(cf, cb, checker, n)
            for name, res in results.items():
                band = res.mean(axis=0)[12:-12] / ref.mean(axis=0)[12:-12] - 1.0
                out[f"{case}, {'checker' if checker else 'flat'}, {name}"] = {
                    "band_min": float(band.min()), "band_max": float(band.max())}
    return out


def depth_defocus_methods(config: str = "render_configs/default.yaml", reference_spp: int = 256) -> dict[str, Any]:
    """:func:`depth_defocus_error` for each depth-defocus method (the same reference render)."""
    return {name: depth_defocus_error(config, reference_spp, [f"camera.optics.depth_defocus={name}"])
            for name in ("layered", "scatter")}


#: the measurements ``python -m synth.bench.optics NAME`` runs (each prints its JSON)
MEASUREMENTS: dict[str, Any] = {"pitch": native_pitch_phase_error, "warp": lens_warp_error, "edge": checker_edge_bands,
                                "defocus": depth_defocus_methods}


def main(argv: list[str] | None = None) -> int:
    import argparse

    from synth.io.text import json_text

    p = argparse.ArgumentParser(prog="python -m synth.bench.optics", description="One optics measurement, as JSON.")
    p.add_argument("name", choices=sorted(MEASUREMENTS))
    args = p.parse_args(argv)
    print(json_text(MEASUREMENTS[args.name](), indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
