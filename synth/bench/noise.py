"""The noise budget of a preset: render noise against the noise of the camera it simulates.

For a few sampled scenes of a config, over the pixels that carry the code (lit, non-occluded, and
modulated: PPN modulation above ``MODULATED_FRACTION`` of the frame's 99th percentile), left
camera:

* ``render``: the RMS of the wrapped difference between the phases decoded from the linear
  projector pass of two render seeds (no camera): √2 times one render's noise;
* ``render_through_camera``: the same two renders, both passes, developed by the camera stages
  with every random sensor term off (what of the render noise reaches the images, after the
  lens's blur, the ambient pass's own noise included);
* ``sensor``: one render developed with two temporal-noise seeds (the camera's own noise), also
  a difference of two realisations, so ``render / sensor`` compares like with like;
* ``render_vs_reference``: one render against a converged reference (the same scene's projector
  pass at ``REFERENCE_SPP`` samples with the point-lookup pattern and the multi-jittered sampler,
  over a central crop, :data:`REFERENCE_CROP_PX`): the render's noise *and* its bias (the
  pattern pre-filter, a deterministic sampler's quadrature error, a spectral factorisation),
  compared with one sensor realisation (``sensor / √2``).

Run ``python -m synth.bench.noise --config render_configs/paper.yaml --scenes 3`` or the ``noise``
section of ``make bench``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

#: pixels count as modulated above this fraction of the frame's 99th-percentile modulation
MODULATED_FRACTION = 0.1
#: samples per pixel of the converged reference
REFERENCE_SPP = 1024
#: the reference's crop, centred: half the image width and height, at most this many pixels
REFERENCE_CROP_PX = (320, 200)


def _wrapped(x: np.ndarray) -> np.ndarray:
    return np.angle(np.exp(1j * x))


def _decode(rgb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    from synth.camera.ppn import ppn
    from synth.camera.config import PpnConfig

    r = ppn(np.asarray(rgb, dtype=np.float64), PpnConfig(min_modulation=0.0))
    return r.phase_rad.astype(np.float64), r.modulation.astype(np.float64)


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x)))) if x.size else float("nan")


def reference_crop(width_px: int, height_px: int) -> tuple[int, int, int, int]:
    """``(x0, y0, width, height)`` of the reference's centred crop (:data:`REFERENCE_CROP_PX`)."""
    w, h = min(width_px // 2, REFERENCE_CROP_PX[0]), min(height_px // 2, REFERENCE_CROP_PX[1])
    return (width_px - w) // 2, (height_px - h) // 2, w, h


def scene_noise(ctx, spec, seed: int, reference: bool = True) -> dict[str, Any]:
    """The phase-noise figures of one scene (left camera) and the seconds of one pair."""
    from synth.camera.pipeline import develop_camera, resolve_illuminant, temporal_noise_rng
    from synth.pipeline import render_and_develop
    from synth.io.passes import stored_passes
    from synth.render.passes import render_projector_crop, render_sample

    t0 = time.perf_counter()
    rendered, _, images = render_and_develop(ctx, spec, seed)
    pair_s = time.perf_counter() - t0
    other = render_sample(spec, ctx.rig, ctx.projector_image, ctx.spectra, ctx.cfg.render, seed + 1,
                          lenses=ctx.cfg.camera.lenses())
    gt = rendered.gt[0]
    ex = ctx.cfg.export
    setups = ctx.camera_setups()
    illum = resolve_illuminant(ctx.cfg.camera.wb_illuminant, spec.ambient.illuminant, ctx.projector_white)

    phi_a, mod_a = _decode(rendered.projector[0])
    phi_b, _ = _decode(other.projector[0])
    base = gt.lit & gt.nonoccluded & np.isfinite(gt.disparity_px)
    modulated = base & (mod_a > MODULATED_FRACTION * np.percentile(mod_a[base], 99)) if base.any() else base

    def develop(r, sensor_seed: int, noise: bool) -> np.ndarray:
        s = setups[0] if noise else dataclasses.replace(setups[0], sensor=setups[0].sensor.model_copy(update={"noise": False}))
        prim = r.projector_primaries[0] if ex.write_projector_primaries else None
        p = stored_passes(r.projector[0], prim, **ctx.pass_storage(0, projector=True))
        a = stored_passes(r.ambient[0], None, **ctx.pass_storage(0, projector=False))
        return develop_camera(p.total, a.total, s, ctx.cfg.ppn, illum, temporal_noise_rng(sensor_seed, 0),
                              p.primaries, 0.25, r.gt[0].depth_m).ppn.phase_rad.astype(np.float64)

    sensor = _wrapped(develop(rendered, 101, True) - develop(rendered, 202, True))
    through = _wrapped(develop(rendered, 101, False) - develop(other, 101, False))
    render = _wrapped(phi_a - phi_b)
    sel = modulated
    out = {
        "pixels": int(sel.sum()),
        "render_rms_rad": _rms(render[sel]),
        "render_median_abs_rad": float(np.median(np.abs(render[sel]))) if sel.any() else float("nan"),
        "render_through_camera_rms_rad": _rms(through[sel]),
        "sensor_rms_rad": _rms(sensor[sel]),
        "pair_s": pair_s,
        "render_s": float(sum(v for k, v in rendered.timing_s.items() if k in ("projector_s", "ambient_s", "gt_s"))),
    }
    if reference:
        rc = ctx.cfg.render.model_copy(update={"projector_spp": REFERENCE_SPP, "projector_filter": "nearest",
                                               "projector_sampler": "multijitter",
                                               "projector_indirect_spp": ctx.cfg.render.projector_indirect_spp and REFERENCE_SPP})
        x0, y0, w, h = crop = reference_crop(ctx.rig.left.width_px, ctx.rig.left.height_px)
        t0 = time.perf_counter()
        ref = render_projector_crop(spec, ctx.rig, ctx.projector_image, ctx.spectra, rc, seed + 7, crop,
                                    lenses=ctx.cfg.camera.lenses())
        phi_ref, _ = _decode(ref)
        win = (slice(y0, y0 + h), slice(x0, x0 + w))
        err = _wrapped(phi_a[win] - phi_ref)
        # the sensor noise of one realisation over the same pixels
        sel_c = sel[win]
        out.update({"reference_pixels": int(sel_c.sum()), "render_vs_reference_rms_rad": _rms(err[sel_c]),
                    "sensor_in_crop_rms_rad": _rms(sensor[win][sel_c]), "reference_s": time.perf_counter() - t0})
    return out


def preset_noise(config: str | Path | None, scenes: int = 3, overrides: tuple[str, ...] = (),
                 reference: bool = True) -> dict[str, Any]:
    """:func:`scene_noise` over the first ``scenes`` samples of a config, pooled (RMS over all
    selected pixels) and per scene."""
    from synth.config import load_config
    from synth.dataset.writer import sample_seed
    from synth.pipeline import GenerationContext
    from synth.scene.sampler import sample_scene

    cfg = load_config(config, list(overrides))
    ctx = GenerationContext.build(cfg)
    rows = []
    for i in range(scenes):
        seed = sample_seed(cfg.seed, i)
        rows.append(scene_noise(ctx, sample_scene(ctx.cfg.scene, seed, ctx.scene_rig), seed, reference))

    def pooled(key: str, weight: str = "pixels") -> float:
        w = np.array([r[weight] for r in rows], dtype=np.float64)
        return float(math.sqrt(np.sum(w * np.square([r[key] for r in rows])) / w.sum()))

    out = {k: pooled(k) for k in ("render_rms_rad", "render_through_camera_rms_rad", "sensor_rms_rad")}
    out["ratio_render_to_sensor"] = out["render_rms_rad"] / out["sensor_rms_rad"]
    out["ratio_through_camera_to_sensor"] = out["render_through_camera_rms_rad"] / out["sensor_rms_rad"]
    if reference:
        out["render_vs_reference_rms_rad"] = pooled("render_vs_reference_rms_rad", "reference_pixels")
        # one realisation against one realisation of the sensor noise
        out["ratio_reference_error_to_sensor"] = (out["render_vs_reference_rms_rad"]
                                                  / (pooled("sensor_in_crop_rms_rad", "reference_pixels") / math.sqrt(2.0)))
    out["pair_s_steady"] = float(np.mean([r["pair_s"] for r in rows[1:]])) if len(rows) > 1 else rows[0]["pair_s"]
    out["resolution"] = f"{ctx.rig.left.width_px}x{ctx.rig.left.height_px}"
    out["scenes"] = rows
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m synth.bench.noise", description=__doc__.split("\n\n")[0])
    p.add_argument("--config", type=Path, default=None)
    p.add_argument("--scenes", type=int, default=3)
    p.add_argument("--set", action="append", default=[], dest="overrides")
    p.add_argument("--no-reference", action="store_true", help="skip the converged reference (its render is the slow part)")
    p.add_argument("--json", type=Path, default=None, help="also write the figures here")
    args = p.parse_args(argv)
    res = preset_noise(args.config, args.scenes, tuple(args.overrides), not args.no_reference)
    text = json.dumps(res, indent=1)
    if args.json is not None:
        args.json.write_text(text + "\n")
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
