"""The simulated Gray-code GT measurement (synth.studies.graycode): code round trips, decoding on an
analytic plane (noise-free and through the noisy sensor), the exactness of the linear-combination
shortcut, and the failure classification of a dark region.

Renders are real Mitsuba renders at 96x60 (``resolution_scale=0.05``), once per module.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
import pytest

from synth.config import load_config
from synth.pipeline import GenerationContext
from synth.studies.graycode import (
    FAILURE_CLASSES,
    GraycodeConfig,
    auto_period_px,
    binary_to_gray,
    camera_configs,
    combine_frames,
    decode_columns,
    frame_drive,
    gray_to_binary,
    graycode_sequence,
    measure,
    render_graycode,
    render_projector_basis,
    simulate_graycode,
    sweep,
    write_curve,
    write_result,
)
from synth.scene.analytic import plane_scene, translation_matrix
from synth.scene.spec import load_scene

REPO_ROOT = Path(__file__).resolve().parents[1]
SCALE = 0.05  # 96x60


@pytest.fixture(scope="module")
def ctx():
    # auto exposure: one exposure for the sequence, metered on the white frame (binned pixels at
    # this scale collect 400x a native pixel's light)
    return GenerationContext.build(load_config(None, [f"rig.resolution_scale={SCALE}", "camera.sensor.auto_exposure=true",
                                                      "camera.sensor.exposure_s=0.05"]))


@pytest.fixture(scope="module")
def plane(ctx):
    spec = load_scene(REPO_ROOT / "scenes" / "plane_1m.yaml")
    t0 = time.perf_counter()
    renders = render_graycode(ctx, spec, GraycodeConfig(), seed=0)
    print(f"plane_1m Gray-code renders: {renders.cost['renders']} in {time.perf_counter() - t0:.2f} s")
    return spec, renders


def _metered_exposure(ctx, renders) -> float:
    """The exposure the left camera's auto exposure fixes for the sequence (on the white frame)."""
    from synth.studies.graycode import sequence_exposure

    return sequence_exposure(camera_configs(ctx), renders.frame_passes()["white"], renders.ambient,
                             tuple(g.depth_m for g in renders.gt))[0].sensor.exposure_s


def _measure(ctx, renders, **gc_kw):
    setups = camera_configs(ctx, gc_kw.pop("sensor", None))
    return measure(renders, setups, ctx.projector_white, GraycodeConfig(**gc_kw), ctx.rig, seed=0)


# ---------------------------------------------------------------------------------------------
# pure functions
# ---------------------------------------------------------------------------------------------


def test_gray_code_round_trip_and_one_bit_steps():
    k = np.arange(2048)
    g = binary_to_gray(k)
    assert np.array_equal(gray_to_binary(g, 11), k)
    assert np.all(np.bitwise_count(g[1:] ^ g[:-1]) == 1)  # neighbours differ in one bit


def test_full_resolution_code_has_the_papers_bit_count():
    """P = 4 on a 1280-wide projector: 10 Gray bits of the 2-px half period (+ phase) resolve
    every column, i.e. the 11-bit code of ceil(log2(1280)) with its last bit taken by the phase."""
    seq = graycode_sequence(1280, 8, 4)
    assert seq.n_bits == 10 and len(seq.frames) == 2 * 10 + 4 + 2


