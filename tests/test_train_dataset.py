"""``synth.train.dataset.SynthStereoDataset``: the RAFT-Stereo / IGEV item contract, masks,
+inf handling, on-the-fly development, and geometry-preserving augmentations."""

from __future__ import annotations

import shutil

import cv2
import numpy as np
import pytest
import torch

from synth.cli import main
from synth.errors import ConfigError
from synth.io import read_pfm, read_png, write_pfm
from synth.train.augment import AugmentConfig, StereoSample, augment, resize_disparity
from synth.train.dataset import SynthStereoDataset
from synth.train.onthefly import OnTheFlyConfig
from synth.train.samples import dataset_roots, parse_masks, read_split

pytestmark = pytest.mark.render


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    out = tmp_path_factory.mktemp("train_ds") / "ds"
    argv = ["generate", "--num", "5", "--out", str(out), "--set", "rig.resolution_scale=0.1",
            "--set", "render.ambient_spp=4", "--no-progress"]
    assert main(argv) == 0
    return out


def _file_valid(folder, masks):
    v = np.isfinite(read_pfm(folder / "disp0.pfm"))
    if "nocc" in masks:
        v &= read_png(folder / "mask0nocc.png") > 127
    if "lit" in masks:
        v &= read_png(folder / "mask0lit.png") > 127
    return v


@pytest.mark.parametrize("mode", ["rgb", "ppn", "ppn_onthefly"])
@pytest.mark.parametrize("masks", ["all", "nocc", "lit", "nocc+lit"])
def test_item_contract_and_masks(root, mode, masks):
    ds = SynthStereoDataset(root, "train", mode, masks=masks)
    assert len(ds) == len(read_split(root, "train")) >= 1
    paths, img1, img2, disp, valid = ds[0]
    h, w = read_pfm(ds.sample_folder(0) / "disp0.pfm").shape
    assert len(paths) == 3 and all(isinstance(p, str) for p in paths) and paths[2].endswith("disp0.pfm")
    assert img1.shape == img2.shape == (3, h, w) and img1.dtype == img2.dtype == torch.float32
    assert disp.shape == (1, h, w) and disp.dtype == torch.float32
    assert valid.shape == (h, w) and valid.dtype == torch.float32
    assert 0 <= float(img1.min()) and float(img1.max()) <= 255 and float(img1.max()) > 1  # 0..255, not 0..1
    assert torch.isfinite(disp).all() and set(torch.unique(valid).tolist()) <= {0.0, 1.0}
    expect = _file_valid(ds.sample_folder(0), parse_masks(masks))
    assert np.array_equal(valid.numpy() > 0, expect)
    assert (disp[0][valid > 0] > 0).all() and (disp[0][valid == 0] == 0).all()
    gt = read_pfm(ds.sample_folder(0) / "disp0.pfm")
    assert np.array_equal(disp[0].numpy()[expect], gt[expect])


def test_inf_gt_is_invalid_and_zero(root, tmp_path):
    copy = tmp_path / "ds"
    shutil.copytree(root, copy, symlinks=True)
    folder = read_split(copy, "train")[0]
    d = read_pfm(folder / "disp0.pfm")
    d[10:30, 40:90] = np.inf
    write_pfm(folder / "disp0.pfm", d)
    aug = AugmentConfig(scale_range=(0.3, 0.3))
    for a in (None, aug):
        _, _, _, disp, valid = SynthStereoDataset(copy, "train", "rgb", augment=a)[0]
        assert torch.isfinite(disp).all()
        assert (disp[0][valid == 0] == 0).all() and (disp[0][valid > 0] > 0).all()
    _, _, _, disp, valid = SynthStereoDataset(copy, "train", "rgb")[0]
    assert (valid[10:30, 40:90] == 0).all() and (disp[0, 10:30, 40:90] == 0).all()


