"""The render-noise budget of the study's datasets: the Monte Carlo noise of the renders, as it
reaches the camera's images, against the camera's own noise, at every camera setting the study
develops (each domain, each ablation strength).

For the first scenes of a render config, the left camera, over the pixels with GT that both
cameras see and the projector lights:

``render``  two renders of the same scene with two render seeds, both developed with every random
            sensor term off: the RMS difference (linear image; wrapped PPN phase over the pixels
            PPN keeps) is √2 times one render's noise after the camera stages;
``sensor``  one render developed with two temporal-noise seeds: √2 times the camera's noise.

So ``ratio = render / sensor`` compares like with like (both are differences of two
realisations), and the study requires it below :data:`MAX_RATIO` for the image and the phase
(raise ``render.ambient_spp`` / ``projector_spp`` of a config that misses it). The same idea as
``synth.bench.noise``, which the study cannot import (studies never import the bench).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

import numpy as np

#: The largest render / sensor noise ratio the study accepts.
MAX_RATIO = 0.5


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x)))) if x.size else float("nan")


def _wrapped(x: np.ndarray) -> np.ndarray:
    return np.angle(np.exp(1j * x))


def render_twice(base_cfg: Any, scenes: int) -> tuple[Any, list[tuple[Any, Any, Any, int]]]:
    """The context of ``base_cfg`` and, for its first ``scenes`` samples, (spec, render with the
    sample's seed, render with seed + 1, seed)."""
    from synth.dataset.writer import sample_seed
    from synth.pipeline import GenerationContext
    from synth.render.passes import render_sample
    from synth.scene.sampler import sample_scene

    ctx = GenerationContext.build(base_cfg)
    out = []
    for i in range(scenes):
        seed = sample_seed(base_cfg.seed, i)
        spec = sample_scene(ctx.cfg.scene, seed, ctx.scene_rig)
        a, b = (render_sample(spec, ctx.rig, ctx.projector_image, ctx.spectra, ctx.cfg.render, s,
                              lenses=ctx.cfg.camera.lenses()) for s in (seed, seed + 1))
        out.append((spec, a, b, seed))
    return ctx, out


def _develop(store: Any, ctx: Any, spec: Any, r: Any, noise_seed: int, noise: bool) -> Any:
    """Develop the left camera of render ``r`` with ``ctx``'s camera, from the passes as the
    render's context ``store`` writes them (their encoding and precision)."""
    from synth.camera.pipeline import develop_camera, resolve_illuminant, sequence_start_phase, temporal_noise_rng
    from synth.io.passes import stored_passes

    setup = ctx.camera_setups()[0]
    if not noise:
        setup = dataclasses.replace(setup, sensor=setup.sensor.model_copy(update={"noise": False}))
    ex = store.cfg.export
    prim = r.projector_primaries[0] if (ex.write_projector_primaries and r.projector_primaries) else None
    p = stored_passes(r.projector[0], prim, **store.pass_storage(0, projector=True))
    a = stored_passes(r.ambient[0], None, **store.pass_storage(0, projector=False))
    illum = resolve_illuminant(ctx.cfg.camera.wb_illuminant, spec.ambient.illuminant, ctx.projector_white)
    return develop_camera(p.total, a.total, setup, ctx.cfg.ppn, illum, temporal_noise_rng(noise_seed, 0), p.primaries,
                          sequence_start_phase(noise_seed, setup.sequence), r.gt[0].depth_m)


def budget(base_cfg: Any, points: Mapping[str, Mapping[str, Any]], scenes: int) -> dict[str, dict[str, Any]]:
    """Noise figures (pooled RMS over ``scenes``) of each point: sweep settings applied to the
    renders of ``base_cfg`` (``{}``: the config as it is)."""
    from synth.dataset.sweep import variant_config
    from synth.pipeline import GenerationContext

    ctx0, renders = render_twice(base_cfg, scenes)
    out: dict[str, dict[str, Any]] = {}
    for name, settings in points.items():
        ctx = ctx0 if not settings else GenerationContext.build(variant_config(base_cfg, dict(settings))[0])
        acc = {"render_image": [], "sensor_image": [], "render_phase": [], "sensor_phase": []}
        for spec, ra, rb, seed in renders:
            gt = ra.gt[0]
            base = gt.lit & gt.nonoccluded & np.isfinite(gt.disparity_px)
            a0, b0 = _develop(ctx0, ctx, spec, ra, seed, False), _develop(ctx0, ctx, spec, rb, seed, False)
            s1, s2 = _develop(ctx0, ctx, spec, ra, 101, True), _develop(ctx0, ctx, spec, ra, 202, True)
            keep = base & a0.ppn.mask & b0.ppn.mask & s1.ppn.mask & s2.ppn.mask
            acc["render_image"].append((a0.linear_rgb - b0.linear_rgb)[base])
            acc["sensor_image"].append((s1.linear_rgb - s2.linear_rgb)[base])
            acc["render_phase"].append(_wrapped(a0.ppn.phase_rad.astype(np.float64) - b0.ppn.phase_rad)[keep])
            acc["sensor_phase"].append(_wrapped(s1.ppn.phase_rad.astype(np.float64) - s2.ppn.phase_rad)[keep])
        rms = {k: _rms(np.concatenate([np.ravel(x) for x in v])) for k, v in acc.items()}
        row = {**{f"{k}_rms": v for k, v in rms.items()},
               "image_ratio": rms["render_image"] / rms["sensor_image"] if rms["sensor_image"] > 0 else float("inf"),
               "phase_ratio": rms["render_phase"] / rms["sensor_phase"] if rms["sensor_phase"] > 0 else float("inf"),
               "pixels": int(sum(np.size(x) for x in acc["render_phase"]))}
        row["ok"] = bool(row["image_ratio"] < MAX_RATIO and row["phase_ratio"] < MAX_RATIO)
        out[name] = row
    return out
