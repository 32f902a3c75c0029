"""Auto exposure as a machine-vision camera does it (issue 20.3): the lit-median metering rule with a
highlight limit, the anti-flicker synchronisation that is never shorter than one colour cycle (the
projector's LEDs dimmed instead), the LED current as a linear scale of the emitted light, and the
flags. Closed forms on synthetic signals; the reference values are computed here, not by the code
under test."""

from __future__ import annotations

import numpy as np
import pytest

from synth.camera.config import SensorConfig
from synth.camera.sensor import (
    METERING_RULES,
    led_scale_for_quantum,
    metered_exposure,
    raw_usability,
    simulate_raw,
)

ETENDUE = 1.5e-12
FS_E = SensorConfig().full_scale_e


def _image(values: np.ndarray, shape=(100, 120)) -> np.ndarray:
    """An [H, W, 3] rate whose three channels all equal ``values`` (so every Bayer pixel sees it)."""
    v = np.asarray(values, np.float64).reshape(shape)
    return np.repeat(v[..., None], 3, axis=2).astype(np.float32)


def quiet(**kw) -> SensorConfig:
    return SensorConfig(**{"noise": False, "dark_current_e_per_s": 0.0, "exposure_s": 10.0, **kw})


def test_full_scale_e_is_the_well_or_the_adc_range():
    assert FS_E == pytest.approx(32_400.0)
    assert SensorConfig(gain_dn_per_e=0.5).full_scale_e == pytest.approx((4095 - 16) / 0.5)


def test_lit_median_on_a_flat_histogram_puts_the_median_at_the_target():
    """All pixels equal r: median = quantile = r, so t = target·FS/r (the highlight limit FS/r is longer)."""
    cfg = quiet(auto_exposure_target=0.45)
    r = 2.0e6
    c, info = metered_exposure(_image(np.full(12000, r)), cfg)
    assert c.exposure_s == pytest.approx(0.45 * 32_400.0 / r, rel=1e-6)
    assert info["auto_exposure"]["rule"] == "lit_median"


def test_lit_median_highlight_limit_on_a_log_uniform_histogram():
    """Log-uniform rates over three decades: median = 10^1.5 r0, the 99 % quantile 10^2.97 r0; the
    highlight limit binds (FS / q99 < 0.45 FS / median) and saturates exactly 1 % of the pixels."""
    n = 12000
    r0 = 1.0e4
    vals = r0 * np.power(10.0, np.linspace(0.0, 3.0, n))
    rng = np.random.default_rng(0)
    rng.shuffle(vals)
    cfg = quiet(auto_exposure_target=0.45, auto_exposure_max_saturated=0.01)
    c, _ = metered_exposure(_image(vals), cfg)
    q99 = r0 * 10.0 ** (3.0 * 0.99)
    assert c.exposure_s == pytest.approx(FS_E / q99, rel=1e-3)
    saturated = np.mean(vals * c.exposure_s >= FS_E * (1 - 1e-6))
    assert saturated == pytest.approx(0.01, abs=2.0 / n)
    median_level = np.median(vals) * c.exposure_s / FS_E
    assert median_level == pytest.approx(10.0 ** 1.5 / 10.0 ** 2.97, rel=1e-3)


def test_lit_median_meters_only_the_region_and_each_pixel_in_its_own_channel():
    """Pixels outside the mask (a blinding bright corner) do not change the metering; the median is
    taken over the raw mosaic: R pixels at 4r, G at r, B at 2r (RGGB): half the pixels are G, so
    the median lies between r (G) and 2r (B); with 1/4 R, 1/2 G, 1/4 B it is the G/B boundary."""
    h, w = 100, 120
    rgb = np.empty((h, w, 3), np.float32)
    r = 1.0e6
    rgb[..., 0], rgb[..., 1], rgb[..., 2] = 4 * r, r, 2 * r
    mask = np.ones((h, w), bool)
    bright = rgb.copy()
    bright[:20, :20] = 1e12
    mask[:20, :20] = False
    cfg = quiet(auto_exposure_target=0.4, auto_exposure_max_saturated=0.0)
    a, _ = metered_exposure(rgb, cfg, meter_mask=mask)
    b, _ = metered_exposure(bright, cfg, meter_mask=mask)
    assert a.exposure_s == b.exposure_s
    # median of {r (1/2), 2r (1/4), 4r (1/4)} over an even count: (r + 2r)/2; the 100 % quantile 4r
    t_mid, t_hi = 0.4 * FS_E / (1.5 * r), FS_E / (4 * r)
    assert a.exposure_s == pytest.approx(min(t_mid, t_hi), rel=1e-6)
    c, _ = metered_exposure(bright, cfg)  # the whole frame: the bright corner sets the limit
    assert c.exposure_s == pytest.approx(FS_E / 1e12, rel=1e-6)