def test_default_collate_batches(root):
    ds = SynthStereoDataset(root, "train", "ppn", augment=AugmentConfig(crop_hw=(64, 96)))
    _, img1, _, disp, valid = next(iter(torch.utils.data.DataLoader(ds, batch_size=2)))
    assert img1.shape == (2, 3, 64, 96) and disp.shape == (2, 1, 64, 96) and valid.shape == (2, 64, 96)


def test_several_roots_and_sweep_folders(root, tmp_path):
    sweep = tmp_path / "sweep"
    sweep.mkdir()
    (sweep / "a").symlink_to(root, target_is_directory=True)
    (sweep / "b").symlink_to(root, target_is_directory=True)
    assert dataset_roots(sweep) == [sweep / "a", sweep / "b"]
    n = len(SynthStereoDataset(root, "val"))
    assert len(SynthStereoDataset([root, root], "val")) == 2 * n
    assert len(SynthStereoDataset(sweep, "val")) == 2 * n
    with pytest.raises(ConfigError, match="neither a dataset root"):
        dataset_roots(tmp_path)


def test_onthefly_is_seeded_per_item_and_epoch(root):
    cfg = OnTheFlyConfig({"camera.sensor.exposure_s": (0.002, 0.02)}, log_uniform=("camera.sensor.exposure_s",))
    ds = SynthStereoDataset(root, "train", "ppn_onthefly", onthefly=cfg, seed=3)
    a = ds[0][1]
    assert torch.equal(a, ds[0][1])  # same (seed, epoch, index): same item
    ds.set_epoch(1)
    assert not torch.equal(a, ds[0][1])  # other epoch: other parameters and noise
    ds_rgb = SynthStereoDataset(root, "train", "rgb_onthefly",
                                onthefly=OnTheFlyConfig({"camera.sensor.exposure_s": (1e-4, 1e-4)}))
    dark = ds_rgb[0][1]
    bright = SynthStereoDataset(root, "train", "rgb_onthefly",
                                onthefly=OnTheFlyConfig({"camera.sensor.exposure_s": (0.02, 0.02)}))[0][1]
    assert float(dark.mean()) < float(bright.mean())
    with pytest.raises(ConfigError):
        SynthStereoDataset(root, "train", "ppn_onthefly", onthefly=OnTheFlyConfig({"camera.sensor.exposur_s": (1, 2)}))[0]


def test_photometric_jitter_refused_for_ppn_and_bad_inputs(root):
    with pytest.raises(ConfigError, match="not a radiometric image"):
        SynthStereoDataset(root, "train", "ppn", augment=AugmentConfig(gain_range=(0.8, 1.2)))
    with pytest.raises(ConfigError, match="unknown mask"):
        SynthStereoDataset(root, "train", "rgb", masks="nocc+lti")
    with pytest.raises(ConfigError, match="input"):
        SynthStereoDataset(root, "train", "hsv")


# --- geometry of the augmentations ------------------------------------------------------------


def _warp_error(left, right, disp, valid):
    """Mean |left(x) - right(x - d)| over valid pixels whose match lies inside the image."""
    h, w = disp.shape
    xs = np.arange(w, dtype=np.float32)[None, :] - disp
    ys = np.repeat(np.arange(h, dtype=np.float32)[:, None], w, 1)
    warped = cv2.remap(right.astype(np.float32), xs.astype(np.float32), ys, cv2.INTER_LINEAR)
    m = valid & (xs >= 0) & (xs <= w - 1)
    return float(np.abs(warped - left)[m].mean()), int(m.sum())


def _textured_pair(d=5.0, h=80, w=160, seed=0):
    rng = np.random.default_rng(seed)
    tex = cv2.GaussianBlur(rng.uniform(0, 255, (h, w + 16, 3)).astype(np.float32), (0, 0), 2.0)
    tex = (tex - tex.mean()) * 4 + 128
    left = np.clip(tex[:, :w], 0, 255)
    right = np.clip(tex[:, int(d):int(d) + w], 0, 255)  # right(x) = left(x + d)
    disp = np.full((h, w), d, np.float32)
    valid = np.ones((h, w), bool)
    valid[:, : int(d)] = False  # no match in the right image
    disp_r = np.full((h, w), d, np.float32)
    valid_r = np.ones((h, w), bool)
    valid_r[:, w - int(d):] = False
    return StereoSample(left, right, disp, valid, disp_r, valid_r)