def test_decode_of_analytic_frames_is_exact():
    """Frames sampled analytically at arbitrary (sub-pixel) columns, with an offset and a gain
    (I -> ρ·I + a): the decoder returns the columns to float precision, including at the Gray
    transitions (complementary unwrapping)."""
    seq = graycode_sequence(1280, 4, 32, steps=5)
    x = np.linspace(-0.49, 1279.49, 20011)  # projector columns, pixel centres at integers
    drives = {}
    half = seq.period_px // 2
    k2 = np.floor((x + 0.5) / half).astype(np.int64)
    g = binary_to_gray(k2)
    phi = 2 * np.pi * (x + 0.5) / seq.period_px
    for f, weights in seq.frames.items():
        val = np.zeros_like(x)
        for name, w in weights.items():
            if name == "white":
                val += w
            elif name == "cos":
                val += w * (0.5 + 0.5 * np.cos(phi))
            elif name == "sin":
                val += w * (0.5 + 0.5 * np.sin(phi))
            else:
                b = int(name.split("_")[1])
                val += w * ((g >> (seq.n_bits - 1 - b)) & 1)
        drives[f] = (0.37 * val + 0.05)[None, :]
    dec = decode_columns(drives, seq, min_modulation=1e-3)
    assert dec.valid.all()
    np.testing.assert_allclose(dec.column_px[0], x, atol=1e-9)
    np.testing.assert_allclose(dec.modulation, 0.37 / 2, rtol=1e-6)  # stored as float32


def test_frames_are_the_patterns_they_stand_for():
    seq = graycode_sequence(256, 2, 16, steps=4)
    x = np.arange(256)
    phi = 2 * np.pi * (x + 0.5) / 16
    for n in range(4):
        np.testing.assert_allclose(frame_drive(seq, f"phase_{n:02d}")[0], 0.5 + 0.5 * np.cos(phi - 2 * np.pi * n / 4), atol=1e-6)
    inv = frame_drive(seq, "gray_03_inv")
    assert np.array_equal(inv, 1.0 - seq.basis["gray_03"])


def test_bad_config_is_refused():
    from pydantic import ValidationError

    from synth.errors import ConfigError

    with pytest.raises(ValidationError, match="power of two"):
        GraycodeConfig(phase_period_px=24)
    with pytest.raises(ValidationError, match="unknown Gray-code triangulation"):
        GraycodeConfig(triangulation="stero")
    with pytest.raises(ConfigError, match="unknown sensor key"):
        camera_configs(GenerationContext.build(load_config(None)), {"exposure": 0.01})


# ---------------------------------------------------------------------------------------------
# analytic plane
# ---------------------------------------------------------------------------------------------


def _interior(gt, radius: int = 1) -> np.ndarray:
    """Evaluated pixels at least ``radius`` px from the lit/non-occluded boundaries."""
    import cv2

    m = (np.isfinite(gt.disparity_px) & gt.nonoccluded & gt.lit).astype(np.uint8)
    return cv2.erode(m, np.ones((2 * radius + 1, 2 * radius + 1), np.uint8), borderType=cv2.BORDER_CONSTANT, borderValue=0) > 0


@pytest.mark.parametrize("triangulation", ["stereo", "projector"])
def test_plane_noise_free_decode_recovers_exact_disparity(ctx, plane, triangulation):
    """plane_1m, ideal capture (mean electrons: no noise, mosaic, ISP or quantisation): the
    measured disparity equals f·B/Z to <= 0.05 px RMS on every interior pixel (measured: 0.006 px,
    the projector's pixel quantisation seen through 4x4 samples per camera pixel)."""
    _, renders = plane
    res = _measure(ctx, renders, capture="ideal", triangulation=triangulation)
    gt = renders.gt[0]
    inner = _interior(gt)
    err = res.disparity_px.astype(np.float64) - gt.disparity_px
    assert np.isfinite(err[inner]).mean() >= 0.99
    rms = float(np.sqrt(np.nanmean(err[inner] ** 2)))
    print(f"{triangulation}: noise-free RMS {rms:.4f} px over {int(inner.sum())} px; metrics {res.metrics}")
    assert rms <= 0.05
    assert res.metrics["bad_0p5"] <= 0.02