def test_percentile_rule_is_registered_and_the_cap_holds():
    assert set(METERING_RULES) >= {"lit_median", "percentile"}
    cfg = quiet(exposure_s=0.01, auto_gain_max=1.0)
    c, info = metered_exposure(_image(np.full(12000, 1.0)), cfg)  # far too dark: the cap (no auto gain)
    assert c.exposure_s == 0.01 and c.gain_dn_per_e == cfg.gain_dn_per_e


def test_auto_gain_raises_the_gain_by_the_missing_exposure_up_to_its_limit():
    r = 1.0e5
    t_need = 0.45 * FS_E / r  # 0.146 s
    cfg = quiet(exposure_s=0.05, auto_gain_max=4.0)
    c, info = metered_exposure(_image(np.full(12000, r)), cfg)
    assert c.exposure_s == 0.05
    assert info["auto_exposure"]["gain_factor"] == pytest.approx(t_need / 0.05, rel=1e-6)
    assert c.gain_dn_per_e == pytest.approx(cfg.gain_dn_per_e * t_need / 0.05, rel=1e-6)
    # the level in DN is the metered one: median electrons x raised gain = target x ADC range
    assert r * c.exposure_s * c.gain_dn_per_e == pytest.approx(0.45 * (4095 - 16), rel=1e-6)
    c2, _ = metered_exposure(_image(np.full(12000, r / 100)), cfg)
    assert c2.gain_dn_per_e == pytest.approx(4.0 * cfg.gain_dn_per_e)


@pytest.mark.parametrize("brightness", [0.01, 0.3, 0.9, 1.0, 3.0, 30.0, 3000.0])
def test_synchronised_exposure_is_never_shorter_than_one_quantum(brightness):
    q = 1.0 / 240.0
    rng = np.random.default_rng(3)
    vals = brightness * 32_400.0 / q * rng.uniform(0.1, 1.0, 12000)
    cfg = quiet(exposure_s=0.05)
    c, info = metered_exposure(_image(vals), cfg, quantum_s=q)
    n = info["auto_exposure"]["sync_quanta"]
    assert n >= 1 and c.exposure_s == pytest.approx(n * q) and c.exposure_s >= q * (1 - 1e-12)
    t_m = info["auto_exposure"]["metered_exposure_s"]
    assert c.exposure_s <= max(t_m, q) * (1 + 1e-9)  # rounded down, except up to one quantum
    assert info["auto_exposure"]["overexposure_factor"] == pytest.approx(max(1.0, q / t_m), rel=1e-9)


def test_led_scale_closed_form_with_ambient():
    """Constant projector rate p and ambient a: the median (and every quantile) of s·p + a; one
    quantum q meters exactly when target·FS / (s p + a) = q, s = (target·FS/q − a) / p."""
    q = 1.0 / 240.0
    p, a = 2.0e7, 1.0e6
    cfg = quiet(auto_exposure_target=0.45)
    s = led_scale_for_quantum(_image(np.full(12000, p)), _image(np.full(12000, a)), cfg, q)
    assert s == pytest.approx((0.45 * FS_E / q - a) / p, rel=1e-5)
    # bright enough already: no dimming; ambient alone too bright: the floor
    assert led_scale_for_quantum(_image(np.full(12000, 1e5)), _image(np.full(12000, 1e3)), cfg, q) == 1.0
    floor = led_scale_for_quantum(_image(np.full(12000, p)), _image(np.full(12000, 1e8)), cfg.model_copy(
        update={"auto_exposure_led_min": 0.05}), q)
    assert floor == 0.05


