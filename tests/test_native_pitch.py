"""The native-pitch sensor of a scaled rig (``camera.sensor.mosaic_pitch: native``,
:mod:`synth.camera.pitch`) against references written here: block means and linear ramps for the
upsamplers, a numpy model of the native camera (replicated bins, the native pixel's etendue, an
RGGB mosaic, EMVA without noise, OpenCV's bilinear demosaic, the bin mean) and the photon transfer
of one native pixel (EMVA 1288: variance = mean + σ_d² in e²)."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from synth.camera.config import IspConfig, PpnConfig, SensorConfig
from synth.camera.pipeline import CameraSetup, develop_camera
from synth.camera.pitch import PITCH_UPSAMPLERS, native_factor, native_to_render, render_to_native
from synth.rig.geometry import RigConfig, build_rig
from synth.rig.lens import CameraOpticsConfig

QE = "camera_qe_imx249_approx"


def small_rig(scale: float):
    """A 240x180 native sensor at 5.86 µm (so every scale stays small)."""
    return build_rig(RigConfig(resolution_scale=scale, camera={"width_px": 240, "height_px": 180}), 1280, 720)


def plain_isp() -> IspConfig:
    return IspConfig(white_balance="none", ccm="identity", demosaic="bilinear")


@pytest.mark.parametrize("method", sorted(PITCH_UPSAMPLERS))
@pytest.mark.parametrize("factor", [2, 3, 5])
def test_every_upsampler_keeps_each_bin_mean_and_stays_non_negative(method, factor):
    rng = np.random.default_rng(factor)
    x = (rng.random((14, 22, 3)) ** 3).astype(np.float32)  # dark cells next to bright ones (cubic overshoot)
    x[3:6, 4:9] = 0.0
    u = render_to_native(x, factor, method)
    assert u.shape == (14 * factor, 22 * factor, 3) and u.dtype == np.float32
    assert u.min() >= 0.0
    means = u.reshape(14, factor, 22, factor, 3).astype(np.float64).mean(axis=(1, 3))
    np.testing.assert_allclose(means, x, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("method", ["linear", "cubic"])
def test_interpolating_upsamplers_reproduce_a_linear_ramp_at_the_native_pixel_centres(method):
    """A linear image is its own interpolant, and its bin means are its values at the bin
    centres: the native pixel i of a factor-b bin sits at render coordinate (i + 0.5)/b - 0.5."""
    b = 3
    v, u = np.mgrid[0:20, 0:30].astype(np.float64)
    x = np.repeat((5.0 + 0.3 * u + 0.2 * v)[..., None], 3, axis=2).astype(np.float32)
    up = render_to_native(x, b, method)
    vn, un = np.mgrid[0:60, 0:90].astype(np.float64)
    ref = 5.0 + 0.3 * ((un + 0.5) / b - 0.5) + 0.2 * ((vn + 0.5) / b - 0.5)
    inner = (slice(2 * b, -2 * b), slice(2 * b, -2 * b))  # OpenCV replicates the border
    # bilinear is exact; OpenCV's bicubic (Keys, a = -0.75) is exact on constants only: on this
    # ramp (0.1 per native px along u) it errs by ±0.011 at the sub-pixel offsets ±1/3, 0.11 native px
    np.testing.assert_allclose(up[..., 0][inner], ref[inner], rtol=0, atol=0.02 if method == "cubic" else 2e-4)


def test_native_to_render_is_the_block_mean_and_native_factor_rounds_the_pitch_ratio():
    a = np.arange(36, dtype=np.float32).reshape(6, 6)
    np.testing.assert_allclose(native_to_render(a, 3), [[7.0, 10.0], [25.0, 28.0]])
    assert native_factor(5.86 * 3, 5.86) == 3 and native_factor(5.86 / 0.3, 5.86) == 3
    assert native_factor(5.86, 5.86) == 1 and native_factor(5.0, 5.86) == 1


def _rggb(e: np.ndarray) -> np.ndarray:
    m = np.empty(e.shape[:2])
    m[0::2, 0::2], m[0::2, 1::2] = e[0::2, 0::2, 0], e[0::2, 1::2, 1]
    m[1::2, 0::2], m[1::2, 1::2] = e[1::2, 0::2, 1], e[1::2, 1::2, 2]
    return m


def test_native_pitch_is_the_native_camera_downsampled_after_its_isp():
    """Noise off, pinhole lens, the replicating upsampler: the developed image equals a numpy model
    of the 240x180 native camera (per-native-pixel electrons through the native pixel's etendue,
    RGGB, K e + black rounded, OpenCV's bilinear demosaic) area-downsampled by 3."""
    cam = small_rig(1.0 / 3.0).left
    b = 3
    assert (cam.width_px, cam.height_px) == (80, 60)
    rng = np.random.default_rng(1)
    light = (rng.random((60, 80, 3)) * 6e17 + 1e16).astype(np.float32)  # photon radiance
    t = 4e-3
    s = SensorConfig(noise=False, dark_current_e_per_s=0.0, auto_exposure=False, exposure_s=t,
                     mosaic_pitch="native", native_upsample="replicate")
    got = develop_camera(light, np.zeros_like(light), CameraSetup(cam, CameraOpticsConfig(model="pinhole"), s,
                                                                  plain_isp(), QE), PpnConfig(), "D65",
                         np.random.default_rng(0))
    native_pitch_um = cam.pixel_pitch_um / b
    etendue = (native_pitch_um * 1e-6) ** 2 * math.pi * 0.9 / (4.0 * 4.0**2)  # pinhole: f/4, τ 0.9
    e = np.repeat(np.repeat(light.astype(np.float64), b, 0), b, 1) * etendue * t
    raw = np.clip(np.rint(np.minimum(_rggb(e), s.saturation_e) * s.gain_dn_per_e + s.black_level_dn), 0, 4095)
    assert got.raw_u16.shape == (180, 240)
    diff = np.abs(got.raw_u16.astype(np.float64) - raw)
    assert diff.max() <= 1 and np.count_nonzero(diff) < 1e-3 * diff.size  # float32 electrons: ties at .5 DN
    raw = got.raw_u16.astype(np.float64)
    rgb = cv2.cvtColor((raw - s.black_level_dn).astype(np.uint16), cv2.COLOR_BayerBG2RGB).astype(np.float64)
    ref = rgb.reshape(60, 3, 80, 3, 3).mean(axis=(1, 3)) / (4095 - s.black_level_dn)
    np.testing.assert_allclose(got.linear_rgb, ref, rtol=0, atol=2e-6)
    assert got.info["sensor"]["mosaic"]["native_factor"] == 3


def test_native_pixel_noise_is_the_photon_transfer_of_one_native_pixel():
    """A flat field at 1/3, Poisson shot noise and σ_d: every native pixel of the raw mosaic has the
    mean μ = L · A_native · π τ/(4N²) · t (a ninth of the bin's light) and the variance μ + σ_d² (+ the
    quantisation, 1/(12 K²)), in e²; the binned sensor's one big pixel collects 9 μ."""
    cam = small_rig(1.0 / 3.0).left
    light = np.full((60, 80, 3), 5e17, np.float32)
    t = 2e-3
    kw = dict(noise=True, dark_current_e_per_s=0.0, auto_exposure=False, exposure_s=t, prnu_pct=0.0, dsnu_e=0.0)
    etendue = ((cam.pixel_pitch_um / 3) * 1e-6) ** 2 * math.pi * 0.9 / (4.0 * 16.0)
    mu = 5e17 * etendue * t
    for pitch, n_px, mean_e in (("native", 9, mu), ("binned", 1, 9 * mu)):
        s = SensorConfig(mosaic_pitch=pitch, **kw)
        out = develop_camera(light, np.zeros_like(light), CameraSetup(cam, CameraOpticsConfig(model="pinhole"), s,
                                                                       plain_isp(), QE), PpnConfig(), "D65",
                             np.random.default_rng(7))
        assert out.raw_u16.size == 60 * 80 * n_px
        e = (out.raw_u16.astype(np.float64) - s.black_level_dn) / s.gain_dn_per_e
        var = mean_e + s.dark_noise_e**2 + 1.0 / (12.0 * s.gain_dn_per_e**2)
        assert abs(e.mean() - mean_e) < 4 * math.sqrt(var / e.size) + 0.5 / s.gain_dn_per_e / math.sqrt(e.size)
        assert abs(e.var() / var - 1.0) < 5 * math.sqrt(2.0 / e.size)


def test_native_pitch_at_full_resolution_is_the_binned_sensor_bit_for_bit():
    cam = small_rig(1.0).left
    rng = np.random.default_rng(3)
    light = (rng.random((180, 240, 3)) * 5e17).astype(np.float32)
    outs = []
    for pitch in ("native", "binned"):
        s = SensorConfig(mosaic_pitch=pitch)
        outs.append(develop_camera(light, 0.1 * light, CameraSetup(cam, CameraOpticsConfig(model="thinlens", defocus="none"),
                                                                    s, IspConfig(), QE), PpnConfig(), "D65",
                                   np.random.default_rng(2)))
    assert np.array_equal(outs[0].raw_u16, outs[1].raw_u16) and np.array_equal(outs[0].linear_rgb, outs[1].linear_rgb)
    assert outs[0].info["sensor"]["mosaic"]["native_factor"] == 1
