"""Occlusion-aware depth defocus (``camera.optics.depth_defocus: layered``) against an exact thin
lens written here: two fronto-parallel planes, a half-plane foreground over a background, seen
through a thin lens by sampling its aperture (a ray from pixel x through the aperture point a,
|a| <= 1, meets the plane at depth z at the pinhole-image position x + a·c(z)/2, with the signed
circle of confusion c = 2 R fx (1/z - 1/S); it sees the foreground where that position lies on
it, else the background). Also: ``camera.optics.model=pinhole`` over default.yaml through the CLI."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from synth.camera import optics as opt
from synth.rig.geometry import RigConfig, build_rig
from synth.rig.lens import CameraOpticsConfig

H, W, X0, PERIOD = 48, 112, 56, 8


def _texture(u: np.ndarray, v: np.ndarray, checker: bool, phase: float) -> np.ndarray:
    if not checker:
        return np.ones_like(u)
    return 0.5 + 0.4 * np.sign(np.sin(np.pi * (u + phase) / PERIOD) * np.sin(np.pi * (v + 0.5 * phase) / PERIOD))


def two_planes(c_fg: float, c_bg: float, checker: bool, n: int = 1024):
    """(pinhole image [H, W, 3], signed CoC [H, W], exact thin-lens image [H, W]); the
    foreground is x < X0, both images integrated over the pixel (8x8 and jittered samples)."""
    v, u = np.mgrid[0:H, 0:W].astype(np.float64)
    ss = (np.arange(8) + 0.5) / 8 - 0.5
    pin = sum(np.where(u + dx < X0, _texture(u + dx, v + dy, checker, 0.0), _texture(u + dx, v + dy, checker, 3.0))
              for dx in ss for dy in ss) / 64.0
    r, th = np.sqrt((np.arange(n) + 0.5) / n), np.arange(n) * math.pi * (3 - math.sqrt(5))
    ax, ay = r * np.cos(th), r * np.sin(th)
    rng = np.random.default_rng(0)
    ref = np.zeros((H, W))
    for k in range(0, n, 256):
        jx, jy = rng.random(256) - 0.5, rng.random(256) - 0.5
        uu, vv = u[..., None] + jx, v[..., None] + jy
        uf, vf = uu + ax[k:k + 256] * c_fg / 2, vv + ay[k:k + 256] * c_fg / 2
        ub, vb = uu + ax[k:k + 256] * c_bg / 2, vv + ay[k:k + 256] * c_bg / 2
        ref += np.where(uf < X0, _texture(uf, vf, checker, 0.0), _texture(ub, vb, checker, 3.0)).sum(-1)
    img = np.repeat(pin[..., None], 3, axis=2).astype(np.float32)
    return img, np.where(u < X0, c_fg, c_bg), ref / n


CASES = {"blurred foreground, sharp background": (8.0, 0.0), "sharp foreground, blurred background": (0.0, -8.0),
         "both blurred, unequally": (6.0, -2.5)}


@pytest.mark.parametrize("case", sorted(CASES))
def test_equal_radiance_planes_stay_flat_across_the_depth_edge(case):
    img, coc, ref = two_planes(*CASES[case], checker=False)
    assert np.allclose(ref, 1.0)  # the thin lens: every ray meets a plane of radiance 1
    out = opt.defocus_layered(img, coc)
    assert np.abs(out / 1.0 - 1.0).max() <= 0.05
    old = opt.defocus_scatter(img, coc)  # what the scatter did: ±CoC/2 bands
    assert np.abs(old - 1.0).max() > 0.15


@pytest.mark.parametrize("case", sorted(CASES))
def test_checker_planes_have_no_band_at_the_depth_edge(case):
    """Equal-mean checkers: the mean over the rows (whole periods) across the edge follows the
    exact thin lens within 5 % (the scatter: ±19-42 %); pixel by pixel within 6 px of the edge the
    error stays below the scatter's and 20 %: what is left is the texture the pinhole image hides
    (the background behind the foreground's edge, which the lens partly sees)."""
    img, coc, ref = two_planes(*CASES[case], checker=True)
    out = opt.defocus_layered(img, coc)[..., 0].astype(np.float64)
    inner = slice(12, -12)
    band = out.mean(axis=0)[inner] / ref.mean(axis=0)[inner] - 1.0
    assert np.abs(band).max() <= 0.05
    near = np.abs(np.arange(W) - X0) <= 6
    err = np.sqrt(np.mean((out - ref)[:, near] ** 2)) / ref.mean()
    old = opt.defocus_scatter(img, coc)[..., 0]
    err_old = np.sqrt(np.mean((old - ref)[:, near] ** 2)) / ref.mean()
    assert err <= 0.2 and err < err_old


def test_one_plane_is_the_disc_blur_of_its_circle_of_confusion():
    """A fronto-parallel plane: every layered composite is the disc of the plane's CoC (the
    coverage is 1, so nothing normalises), equal to the scatter."""
    rng = np.random.default_rng(4)
    img = rng.random((40, 50, 3)).astype(np.float32)
    coc = np.full((40, 50), -3.0)
    from synth.rig.lens import disc_kernel
    import cv2

    ref = cv2.filter2D(img, -1, disc_kernel(3.0), borderType=cv2.BORDER_REFLECT)
    np.testing.assert_allclose(opt.defocus_layered(img, coc), ref, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(opt.defocus_scatter(img, coc), ref, rtol=1e-5, atol=1e-6)


def test_signed_coc_orders_by_depth_and_is_the_thin_lens_formula():
    cam = build_rig(RigConfig(resolution_scale=0.25), 1280, 720).left
    lens = CameraOpticsConfig(model="thinlens", f_number=2.0, focus_distance_m=0.8)
    z = np.array([[0.4, 0.8, 2.0, np.inf]])
    c = opt.signed_coc_px(z, cam, lens)
    r = 12e-3 / (2 * 2.0)
    expected = [2 * r * cam.fx_px * (1 / zz - 1 / 0.8) for zz in (0.4, 0.8, 2.0, 1e3)]
    np.testing.assert_allclose(c[0], expected, rtol=1e-9)
    assert c[0, 0] > 0 > c[0, 2] and np.all(np.diff(c[0]) < 0)


@pytest.mark.render
def test_pinhole_over_default_yaml_through_the_cli(tmp_path):
    """Issue 20.7: default.yaml spells out the thin lens's keys (defocus: depth among them);
    switching the model to a pinhole must just work, with no defocus."""
    from synth.cli import main

    out = tmp_path / "ds"
    rc = main(["generate", "--config", "render_configs/default.yaml", "--set", "camera.optics.model=pinhole",
               "--set", "rig.resolution_scale=0.05", "--set", "render.projector_spp=4", "--set", "render.ambient_spp=4",
               "--num", "1", "--out", str(out), "--workers", "1", "--no-progress"])
    assert rc == 0
    meta = json.loads((out / "samples" / "000000" / "meta.json").read_text())
    optics = meta["cameras"][0]["optics"]
    assert optics["model"] == "pinhole" and optics["defocus"] == "none"
    with pytest.raises(ValueError, match="needs a thin lens"):
        CameraOpticsConfig(model="pinhole", defocus="render")


@pytest.mark.parametrize("case", sorted(CASES))
def test_unequal_radiance_planes_follow_the_thin_lens(case):
    """A foreground twice as bright as the background: the thin lens mixes them by the share of the
    aperture that sees each. On the background's side (past the edge pixel, which the pinhole image
    mixes and the GT gives one depth) the layered composite follows it within 10 % of the background
    (a blurred foreground edge is semi-transparent over it, a sharp one hides a blurred background).
    On the foreground's side of a blurred foreground edge the lens sees the background the pinhole
    image hides: the composite fills it with the foreground (within 35 % at the edge pixel), and its
    largest error stays below the scatter's."""
    img, coc, _ = two_planes(*CASES[case], checker=False, n=256)
    fg = np.arange(W) < X0
    img *= np.where(fg, 2.0, 1.0)[None, :, None].astype(np.float32)
    c_fg, _ = CASES[case]
    n = 4096
    r, th = np.sqrt((np.arange(n) + 0.5) / n), np.arange(n) * math.pi * (3 - math.sqrt(5))
    jx = np.random.default_rng(1).random(n) - 0.5
    u = np.arange(W, dtype=np.float64)[:, None] + jx
    ref = np.where(u + r * np.cos(th) * c_fg / 2 < X0, 2.0, 1.0).mean(axis=1)  # depends on u only
    err = np.abs(opt.defocus_layered(img, coc)[H // 2, :, 0] - ref)
    old = np.abs(opt.defocus_scatter(img, coc)[H // 2, :, 0] - ref)
    bg = slice(X0 + 1, W - 8)
    assert err[bg].max() <= 0.1
    rest = np.zeros(W, bool)
    rest[8:-8] = True
    rest[X0] = False  # the mixed edge pixel
    assert err[rest].max() <= 0.35 and err[rest].max() < old[rest].max()