def test_led_current_scales_the_emitted_light_linearly():
    """A fixed exposure with LED current s gives the raw of s·P + A (no noise): the independent
    reference is the EMVA chain written out here."""
    rng = np.random.default_rng(1)
    proj = (rng.random((40, 48, 3)) * 4e17).astype(np.float32)
    amb = (rng.random((40, 48, 3)) * 1e16).astype(np.float32)
    cfg = quiet(auto_exposure=False, exposure_s=0.004)
    for s in (1.0, 0.5, 0.137):
        raw, info = simulate_raw(proj, amb, cfg, None, ETENDUE, led_scale=s)
        e = (s * proj.astype(np.float64) + amb) * ETENDUE * 0.004
        mosaic = np.empty(e.shape[:2])
        mosaic[0::2, 0::2], mosaic[0::2, 1::2] = e[0::2, 0::2, 0], e[0::2, 1::2, 1]
        mosaic[1::2, 0::2], mosaic[1::2, 1::2] = e[1::2, 0::2, 1], e[1::2, 1::2, 2]
        ref = np.clip(np.rint(np.minimum(mosaic, cfg.saturation_e) * cfg.gain_dn_per_e + 16.0), 0, 4095)
        assert np.abs(raw.astype(np.float64) - ref).max() <= 1.0
        assert info["projector_led_scale"] == s


def test_synchronised_simulate_raw_dims_the_leds_and_meters_one_cycle():
    """Too bright for one cycle: simulate_raw (led_scale None) dims the projector so that one
    quantum meters the target; the raw median lands at the target. The same behind a lens (a
    vignetting that halves the light at the right edge; the light is metered and integrated on the
    lens's image, each pass through it once), with an ambient that leaves the projector most of
    the target."""
    q = 1.0 / 240.0
    rng = np.random.default_rng(2)
    proj = (rng.uniform(0.9, 1.1, (60, 64, 3)) * 1e19).astype(np.float32)
    cfg = quiet(exposure_s=0.05)
    raw, info = simulate_raw(proj, None, cfg, None, ETENDUE, exposure_quantum_s=q)
    assert info["exposure_s_used"] == pytest.approx(q)
    assert 0 < info["projector_led_scale"] < 1
    assert info["usability"]["median_level"] == pytest.approx(0.45, abs=0.002)
    assert info["usability"]["saturated_fraction"] == 0.0

    fall = np.linspace(1.0, 0.5, proj.shape[1], dtype=np.float32)[None, :, None]
    amb = (0.02 * proj).astype(np.float32)
    raw, info = simulate_raw(proj, amb, cfg, None, ETENDUE, optics=lambda r: r * fall, exposure_quantum_s=q)
    assert info["exposure_s_used"] == pytest.approx(q)
    s = info["projector_led_scale"]
    assert 0 < s < 1
    assert info["usability"]["median_level"] == pytest.approx(0.45, abs=0.002)
    # the frame is s·P + A behind the lens: the same as the dimmed light given at full current
    ref, _ = simulate_raw((proj * np.float32(s)).astype(np.float32), amb,
                          cfg.model_copy(update={"auto_exposure": False, "exposure_s": q}), None, ETENDUE,
                          optics=lambda r: r * fall, led_scale=1.0)
    assert np.abs(raw.astype(np.int32) - ref).max() <= 1


def test_raw_usability_closed_form():
    cfg = SensorConfig()
    raw = np.full((10, 10), 16, np.uint16)
    raw[:, :5] = 4095  # half saturated
    raw[0, 0] = 16
    mask = np.zeros((10, 10), bool)
    mask[:, 3:7] = True  # 2 of 4 columns saturated
    u = raw_usability(raw, cfg, mask)
    assert u["pixels"] == 40 and u["saturated_fraction"] == 0.5
    assert u["median_level"] == pytest.approx(((4095 + 16) / 2 - 16) / (4095 - 16))
    assert raw_usability(raw, cfg, None)["region"] == "frame"
    empty = raw_usability(raw, cfg, np.zeros((10, 10), bool))  # an empty region meters the frame
    assert empty["region"] == "frame" and empty["saturated_fraction"] == 0.49


