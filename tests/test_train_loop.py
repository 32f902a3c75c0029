"""``synth.train.models`` / ``synth.train.loop`` / ``synth train``: the small network learns, the
interface holds, checkpoints round-trip and a resumed run is the same run."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from synth.cli import main
from synth.errors import ConfigError
from synth.train.loop import (
    CHECKPOINT,
    FINAL,
    LOG,
    TrainConfig,
    batch_indices,
    disparity_loss,
    load_model,
    read_log,
    train,
)
from synth.train.models import (
    MODELS,
    SmallStereoNet,
    groupwise_correlation_volume,
    soft_argmin,
    upsample_aligned,
    warp_right_to_left,
)

pytestmark = pytest.mark.render


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    out = tmp_path_factory.mktemp("train_loop") / "ds"
    argv = ["generate", "--num", "6", "--out", str(out), "--set", "rig.resolution_scale=0.05",
            "--set", "render.ambient_spp=4", "--set", "render.projector_spp=4", "--workers", "1", "--no-progress"]
    assert main(argv) == 0
    return out


def test_model_interface_any_size():
    torch.manual_seed(0)
    m = MODELS["small"](max_disp=32)
    x = torch.rand(2, 3, 37, 53) * 255
    out = m(x, x)
    assert out.shape == (2, 1, 37, 53) and torch.isfinite(out).all()
    with pytest.raises(ConfigError, match="aggregation"):
        SmallStereoNet(32, aggregation="4d")
    assert MODELS["small"](max_disp=32, aggregation="3d")(x, x).shape == (2, 1, 37, 53)


def test_correlation_volume_peaks_at_the_shift():
    f = torch.randn(1, 8, 4, 20)
    shifted = torch.zeros_like(f)
    shifted[..., :-3] = f[..., 3:]  # right image = left shifted by d = 3 px
    vol = groupwise_correlation_volume(f, shifted, 6, 2)
    assert vol.shape == (1, 2, 6, 4, 20)
    assert (vol[0, :, :, :, 8:].mean((0, 2, 3)).argmax() == 3).item()


@pytest.mark.parametrize("d_px", [7, 10, 13])
def test_one_px_levels_match_at_any_integer_shift(d_px):
    """``level_px=1``: right image = left shifted by d px (any d, not only multiples of the
    stride). Through the model's own (random) feature extractor, level d pairs the same features
    (``V / mean(f1_g ** 2)`` = 1 up to GroupNorm's image-wide statistics, which the shifted
    border changes by a few %) where the receptive fields lie inside both images; every other
    level is far below. The stride-4 volume has no such level for these d."""
    torch.manual_seed(0)
    x1 = torch.rand(1, 3, 32, 160) * 2 - 1
    x2 = torch.empty_like(x1)
    x2[..., :-d_px] = x1[..., d_px:]  # x_r = x_l - d
    x2[..., -d_px:] = x1[..., -1:]
    m = SmallStereoNet(32, level_px=1, refine=False)
    with torch.no_grad():
        f1, vol = m.cost_volume(x1, x2)
        coarse = SmallStereoNet(32, refine=False)
        coarse.features = m.features
        _, v4 = coarse.cost_volume(x1, x2)
    assert vol.shape == (1, m.groups, 32, 8, 40) and v4.shape == (1, m.groups, 8, 8, 40)
    energy = (f1.view(1, m.groups, -1, 8, 40) ** 2).mean(2)[0, :, None, 3:5, 12:32]  # RF (~+-20 px) inside
    ratio = vol[0, :, :, 3:5, 12:32] / energy
    assert torch.allclose(ratio[:, d_px], torch.ones(()), atol=0.05)
    others = [k for k in range(32) if k != d_px]
    assert ratio[:, others].mean((0, 2, 3)).max() < 0.85
    assert (v4[0, :, :, 3:5, 12:32] / energy).mean((0, 2, 3)).max() < 0.85


def test_warp_reproduces_a_shifted_image():
    # right image = left shifted left by d: seen from the left view it is the left image again
    left = torch.rand(1, 3, 6, 40)
    right = torch.zeros_like(left)
    right[..., :-5] = left[..., 5:]  # x_r = x_l - 5
    warped = warp_right_to_left(right, torch.full((1, 1, 6, 40), 5.0))
    assert torch.allclose(warped[..., 5:], left[..., 5:], atol=1e-5)  # float32 grid coordinates: ~1e-6
    half = warp_right_to_left(right, torch.full((1, 1, 6, 40), 4.5))  # bilinear between x - 4 and x - 5
    assert torch.allclose(half[..., 6:-1], 0.5 * (right[..., 2:-5] + right[..., 1:-6]), atol=1e-5)


def test_aligned_upsampling_puts_each_sample_at_its_pixel():
    # a ramp sampled at pixels 0, 4, 8, ... comes back as the same ramp at every pixel
    t = (4.0 * torch.arange(8, dtype=torch.float32)).view(1, 1, 1, 8).expand(1, 1, 3, 8).contiguous()
    up = upsample_aligned(t, (12, 32), 4)
    assert torch.allclose(up[0, 0, :, :29], torch.arange(29, dtype=torch.float32).expand(12, 29), atol=1e-4)
    # F.interpolate(align_corners=False) is 1.5 px off on the same ramp (why it is not used)
    shifted = torch.nn.functional.interpolate(t, size=(12, 32), mode="bilinear", align_corners=False)
    assert shifted[0, 0, 0, 10].item() == pytest.approx(8.5)


class _FixedScores(torch.nn.Module):
    """An aggregation stand-in returning given [1, L, h, w] scores."""

    def __init__(self, scores: torch.Tensor) -> None:
        super().__init__()
        self.scores = scores

    def forward(self, vol, feat):
        return self.scores


@pytest.mark.parametrize("full_res", [False, True])
def test_forward_puts_each_level_at_its_pixel(full_res):
    """Through ``forward``: scores peaked at 4-px level j in 1/4-resolution column j (a disparity
    ramp d = x, exact on the 1/4 grid) give d = 4 j at pixel 4 j and 4 j + 2 half-way, in both
    regressions (``F.interpolate(align_corners=False)`` gave 4 j - 1.5: a 1.5 px shift)."""
    m = SmallStereoNet(32, full_res_regression=full_res, refine=False)
    levels = m.levels  # 8 levels, 8 columns at 1/4 resolution of a 32 px wide image
    scores = torch.full((1, levels, 2, 8), -30.0)
    for j in range(8):
        scores[0, j, :, j] = 30.0
    m.aggregation = _FixedScores(scores)
    d = m(torch.rand(1, 3, 8, 32) * 255, torch.rand(1, 3, 8, 32) * 255)[0, 0]
    x = torch.arange(0, 29, 2)
    assert torch.allclose(d[:, x], x.float().expand(8, -1), atol=1e-3), d[0]


class _GroupUnitFeatures(torch.nn.Module):
    """Features scaled to unit length within each correlation group: a group's correlation is
    then at most 1 / (C/G), reached where the two features are equal (Cauchy-Schwarz)."""

    def __init__(self, features: torch.nn.Module, groups: int) -> None:
        super().__init__()
        self.features, self.groups = features, groups

    def forward(self, x):
        f = self.features(x)
        b, c, h, w = f.shape
        return torch.nn.functional.normalize(f.view(b, self.groups, -1, h, w), dim=2).view(b, c, h, w)


@pytest.mark.parametrize("full_res", [False, True])
def test_volume_skip_alone_recovers_a_constant_shift(full_res):
    """An aggregation that outputs nothing (zero scores): with ``volume_skip`` the soft-argmin
    over the 1-px volume's own correlations (unit features: the matching level is the largest)
    gives the shift d = 7 px of a right image = left shifted, in the interior; without it, the
    uniform distribution's mean (15.5 px over levels 0..31)."""
    torch.manual_seed(0)
    x1 = torch.rand(1, 3, 32, 160) * 255
    x2 = torch.empty_like(x1)
    x2[..., :-7] = x1[..., 7:]
    x2[..., -7:] = x1[..., -1:]
    m = SmallStereoNet(32, level_px=1, volume_skip=2e3, refine=False, full_res_regression=full_res)
    m.features = _GroupUnitFeatures(m.features, m.groups)
    m.aggregation = _FixedScores(torch.zeros(1, 32, 8, 40))
    with torch.no_grad():
        d = m(x1, x2)[0, 0, 12:20, 48:128]
        m.volume_gain = None
        flat = m(x1, x2)[0, 0, 12:20, 48:128]
    assert torch.allclose(d, torch.full_like(d, 7.0), atol=0.05), (d.min(), d.max())
    assert torch.allclose(flat, torch.full_like(flat, 15.5), atol=0.05)