@pytest.mark.parametrize("seed", range(4))
def test_augmentation_keeps_a_known_shift_consistent(seed):
    s = _textured_pair()
    e0, _ = _warp_error(s.left, s.right, s.disp, s.valid)
    cfg = AugmentConfig(crop_hw=(48, 96), scale_range=(-0.3, 0.5), stretch_range=(-0.2, 0.2), flip_prob=0.5)
    a = augment(s, cfg, np.random.default_rng(seed))
    assert a.left.shape == (48, 96, 3) and a.disp.shape == (48, 96)
    e, n = _warp_error(a.left, a.right, a.disp, a.valid)
    wrong, _ = _warp_error(a.left, a.right, a.disp + 2.0, a.valid)
    assert n > 0.5 * 48 * 96
    assert e < 2.0 and e < 0.1 * wrong, (e0, e, wrong)


def test_stereo_flip_uses_the_right_disparity():
    s = _textured_pair(d=7.0)
    a = augment(s, AugmentConfig(flip_prob=1.0), np.random.default_rng(0))
    e, n = _warp_error(a.left, a.right, a.disp, a.valid)
    assert n > 0 and e < 1e-3 and (a.disp[a.valid] > 0).all()


def test_augmentation_keeps_a_rendered_sample_consistent(root):
    base = SynthStereoDataset(root, "train", "rgb", masks="nocc+lit")
    aug = SynthStereoDataset(root, "train", "rgb", masks="nocc+lit",
                             augment=AugmentConfig(crop_hw=(96, 160), scale_range=(0.3, 0.3)))
    _, l0, r0, d0, v0 = base[0]
    e0, _ = _warp_error(l0.permute(1, 2, 0).numpy(), r0.permute(1, 2, 0).numpy(), d0[0].numpy(), v0.numpy() > 0)
    _, l1, r1, d1, v1 = aug[0]
    args = (l1.permute(1, 2, 0).numpy(), r1.permute(1, 2, 0).numpy())
    e1, n1 = _warp_error(*args, d1[0].numpy(), v1.numpy() > 0)
    unscaled, _ = _warp_error(*args, d1[0].numpy() / 2 ** 0.3, v1.numpy() > 0)  # forgot to scale d
    assert n1 > 1000
    assert e1 < 1.5 * e0 + 2.0 and e1 < 0.6 * unscaled, (e0, e1, unscaled)


def test_resize_disparity_never_spreads_inf():
    d = np.full((20, 30), 8.0, np.float32)
    d[5:10, 10:20] = np.inf
    v = np.isfinite(d)
    out, ov = resize_disparity(d, v, (45, 31))
    assert np.isfinite(out).all() and (out[~ov] == 0).all()
    assert np.allclose(out[ov], 8.0 * 45 / 30)
    assert ov.sum() < v.mean() * ov.size  # the border of the hole is dropped, not blended


def test_gain_offset_jitter_leaves_the_phase_unchanged():
    from synth.camera.ppn import rgb_to_wrapped_phase

    s = _textured_pair()
    s.left = 60 + 0.5 * s.left  # keep clear of clipping
    s.right = 60 + 0.5 * s.right
    phi = rgb_to_wrapped_phase(s.left / 255.0)
    a = augment(s, AugmentConfig(gain_range=(0.7, 1.3), offset_range=(-20, 20)), np.random.default_rng(1))
    assert not np.allclose(a.left, s.left)
    d = np.angle(np.exp(1j * (rgb_to_wrapped_phase(a.left / 255.0) - phi)))
    assert np.abs(d).max() < 1e-4