def test_one_projector_lights_both_cameras_with_the_lower_led_current():
    """develop_pair: the right camera sees 4x the light of the left; both are too bright for one
    colour cycle, and the LED current is the right camera's need (the lower), so that neither
    synchronised exposure is shorter than one cycle; the left then meters more than one cycle's worth
    and its exposure is whole cycles (rounded down)."""
    import dataclasses

    from synth.camera.config import IspConfig, PpnConfig
    from synth.camera.pipeline import develop_pair
    from synth.config import load_config
    from synth.pipeline import GenerationContext
    from synth.rig.lens import CameraOpticsConfig

    ctx = GenerationContext.build(load_config(None, ["rig.resolution_scale=0.05"]))
    # the big-pixel sensor (one Bayer pixel per render pixel): the light per pixel as drawn below
    setups = tuple(dataclasses.replace(s, optics=CameraOpticsConfig(model="pinhole"),
                                       sensor=quiet(exposure_s=0.05, mosaic_pitch="binned"),
                                       isp=IspConfig(white_balance="none", ccm="identity"))
                   for s in ctx.camera_setups())
    cam = setups[0].camera
    q = setups[0].sequence.cycle_s
    rng = np.random.default_rng(4)
    shape = (cam.height_px, cam.width_px, 3)
    prims = (rng.uniform(0.5, 1.0, (3, *shape)) * 1e16 / 3).astype(np.float32)
    amb = np.zeros(shape, np.float32)
    left, right = develop_pair((prims.sum(0), 4 * prims.sum(0)), (amb, amb), setups, PpnConfig(), "D65", 1,
                               (prims, 4 * prims))
    sl, sr = left.info["sensor"], right.info["sensor"]
    assert sl["projector_led_scale"] == sr["projector_led_scale"] < 1.0
    assert sr["exposure_s_used"] == pytest.approx(q)
    assert sl["exposure_s_used"] >= q * (1 - 1e-9)
    assert sl["exposure_s_used"] / q == pytest.approx(round(sl["exposure_s_used"] / q), abs=1e-9)
    assert sr["usability"]["median_level"] == pytest.approx(0.45, abs=0.01)
    assert not sl["colour_cycle"]["below_one_cycle"] and not sr["colour_cycle"]["below_one_cycle"]


# --------------------------------------------------------------------------------------------
# synth stats: usability
# --------------------------------------------------------------------------------------------


def _fake_sample(root, index: int, level: float, sat: float, exposure_s: float, gains=(1.0, 1.0, 1.0), led=1.0):
    import json

    d = root / "samples" / f"{index:06d}"
    d.mkdir(parents=True)
    cam = {"sensor": {"exposure_s_used": exposure_s, "projector_led_scale": led, "projector_primary_gains": list(gains),
                      "usability": {"region": "lit", "pixels": 100, "median_level": level, "saturated_fraction": sat},
                      "colour_cycle": {"cycle_s": 1 / 240, "cycles": exposure_s * 240, "below_one_cycle": exposure_s * 240 < 1}},
           "ppn": {"valid_fraction": 0.5, "valid_fraction_lit": 0.9}}
    (d / "meta.json").write_text(json.dumps({"index": index, "cameras": [cam, cam]}))


def test_usability_statistics_name_dark_saturated_and_short_samples(tmp_path):
    from synth.dataset.usability_stats import format_usability, usability_statistics

    _fake_sample(tmp_path, 0, 0.40, 0.001, 2 / 240)
    _fake_sample(tmp_path, 1, 0.05, 0.000, 1 / 240, led=0.5)  # dark
    _fake_sample(tmp_path, 2, 0.50, 0.050, 3 / 240)  # saturated
    _fake_sample(tmp_path, 3, 0.35, 0.000, 0.5 / 240, gains=(1.3, 0.8, 1.0))  # free-running, under a cycle
    _fake_sample(tmp_path, 4, 0.40, 0.001, 2 / 240, led=1.0 + 1e-15)  # one value to rounding: one bin
    st = usability_statistics(tmp_path)
    w = "\n".join(st["warnings"])
    assert "000001/cam0" in w and "000001/cam1" in w and "dark" in st["warnings"][0]
    assert "saturated" in st["warnings"][1] and "000002/cam0" in st["warnings"][1] and "000001" not in st["warnings"][1]
    assert "colour cycle" in st["warnings"][2] and "000003/cam1" in st["warnings"][2] and "000000" not in st["warnings"][2]
    h = st["histograms"]["median_lit_level"]
    assert h["num"] == 10 and sum(h["counts"]) == 10 and h["edges"][0] == 0.0 and h["edges"][-1] == 1.0
    assert h["counts"][0] == 2 and h["counts"][4] == 4 and h["counts"][5] == 2 and h["counts"][3] == 2
    assert st["summary"]["median_lit_level_ge_0p25"] == 0.8
    c3 = st["samples"][3]["cameras"][0]
    assert c3["primary_gain_spread"] == pytest.approx(1.3 / 0.8) and c3["below_one_cycle"]
    assert st["samples"][1]["cameras"][1]["projector_led_scale"] == 0.5
    assert st["samples"][0]["cameras"][0]["ppn_valid_lit_fraction"] == 0.9
    text = format_usability(st)
    assert "BELOW ONE CYCLE" in text and "median_lit_level" in text
    assert usability_statistics(tmp_path, dark_level=0.01, max_saturated=0.1)["warnings"][0].startswith("2 image(s) exposed")