def test_full_resolution_regression_is_not_quantised():
    """The 1-px levels of ``full_res_regression``: scores peaked at 4-px level l give 4 l exactly;
    equal scores at levels l and l + 1 give the linear-interpolation optimum 4 l + 2."""
    m = SmallStereoNet(32, full_res_regression=True, refine=False)
    w = m.level_weights  # [4 (L - 1) + 1, L] = [29, 8]
    assert w.shape == (29, 8) and torch.allclose(w.sum(1), torch.ones(29))
    one = torch.full((1, 8, 1, 1), -30.0)
    one[0, 3] = 30.0
    fine = torch.einsum("kl,blhw->bkhw", w, one)
    assert soft_argmin(fine).item() == pytest.approx(12.0, abs=1e-3)
    two = torch.full((1, 8, 1, 1), -30.0)
    two[0, 3] = two[0, 4] = 30.0
    assert soft_argmin(torch.einsum("kl,blhw->bkhw", w, two)).item() == pytest.approx(14.0, abs=1e-3)
    x = torch.rand(1, 3, 24, 40) * 255
    assert m(x, x).shape == (1, 1, 24, 40)
    assert SmallStereoNet(32, refine="warp", full_res_regression=True)(x, x).shape == (1, 1, 24, 40)
    with pytest.raises(ValueError, match="refine"):
        SmallStereoNet(32, refine="warpp")


