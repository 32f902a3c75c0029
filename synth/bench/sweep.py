"""Benchmark of one sweep variant of one full-resolution (1920x1200) stereo pair.

:func:`bench_sweep` fabricates a sample folder laid out exactly like one ``synth generate``
writes (linear passes, GT, calib.txt, meta.json, scene.yaml, dataset.json), without Mitsuba:

* the scene is :func:`synth.scene.analytic.plane_scene` (a fronto-parallel diffuse plane, reflectance
  0.8, at 1 m) seen by the default rig;
* the projector pass of each camera is the default pattern, mapped through the rig geometry
  (camera pixel -> point on the plane -> projector pixel, bilinear lookup), scaled like the
  sensor's calibration point (a white plane at 1 m ≈ 7e17 photons s^-1 m^-2 sr^-1), times the
  reflectance, with 5 % multiplicative noise standing in for low-spp Monte Carlo noise, split
  by primary (each primary's light in its camera-channel shares) and stored as ``generate``
  stores it (the default encoding and primary split);
* the ambient pass is a smooth gradient at about 10 % of the projector pass (≈ 5e16);
* GT is the closed form of the plane (disparity f·B/Z, depth Z, all-true masks, normals -z).

It then times what a sweep does per variant and sample, through the sweep's own code
(:func:`synth.dataset.sweep.develop_variant_sample`): sensor + ISP + PPN + writing both cameras' images
and meta, and linking the GT. Passes are read once per sample and shared by all variants, so the
read is reported separately. The sensor and ISP are also timed alone, as MPix/s, next to a
plain memory-bandwidth reference measured in the same run (``np.copyto`` of a float32
[1200, 1920, 3] array). The first variant (fixed-pattern maps and CCM fit, cached afterwards) is
reported apart from the steady state.
"""

from __future__ import annotations

import shutil
import statistics
import time
from pathlib import Path
from typing import Any

import numpy as np

WIDTH_PX, HEIGHT_PX = 1920, 1200
PLANE_Z_M = 1.0
REFLECTANCE = 0.8
WHITE_AT_1M_PHOTONS = 7e17  # photons s^-1 m^-2 sr^-1 of a white plane at 1 m (see SensorConfig)
AMBIENT_PHOTONS = 5e16