def test_the_pair_chooses_the_led_current_the_native_pitch_sensor_would_choose():
    """At the native-pitch mosaic (a render pixel is b x b native pixels, each with 1/b² of the
    bin's etendue) the LED current develop_pair chooses for a camera (camera_led_scale) is the
    one that camera's sensor stage chooses alone, on the same native-pitch image: the bin's
    etendue would meter b² times the light and dim the LEDs for nothing."""
    import dataclasses

    from synth.camera.config import IspConfig, PpnConfig
    from synth.camera.pipeline import camera_led_scale, develop_camera
    from synth.config import load_config
    from synth.pipeline import GenerationContext
    from synth.rig.lens import CameraOpticsConfig

    ctx = GenerationContext.build(load_config(None, ["rig.resolution_scale=0.1"]))
    setup = dataclasses.replace(ctx.camera_setups()[0], optics=CameraOpticsConfig(model="pinhole"),
                                sensor=quiet(exposure_s=0.05), isp=IspConfig(white_balance="none", ccm="identity"))
    b = setup.native_factor
    assert b == 10
    cam = setup.camera
    rng = np.random.default_rng(4)
    # bright enough that one colour cycle overexposes: the LEDs are dimmed
    prims = (rng.uniform(0.5, 1.0, (3, cam.height_px, cam.width_px, 3)) * 20 * b**2 * 1e16 / 3).astype(np.float32)
    amb = np.zeros_like(prims[0])
    led = camera_led_scale(prims.sum(0), amb, setup)
    alone = develop_camera(prims.sum(0), amb, setup, PpnConfig(), "D65", np.random.default_rng(0), prims)
    assert 0.0 < led < 1.0
    assert alone.info["sensor"]["projector_led_scale"] == pytest.approx(led, rel=1e-9)


# --------------------------------------------------------------------------------------------
# The highlight limit holds in the delivered 8-bit image (the ISP's white balance and CCM)
# --------------------------------------------------------------------------------------------


def _blocky_log_uniform(shape_blocks=(12, 15), block=8, decades=2.0, seed=0) -> np.ndarray:
    """A neutral [H, W] rate of constant 8x8 blocks, log-uniform over ``decades`` (each block one
    value), so that the bilinear demosaic is exact inside a block."""
    rng = np.random.default_rng(seed)
    n = shape_blocks[0] * shape_blocks[1]
    vals = 1.0e5 * np.power(10.0, decades * (np.arange(n) + 0.5) / n)
    rng.shuffle(vals)
    return np.kron(vals.reshape(shape_blocks), np.ones((block, block)))


@pytest.mark.parametrize("highlight", ["output", "raw"])
def test_the_highlight_limit_holds_in_the_delivered_8bit_image(highlight):
    """A white balance with an R gain of 2 clips the 8-bit output's R where the raw R is at half
    scale. The 'output' highlight limit puts the (1 - max_saturated) quantile of the pixels'
    developed maximum channel at the 8-bit clip: t = clip·FS / (2 q), and the lit pixels of
    im*.png clipped in any channel are at most max_saturated (plus the demosaic's block edges);
    the 'raw' limit (the sensor alone) exposes twice as long and clips several times as many."""
    from synth.camera.config import IspConfig
    from synth.camera.isp import isp_clip_matrix, process_raw

    rate = _blocky_log_uniform()  # e-/s at an etendue of 1
    isp = IspConfig(white_balance="fixed", wb_gains=(2.0, 1.0, 1.0), ccm="identity", tone="linear", demosaic="bilinear")
    cfg = quiet(auto_exposure_target=0.45, auto_exposure_max_saturated=0.05, auto_exposure_highlight=highlight,
                mosaic_pitch="binned")
    clip = isp_clip_matrix(isp, "D65")
    assert np.allclose(clip(np.ones((4, 3))), np.diag([2.0, 1.0, 1.0]) / (254.5 / 255), rtol=1e-4)
    raw, info = simulate_raw(_image(rate, rate.shape), None, cfg, None, 1.0, lambda r: r, output_clip=clip)
    q = np.quantile(rate, 0.95)
    t = info["exposure_s_used"]
    fs = cfg.full_scale_e
    if highlight == "output":
        assert t == pytest.approx((254.5 / 255) * fs / (2.0 * q), rel=2e-3)
    else:
        assert t == pytest.approx(fs / q, rel=2e-3)
    rgb_u8, _, _ = process_raw(raw, cfg, isp, "D65")
    clipped = float(np.mean((rgb_u8 == 255).any(axis=2)))
    if highlight == "output":
        assert clipped <= 0.05 + 0.02
    else:
        assert clipped > 0.15
    assert info["usability"]["saturated_fraction"] == pytest.approx(0.0 if highlight == "output" else 0.05, abs=0.02)