def test_plane_through_noisy_sensor(ctx, plane):
    """The same renders through the sensor (EMVA noise, Bayer, demosaic, WB/CCM) and the stereo
    decoder: the label noise stays small (measured: EPE 0.026 px, bad-1 0.6 %, failures at the
    occlusion strip and the image border)."""
    _, renders = plane
    res = _measure(ctx, renders)
    m = res.metrics
    print(f"noisy sensor: {m}")
    assert m["coverage"] > 0.95
    assert m["epe_px"] < 0.1
    assert m["bad_1"] < 0.03
    assert m["failure_fraction"]["dark"] == 0.0 and m["failure_fraction"]["specular"] == 0.0
    # a stronger ambient light adds shot noise and so label noise (measured x50: EPE 0.041 px) ...
    hi = _measure(ctx, renders, sensor={"ambient_level": 50.0}).metrics
    print(f"ambient x50: {hi}")
    assert m["epe_px"] < hi["epe_px"] < 0.2 and hi["coverage"] > 0.95
    # ... and a far stronger one saturates the sensor at the exposure metered without it
    # (auto exposure would adapt): every evaluated pixel fails as 'specular'
    sat = _measure(ctx, renders, sensor={"ambient_level": 200.0, "auto_exposure": False,
                                         "exposure_s": _metered_exposure(ctx, renders)}).metrics
    print(f"ambient x200: {sat}")
    assert sat["failure_fraction"]["specular"] > 0.99


def test_linear_combination_equals_direct_render(ctx):
    """A phase step and a Gray-code inverse rendered directly equal their synthesis from the basis
    renders (white, cos, sin, bit), with a Monte Carlo sampler: the renders share their samples,
    so the shortcut is exact up to float rounding."""
    spec = plane_scene(0.9)
    # three steps: phase_01 = 0.317·white − 0.5·cos + 0.866·sin (with four steps every step is a
    # trivial combination such as 1 − sin)
    seq = graycode_sequence(ctx.rig.projector.width_px, ctx.rig.projector.height_px, 128, 3)
    drives = {k: seq.basis[k] for k in ("white", "cos", "sin", "gray_02")}
    drives["phase_01"] = frame_drive(seq, "phase_01")
    drives["gray_02_inv"] = frame_drive(seq, "gray_02_inv")
    r = render_projector_basis(spec, ctx.rig, ctx.spectra, drives, spp=4, sampler="ldsampler", seed=5)
    for i in range(2):
        combos = combine_frames({k: v[i] for k, v in r.passes.items() if k in seq.basis}, seq, ("phase_01", "gray_02_inv"))
        for f in ("phase_01", "gray_02_inv"):
            direct = r.passes[f][i].astype(np.float64)
            scale = direct.max()
            assert scale > 0
            err = np.abs(combos[f] - direct).max() / scale
            print(f"cam{i} {f}: max |synthesised - direct| / max = {err:.2e}")
            assert err < 1e-5


def _two_albedo_wall(dark_albedo: float):
    """Two coplanar rectangles at z = 1 m: albedo 0.8 left of x = 0.0825 m, ``dark_albedo`` right."""
    base = plane_scene(1.0)
    wall = base.shapes[0]
    halves = []
    for name, x, albedo in (("bright", 0.0825 - 0.75, 0.8), ("dark", 0.0825 + 0.75, dark_albedo)):
        from synth.scene.spec import SpectrumSpec

        mat = wall.material.model_copy(update={"reflectance": SpectrumSpec.flat(albedo), "label": f"flat:{albedo:g}"})
        halves.append(wall.model_copy(update={"name": name, "params": {"width_m": 1.5, "height_m": 2.0},
                                              "to_world": translation_matrix(x, 0.0, 1.0), "material": mat}))
    return base.model_copy(update={"shapes": halves})