def _fabricate_dataset(root: Path, seed: int = 0) -> Path:
    """A one-sample dataset at 1920x1200 (see the module doc); returns its folder."""
    import cv2

    from synth.config import config_to_dict, save_config
    from synth.dataset.writer import FORMAT_VERSION, SAMPLE_FILES, ndisp_for, rebuild_manifest
    from synth.io.text import write_json
    from synth.io import write_calib, write_exr, write_mask_png, write_pfm
    from synth.rig.pattern import make_pattern
    from synth.rig.geometry import build_rig
    from synth.scene.analytic import plane_scene
    from synth.scene.spec import save_scene

    from synth.config import config_from_dict
    from synth.pipeline import GenerationContext
    from synth.io.passes import write_pass

    cfg = config_from_dict({"rig": {"resolution_scale": 1.0}})  # the built-in defaults at full resolution
    ctx = GenerationContext.build(cfg)
    shares = ctx.primary_channel_shares  # [k, c]
    pattern = make_pattern(cfg.pattern)
    rig = build_rig(cfg.rig, cfg.pattern.width_px, cfg.pattern.height_px)
    assert (rig.left.width_px, rig.left.height_px) == (WIDTH_PX, HEIGHT_PX)
    rng = np.random.default_rng(seed)
    folder = root / "samples" / "000000"
    folder.mkdir(parents=True)
    u, v = np.meshgrid(np.arange(WIDTH_PX, dtype=np.float64), np.arange(HEIGHT_PX, dtype=np.float64))
    depth = np.full((HEIGHT_PX, WIDTH_PX), PLANE_Z_M, np.float32)
    for i, cam in enumerate(rig.cameras):
        x = (u - cam.cx_px) / cam.fx_px * PLANE_Z_M + cam.centre_m[0]
        y = (v - cam.cy_px) / cam.fy_px * PLANE_Z_M + cam.centre_m[1]
        pts = np.stack([x, y, np.full_like(x, PLANE_Z_M)], -1)
        uv = rig.projector.project(pts).astype(np.float32)
        drive = cv2.remap(pattern.rgb, uv[..., 0], uv[..., 1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
        d2 = np.sum((pts - np.asarray(rig.projector.centre_m)) ** 2, -1)  # inverse-square falloff
        light = drive * (WHITE_AT_1M_PHOTONS * REFLECTANCE * PLANE_Z_M**2 / d2)[..., None]  # per primary
        light *= 1.0 + 0.05 * rng.standard_normal(light.shape)
        # each primary's light split into the camera channels in its shares (a neutral plane)
        prim = (np.clip(light, 0, None).transpose(2, 0, 1)[..., None] * shares[:, None, None, :]).astype(np.float32)
        amb = AMBIENT_PHOTONS * (0.8 + 0.4 * (u / WIDTH_PX))[..., None] * np.array([0.9, 1.0, 0.8])
        write_pass(folder / f"proj{i}.exr", prim.astype(np.float64).sum(axis=0).astype(np.float32), prim,
                   **ctx.pass_storage(i, projector=True))
        write_pass(folder / f"amb{i}.exr", amb.astype(np.float32), None, **ctx.pass_storage(i, projector=False))
        disp = rig.depth_to_disparity(depth).astype(np.float32)
        write_pfm(folder / f"disp{i}.pfm", disp)
        write_exr(folder / f"depth{i}.exr", {"Z": depth})
        write_mask_png(folder / f"mask{i}nocc.png", np.ones_like(depth, bool))
        write_mask_png(folder / f"mask{i}lit.png", np.ones_like(depth, bool))
        normal = np.zeros((HEIGHT_PX, WIDTH_PX, 3), np.float32)
        normal[..., 2] = -1.0
        write_exr(folder / f"normal{i}.exr", {"normal": normal})
    d = float(disp[0, 0])
    write_calib(folder / "calib.txt", rig.left.K, rig.right.K, baseline_mm=rig.baseline_m * 1000.0,
                width=WIDTH_PX, height=HEIGHT_PX, ndisp=ndisp_for(cfg, rig), vmin=np.floor(d), vmax=np.ceil(d))
    save_scene(plane_scene(PLANE_Z_M, rig.baseline_m, reflectance=REFLECTANCE), folder / "scene.yaml")
    check = {"max_reprojection_error_px": 0.0, "passed": True, "note": "fabricated plane, closed-form GT"}
    write_json(folder / "meta.json", {
        "format_version": FORMAT_VERSION, "index": 0, "seed": 12345, "scene_seed": 0,
        "versions": {"note": "fabricated by synth.bench.sweep, not rendered"},
        "ground_truth": {"check": check, "disparity_range_px": [np.floor(d), np.ceil(d)]},
        "config": config_to_dict(cfg), "timing_s": {"total_s": None},
    })
    write_json(root / "dataset.json", {"format_version": FORMAT_VERSION, "config": config_to_dict(cfg),
                                       "sample_files": SAMPLE_FILES})
    save_config(cfg, root / "config.yaml")
    rebuild_manifest(root, cfg)
    return root


def _median_time(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def bench_sweep(tmp_dir: Path, repeats: int = 3) -> dict[str, Any]:
    """Seconds per sweep variant of one full-res pair, and sensor/ISP MPix/s vs a copy.

    Parameters
    ----------
    tmp_dir
        Scratch folder (a fabricated source dataset and the variants are written there).
    repeats
        Steady-state repetitions (the median is reported).

    Returns
    -------
    dict
        Figures with their units in the keys (``variant_pair_s``, ``sensor_mpix_per_s``, ...).
    """
    from synth.camera.pipeline import resolve_illuminant
    from synth.camera.isp import process_raw
    from synth.camera.sensor import simulate_raw
    from synth.pipeline import context_for
    from synth.dataset.sweep import (
        develop_variant_sample,
        make_plan,
        open_source,
        parse_axis,
        plan_variants,
        read_sample_inputs,
    )

    tmp_dir = Path(tmp_dir)
    src_root = tmp_dir / "bench_sweep_src"
    if src_root.exists():
        shutil.rmtree(src_root)
    t0 = time.perf_counter()
    _fabricate_dataset(src_root)
    fabricate_s = time.perf_counter() - t0
    source = open_source(src_root)
    variant = plan_variants(source.config, make_plan([parse_axis("sensor.crosstalk=0.05")]))[0]

    t0 = time.perf_counter()
    inputs = read_sample_inputs(source.samples[0])
    read_s = time.perf_counter() - t0

    out = tmp_dir / "bench_sweep_out"
    if out.exists():
        shutil.rmtree(out)
    runs: list[dict[str, float]] = []
    for r in range(repeats + 1):  # run 0: first variant (FPN maps, CCM fit)
        d = out / f"run{r}" / "samples"
        d.mkdir(parents=True)
        runs.append(develop_variant_sample(inputs, variant, d))
    steady = runs[1:]

    cfg = variant.config
    ctx = context_for(cfg)
    setup = ctx.camera_setups()[0]
    sensor, isp = setup.sensor, setup.isp
    illum = resolve_illuminant(cfg.camera.wb_illuminant, inputs.illuminant_ambient, ctx.projector_white)
    rng = np.random.default_rng(0)
    raw_holder: dict[str, np.ndarray] = {}

    def run_sensor() -> None:
        raw_holder["raw"] = simulate_raw(inputs.projector[0], inputs.ambient[0], sensor, rng, setup.etendue_m2_sr)[0]

    sensor_s = _median_time(run_sensor, repeats)
    isp_s = _median_time(lambda: process_raw(raw_holder["raw"], sensor, isp, illum), repeats)
    a = np.ascontiguousarray(inputs.projector[0])
    b = np.empty_like(a)
    copy_s = _median_time(lambda: np.copyto(b, a), max(5, repeats))

    mpix = WIDTH_PX * HEIGHT_PX / 1e6
    variant_s = statistics.median(r["total_s"] for r in steady)
    shutil.rmtree(out, ignore_errors=True)
    shutil.rmtree(src_root, ignore_errors=True)
    return {
        "resolution_px": f"{WIDTH_PX}x{HEIGHT_PX}",
        "variant_pair_s": variant_s,
        "variant_pair_target_s": 1.5,  # issue 22: <= 1.5 s at full resolution
        "variant_pair_camera_pipeline_s": statistics.median(r["camera_pipeline_s"] for r in steady),
        "variant_pair_write_s": statistics.median(r["write_s"] for r in steady),
        "first_variant_pair_s": runs[0]["total_s"],
        "read_passes_per_sample_s": read_s,
        "fabricate_sample_s": fabricate_s,
        "sensor_per_camera_s": sensor_s,
        "isp_per_camera_s": isp_s,
        "sensor_mpix_per_s": mpix / sensor_s,
        "isp_mpix_per_s": mpix / isp_s,
        "copy_float32_rgb_mpix_per_s": mpix / copy_s,
        "copy_float32_rgb_gb_per_s": a.nbytes / copy_s / 1e9,
        "repeats": repeats,
    }


if __name__ == "__main__":
    import sys
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        from synth.io.text import json_text

        sys.stdout.write(json_text(bench_sweep(Path(tmp))))
        print()