def test_usability_of_the_8bit_image_from_meta_or_from_the_files(tmp_path):
    """The 8-bit image's figures: from meta.json (isp.usability) where written, else from im{i}.png and
    mask{i}lit.png; an image clipped in the 8-bit output but not in the raw frame is named saturated."""
    import json

    import cv2

    from synth.camera.isp import image_usability
    from synth.dataset.usability_stats import usability_statistics

    img = np.full((10, 20, 3), 100, np.uint8)
    img[0, :5] = (255, 40, 40)  # 5 pixels with one channel clipped
    lit = np.zeros((10, 20), bool)
    lit[:5] = True  # 100 lit pixels, 5 of them clipped
    use = image_usability(img, lit)
    assert use == {"region": "lit", "pixels": 100, "median_level": pytest.approx(100 / 255), "saturated_fraction": 0.05}
    _fake_sample(tmp_path, 0, 0.40, 0.001, 2 / 240)  # raw fine, no isp record: read from the files
    d = tmp_path / "samples" / "000000"
    for i in (0, 1):
        cv2.imwrite(str(d / f"im{i}.png"), img[..., ::-1])
        cv2.imwrite(str(d / f"mask{i}lit.png"), lit.astype(np.uint8) * 255)
    _fake_sample(tmp_path, 1, 0.40, 0.001, 2 / 240)
    meta = json.loads((tmp_path / "samples" / "000001" / "meta.json").read_text())
    for cam in meta["cameras"]:
        cam["isp"] = {"usability": {"region": "lit", "pixels": 100, "median_level": 0.3, "saturated_fraction": 0.0}}
    (tmp_path / "samples" / "000001" / "meta.json").write_text(json.dumps(meta))
    st = usability_statistics(tmp_path)
    c0, c1 = st["samples"][0]["cameras"][0], st["samples"][1]["cameras"][0]
    assert c0["output_saturated_lit_fraction"] == 0.05 and c0["output_median_lit_level"] == pytest.approx(100 / 255)
    assert c1["output_saturated_lit_fraction"] == 0.0 and c1["output_median_lit_level"] == 0.3
    sat = [w for w in st["warnings"] if "saturated" in w]
    assert len(sat) == 1 and "000000/cam0" in sat[0] and "000001" not in sat[0]
    assert st["summary"]["output_median_lit_level_ge_0p25"] == 1.0


def test_the_8bit_clip_level_closed_form():
    """The linear value from which the 8-bit image reads 255: 254.5/255 through the inverse tone
    curve, over the exposure scale (linear: 0.99804; sRGB: ((254.5/255 + 0.055)/1.055)^2.4)."""
    from synth.camera.config import IspConfig
    from synth.camera.isp import isp_clip_level, linear_to_u8

    assert isp_clip_level(IspConfig(tone="linear", exposure_scale=2.0)) == pytest.approx(254.5 / 255 / 2.0, rel=1e-9)
    srgb = ((254.5 / 255 + 0.055) / 1.055) ** 2.4
    assert isp_clip_level(IspConfig(tone="srgb")) == pytest.approx(srgb, rel=1e-9)
    for tone in ("linear", "srgb"):
        level = isp_clip_level(IspConfig(tone=tone, exposure_scale=1.5))
        x = np.array([level * 0.999, level * 1.001], np.float32)
        assert linear_to_u8(x, tone, 2.2, 1.5).tolist() == [254, 255]