def test_failure_classification_flags_a_dark_region(ctx, tmp_path):
    """Albedo 0.02 at half the default exposure: the dark half of the wall is classified
    'dark' (modulation below graycode.dark_modulation), the bright half is measured; the report
    files are written."""
    spec = _two_albedo_wall(0.02)
    gc = GraycodeConfig()
    # half the default 10 ms of a native pixel: a binned pixel at this scale collects 1/SCALE² of
    # a native pixel's light, so the same electrons need SCALE² the time (auto exposure off)
    result, renders = simulate_graycode(ctx, spec, gc, seed=0,
                                        sensor_overrides={"auto_exposure": False, "exposure_s": 0.005 * SCALE**2})
    fm = result.failure_map
    gt = renders.gt[0]
    x_world = gt.position_m[..., 0]
    inner = _interior(gt, radius=gc.edge_radius_px + 1)  # away from the lit / non-occluded edges
    dark_side = inner & (x_world > 0.0825 + 0.03)
    bright_side = inner & (x_world < 0.0825 - 0.03)
    assert dark_side.sum() > 200 and bright_side.sum() > 200
    frac_dark = float((fm[dark_side] == FAILURE_CLASSES["dark"]).mean())
    frac_ok = float((fm[bright_side] == FAILURE_CLASSES["ok"]).mean())
    print(f"dark side: {frac_dark:.3f} classified dark; bright side: {frac_ok:.3f} ok; {result.metrics['failure_fraction']}")
    assert frac_dark > 0.9
    assert frac_ok > 0.95
    assert not np.any(fm[bright_side] == FAILURE_CLASSES["dark"])
    files = write_result(tmp_path, result, renders, gc)
    assert all(p.is_file() and p.stat().st_size > 0 for p in files)


def test_sweep_reuses_renders_and_writes_the_curve(ctx, plane, tmp_path):
    spec, renders = plane
    rows = sweep(ctx, spec, "ambient_level", [0.0, 1.0, 100.0], GraycodeConfig(), seed=0, renders=renders)
    assert [r["renders"] for r in rows] == [0, 0, 0]
    assert rows[2]["epe_px"] > rows[0]["epe_px"]
    paths = write_curve(tmp_path, "ambient_level", rows)
    assert [p.name for p in paths] == ["curve_ambient_level.csv", "curve_ambient_level.json", "curve_ambient_level.png"]
    assert all(p.stat().st_size > 0 for p in paths)


def test_auto_period_spans_six_camera_pixels(ctx):
    p = auto_period_px(ctx.rig)
    footprint = ctx.rig.projector.fx_px / ctx.rig.left.fx_px
    assert p / footprint >= 6 and p / 2 / footprint < 6 and math.log2(p).is_integer()


def test_cli_graycode(tmp_path, capsys):
    from synth.cli import main

    out = tmp_path / "gc"
    rc = main(["graycode", str(REPO_ROOT / "scenes" / "plane_1m.yaml"), "--out", str(out), "--set", f"rig.resolution_scale={SCALE}",
               "--sweep", "exposure_s=0.005,0.01"])
    assert rc == 0
    assert (out / "report.json").is_file() and (out / "failure_map.png").is_file() and (out / "curve_exposure_s.png").is_file()
    assert main(["graycode", str(REPO_ROOT / "scenes" / "plane_1m.yaml"), "--out", str(tmp_path / "x"), "--gc", "phase_steps=2"]) == 2
    print(capsys.readouterr().out)


# ---------------------------------------------------------------------------------------------
# The operator's exposure: metering and bracketing (issue 20.5)
# ---------------------------------------------------------------------------------------------


def _capture(values: dict[str, float], peak: np.ndarray, shape=(4, 5)):
    from synth.studies.graycode import Capture

    return Capture({k: (np.full(shape, v, np.float32), np.full(shape, 2 * v, np.float32)) for k, v in values.items()},
                   (peak.astype(np.float32), peak.astype(np.float32)), 1.0)