def test_sequence_loss_weights_and_mask():
    gt = torch.full((1, 1, 2, 2), 10.0)
    valid = torch.tensor([[[1.0, 1.0], [1.0, 0.0]]])
    p1, p2 = gt + 2.0, gt + 4.0  # smooth-L1 with beta 1: |e| - 0.5
    one = disparity_loss(p1, gt, valid, 64, "l1")
    assert one.item() == pytest.approx(2.0)
    seq = disparity_loss([p1, p2], gt, valid, 64, "l1", gamma=0.9)
    assert seq.item() == pytest.approx(0.9 * 2.0 + 4.0)
    assert disparity_loss(p1, gt, valid, 64, "smooth_l1").item() == pytest.approx(1.5)
    assert disparity_loss(p1, gt, valid, 8, "l1").item() == 0.0  # all GT >= max_disp: excluded


def test_batch_order_is_a_function_of_the_step():
    a = batch_indices(5, 3, 4, seed=1)
    assert a == batch_indices(5, 3, 4, seed=1) and len(a) == 3
    epoch0 = [i for s in range(4) for e, i in batch_indices(s, 1, 4, 0)]
    assert sorted(epoch0) == [0, 1, 2, 3]  # every item once per epoch


def _cfg(root, **kw):
    base = dict(dataset=(str(root),), split="train", input="ppn", crop_hw=(60, 96), batch=2, steps=40, lr=2e-3,
                ckpt_every=20, seed=0)
    return TrainConfig(**{**base, **kw})


def test_loss_falls(root, tmp_path):
    torch.set_num_threads(min(2, torch.get_num_threads()))
    res = train(_cfg(root), tmp_path / "run", progress=False)
    losses = [r["loss"] for r in read_log(tmp_path / "run" / LOG) if "loss" in r]
    assert len(losses) == 40 and np.isfinite(losses).all()
    first, last = np.mean(losses[:10]), np.mean(losses[-10:])
    assert last < 0.7 * first, (first, last)
    assert res.val is not None and np.isfinite(res.val["epe"])  # end-of-run validation on val


def test_checkpoint_round_trip_and_resume(root, tmp_path):
    cfg = _cfg(root, steps=4, ckpt_every=2, crop_hw=(32, 64))
    a = tmp_path / "a"
    train(cfg, a, progress=False)
    model, cfg_back, ck = load_model(a / FINAL)
    assert cfg_back == cfg and ck["step"] == 4
    assert set(ck) >= {"model", "optimizer", "scheduler", "step", "config"}
    for k, v in torch.load(a / CHECKPOINT, weights_only=False)["model"].items():
        assert torch.equal(model.state_dict()[k], v)
    with pytest.raises(ConfigError, match="--resume"):
        train(cfg, a, progress=False)
    # interrupted after step 2, resumed: the same weights as the uninterrupted run
    b = tmp_path / "b"
    part = train(cfg, b, progress=False, stop_after=2)
    assert part.steps == 2 and not (b / FINAL).exists()
    with pytest.raises(ConfigError, match="differs"):
        train(_cfg(root, steps=4, ckpt_every=2, crop_hw=(32, 64), lr=1e-3), b, resume=True, progress=False)
    train(cfg, b, resume=True, progress=False)
    sa = torch.load(a / FINAL, weights_only=False)["model"]
    sb = torch.load(b / FINAL, weights_only=False)["model"]
    for k in sa:
        torch.testing.assert_close(sa[k], sb[k], rtol=1e-5, atol=1e-6)
    log = read_log(b / LOG)
    steps = [r for r in log if "loss" in r]
    assert [r["step"] for r in steps] == [1, 2, 3, 4]
    assert all(set(r) == {"step", "loss", "lr", "seconds"} for r in steps)
    assert all(r["seconds"] >= 0 and r["lr"] > 0 for r in steps)
    assert [r["step"] for r in log if "val" in r] == [4] and "epe" in log[-1]["val"]


def test_cli_train(root, tmp_path, capsys):
    out = tmp_path / "cli"
    argv = ["train", "--dataset", str(root), "--out", str(out), "--input", "rgb", "--crop", "32", "64",
            "--batch", "1", "--steps", "2", "--no-progress"]
    assert main(argv) == 0
    assert "done: 2 steps" in capsys.readouterr().out
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["input"] == "rgb" and cfg["crop_hw"] == [32, 64] and cfg["model"] == "small"
    assert main(["train", "--out", str(out), "--resume", "--no-progress"]) == 0  # nothing left to do
    assert main(["train", "--dataset", str(root), "--out", str(tmp_path / "x"), "--model", "smal"]) == 2