def test_merge_brackets_takes_the_longest_unsaturated_exposure_per_pixel():
    """Three exposures t, 4t, 16t of a scene whose white peak at t is p (per pixel): the white peak
    at 4^k t is min(4^k p, 1); each pixel takes the longest k with 4^k p < level (else k = 0), and
    keeps that exposure's own values (the decoder is per pixel). Closed form: k = clip(ceil(log4(level /
    p)) - 1, 0, 2)."""
    from synth.studies.graycode import merge_brackets

    p = np.array([[0.001, 0.01, 0.05, 0.2, 0.97],
                  [0.3, 0.24, 0.249, 0.0612, 0.062],
                  [1.0, 0.99, 0.5, 0.9, 0.0],
                  [0.004, 0.015, 0.06, 0.25, 0.5]])
    level = 0.98
    caps = [_capture({"white": 4.0 ** k, "phase_00": 10 + k}, np.minimum(4.0 ** k * p, 1.0)) for k in range(3)]
    merged, (choice, choice_r) = merge_brackets(caps, level)
    with np.errstate(divide="ignore"):
        expected = np.clip(np.ceil(np.log(level / np.maximum(p, 1e-30)) / np.log(4.0)) - 1, 0, 2).astype(int)
    np.testing.assert_array_equal(choice, expected)
    np.testing.assert_array_equal(choice_r, expected)
    np.testing.assert_array_equal(merged.intensity["phase_00"][0], 10 + expected)  # that exposure's own values
    np.testing.assert_array_equal(merged.intensity["white"][1], 2 * 4.0 ** expected)
    np.testing.assert_allclose(merged.white_peak[0], np.minimum(4.0 ** expected * p, 1.0), rtol=1e-6)
    assert merged.white_peak[0][2, 0] == 1.0  # saturated even at the shortest: stays saturated (specular)
    single, (z, _) = merge_brackets(caps[:1], level)
    assert single is caps[0] and not z.any()


def test_operator_meters_the_white_frame_over_the_lit_pixels(ctx, plane):
    """The reference exposure puts the white frame's median lit pixel at metering_target of full
    scale (a flat lit plane: no highlight limit binds), whatever the dataset camera's own rule."""
    from synth.camera.sensor import bayer_mosaic, passes_to_electrons
    from synth.camera.optics import optical_image, optics_plan
    from synth.studies.graycode import sequence_exposure

    _, renders = plane
    setups = camera_configs(ctx, {"auto_exposure_metering": "percentile", "auto_exposure_target": 0.9})
    white = renders.frame_passes()["white"]
    gc = GraycodeConfig(metering_target=0.3)
    out = sequence_exposure(setups, white, renders.ambient, tuple(g.depth_m for g in renders.gt),
                            tuple(g.lit for g in renders.gt), gc)
    s = setups[0]
    rate = passes_to_electrons(white[0], renders.ambient[0], s.sensor.model_copy(update={"exposure_s": 1.0}), s.etendue_m2_sr)
    plan = optics_plan(s.camera, s.optics, s.qe_name)
    image = optical_image(rate, plan, renders.gt[0].depth_m) if plan.forms_image else rate
    med = float(np.median(bayer_mosaic(image, s.sensor.bayer_pattern)[renders.gt[0].lit]))
    assert out[0].sensor.exposure_s == pytest.approx(0.3 * s.sensor.saturation_e / med, rel=1e-4)
    assert not out[0].sensor.auto_exposure


def test_bracketed_capture_recovers_a_dark_albedo(ctx):
    """Albedo 0.02 beside a bright wall: one exposure metered for the scene leaves the dark half
    below the modulation threshold; the +2 stop bracket measures it."""
    spec = _two_albedo_wall(0.02)
    one, renders = simulate_graycode(ctx, spec, GraycodeConfig(bracket_stops=(0.0,), metering_target=0.1), seed=0)
    gt = renders.gt[0]
    inner = _interior(gt, radius=GraycodeConfig().edge_radius_px + 1)
    dark_side = inner & (gt.position_m[..., 0] > 0.0825 + 0.03)
    three = measure(renders, camera_configs(ctx), ctx.projector_white,
                    GraycodeConfig(bracket_stops=(0.0, 2.0, 4.0), metering_target=0.1), ctx.rig, seed=0)
    ok = FAILURE_CLASSES["ok"]
    f1, f3 = float((one.failure_map[dark_side] == ok).mean()), float((three.failure_map[dark_side] == ok).mean())
    print(f"dark side ok: one exposure {f1:.3f}, bracketed {f3:.3f}; {three.metrics['exposure']}")
    assert f3 > 0.95 and f3 > f1 + 0.3
    assert three.metrics["exposure"]["chosen_fraction_left_lit"][2] > 0.2
