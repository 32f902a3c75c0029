"""Stereo networks for ``synth train``: a small CPU-trainable baseline and the model registry.

The model interface (what :mod:`synth.train.loop` calls, and what an IGEV / RAFT-Stereo wrapper
dropped into :data:`MODELS` must provide)::

    model = MODELS.get_method(name)(max_disp=..., **kwargs)   # an nn.Module
    out = model(img1, img2)

``img1``, ``img2``
    float32 [B, 3, H, W], values 0..255, exactly as :class:`~synth.train.dataset.SynthStereoDataset`
    returns them (RGB, or the PPN ``cos_sin_mod`` encoding); the model normalises them itself.
    H and W are any size: the model pads internally to its stride.
``out``
    float32 [B, 1, H, W] positive left disparity in px, **or** a list of such tensors, the
    iterative predictions of a RAFT / IGEV-style model, last = final. A list is trained with the
    sequence loss of :func:`synth.train.loop.disparity_loss` (weights γ^(N-1-i), γ = 0.9) and only
    its last element is evaluated. In ``eval()`` mode a model may return the final tensor only.

A factory takes ``max_disp`` (px at full resolution, the search range) plus its own keyword
arguments, which the checkpoint stores (``config["model_kwargs"]``) so :func:`load_model`
rebuilds it. To add IGEV: wrap ``IGEVStereo(args)`` so that it takes 0..255 images (it does,
and normalises inside), returns ``disp_preds`` (a list) in training and ``disp_up`` at test
time, then ``MODELS.add("igev", make_igev)``.

The small network (``"small"``, :class:`SmallStereoNet`), about 0.2 M parameters:

1. a shared feature extractor to 1/4 resolution (two stride-2 convs, residual blocks, C = 32);
2. a group-wise correlation cost volume (G = 4 groups) over D/4 disparity levels, 4 px apart;
   with ``level_px=1`` over D levels 1 px apart (:func:`phased_correlation_volume`: the right
   features also computed on the right image shifted by 1, 2 and 3 px, so that every level pairs
   features computed on the same sampling phase of the surface in both views);
3. cost aggregation (:data:`AGGREGATIONS`): by default a 2-D hourglass over the volume with the
   disparity levels as channels plus the left features (fast on a CPU); ``"3d"``: three 3x3x3
   conv layers (8 channels, one residual); with ``volume_skip`` the volume itself (mean over
   the groups, times a learned gain) is added to the scores;
4. soft-argmin over the levels, times their spacing, and bilinear upsampling to full resolution (each
   1/4-resolution sample at the pixel its convolutions centre it on, :func:`upsample_aligned`); with
   ``full_res_regression`` the scores are first interpolated to 1-px disparity levels (linearly
   along the disparity, bilinearly in the image, each 1/4-resolution sample at the pixel its
   convolutions centre it on: :func:`upsample_aligned`) and the soft-argmin runs at full resolution, as
   GwcNet / PSMNet regress from their upsampled volume: a peaked distribution over 4-px levels
   then no longer quantises the disparity to multiples of 4 px;
5. a 2-D refinement of the upsampled disparity guided by the left image (a residual); with
   ``refine="warp"`` the refinement also sees the right image warped by the current disparity and
   its difference to the left one (the photometric residual of iResNet / StereoDRNet), so it can
   correct the sub-pixel error that the 1/4-resolution volume leaves (soft-argmin over 4-px
   levels), not only smooth it.

Everything is pure PyTorch, without BatchNorm (GroupNorm instead), so CPU runs are deterministic
and a small batch trains stably.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from synth.registry import Registry

#: name -> factory(max_disp=..., **kwargs) -> nn.Module with the interface above.
MODELS: Registry[Callable[..., nn.Module]] = Registry("stereo model")


def normalise_images(img: torch.Tensor) -> torch.Tensor:
    """0..255 -> -1..1 (what RAFT-Stereo and IGEV do inside their forward)."""
    return img * (2.0 / 255.0) - 1.0


def _conv(cin: int, cout: int, stride: int = 1) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(cin, cout, 3, stride, 1, bias=False), nn.GroupNorm(4, cout), nn.LeakyReLU(0.1))


class _ResBlock(nn.Module):
    def __init__(self, c: int) -> None:
        super().__init__()
        self.a = _conv(c, c)
        self.b = nn.Sequential(nn.Conv2d(c, c, 3, 1, 1, bias=False), nn.GroupNorm(4, c))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return F.leaky_relu(x + self.b(self.a(x)), 0.1)


class FeatureExtractor(nn.Module):
    """[B, 3, H, W] (normalised) -> [B, C, H/4, W/4]."""

    def __init__(self, channels: int = 32) -> None:
        super().__init__()
        c = channels
        self.net = nn.Sequential(
            _conv(3, c // 2, 2), _conv(c // 2, c // 2), _conv(c // 2, c, 2), _ResBlock(c), _ResBlock(c),
            nn.Conv2d(c, c, 1),
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x)


def groupwise_correlation_volume(f1: torch.Tensor, f2: torch.Tensor, num_levels: int, groups: int) -> torch.Tensor:
    """Group-wise correlation (GwcNet): ``V[b, g, d, y, x] = <f1_g(x), f2_g(x - d)> / (C/G)``.

    Parameters
    ----------
    f1, f2
        [B, C, h, w] left and right features.
    num_levels
        Disparity levels d = 0..num_levels-1 (at the features' resolution).

    Returns
    -------
    [B, G, num_levels, h, w]; zero where ``x - d`` falls outside the right image.
    """
    # one level per feature column: the phased volume with a single phase (k px = k columns)
    return phased_correlation_volume(f1, {0: f2}, num_levels, 1, 1, groups)


def phased_correlation_volume(f1: torch.Tensor, f2: dict[int, torch.Tensor], num_levels: int, level_px: int,
                              stride: int, groups: int) -> torch.Tensor:
    """Group-wise correlation at a disparity step finer than the feature stride.

    ``V[b, g, k, y, i] = <f1_g(i), f2[p]_g(i - q)> / (C/G)`` with ``k level_px = q stride + p``:
    ``f2[p]`` holds the features of the right image shifted right by ``p`` px (its column i
    centred on right pixel ``stride i - p``), so level k pairs the left feature centred on pixel
    ``stride i`` with the right one centred on ``stride i - k level_px``, a disparity of exactly
    ``k level_px`` px on the same sampling phase of the image in both views. With stride-4
    features alone (:func:`groupwise_correlation_volume`) a disparity between two multiples of 4
    compares features whose receptive fields sit up to 2 px apart on the surface, which a
    texture of ~3 px cells decorrelates.

    Parameters
    ----------
    f1
        [B, C, h, w] left features.
    f2
        phase p (px, 0 <= p < stride) -> [B, C, h, w] features of the right image shifted by p.

    Returns
    -------
    [B, G, num_levels, h, w]; zero where ``i - q`` falls outside the right image.
    """
    b, c, h, w = f1.shape
    cg = c // groups
    a = f1.view(b, groups, cg, h, w)
    vol = f1.new_zeros(b, groups, num_levels, h, w)
    for k in range(num_levels):
        q, p = divmod(k * level_px, stride)
        r = f2[p].view(b, groups, cg, h, w)
        if q == 0:
            vol[:, :, k] = (a * r).mean(2)
        elif q < w:
            vol[:, :, k, :, q:] = (a[..., q:] * r[..., :-q]).mean(2)
    return vol


def soft_argmin(scores: torch.Tensor) -> torch.Tensor:
    """[B, D, h, w] matching scores (higher = more likely; the negated cost of GC-Net's
    soft-argmin) -> the expected level ``sum_d d * softmax(scores)_d``, [B, 1, h, w]."""
    prob = F.softmax(scores, dim=1)
    levels = torch.arange(scores.shape[1], dtype=scores.dtype, device=scores.device).view(1, -1, 1, 1)
    return (prob * levels).sum(1, keepdim=True)


class Aggregation2d(nn.Module):
    """2-D hourglass over disparity-as-channels: [B, G, D, h, w] volume + [B, C, h, w] left
    features -> [B, D, h, w] scores (one encoder-decoder level, a skip connection)."""

    def __init__(self, groups: int, levels: int, feat_channels: int, k: int = 32) -> None:
        super().__init__()
        self.inp = nn.Sequential(_conv(groups * levels + feat_channels, k), _conv(k, k))
        self.down = nn.Sequential(_conv(k, 2 * k, 2), _conv(2 * k, 2 * k))
        self.up = nn.ConvTranspose2d(2 * k, k, 4, 2, 1)
        self.out = nn.Sequential(_conv(k, k), nn.Conv2d(k, levels, 3, 1, 1))

    def forward(self, vol: torch.Tensor, feat: torch.Tensor) -> torch.Tensor:
        b, g, d, h, w = vol.shape
        a = self.inp(torch.cat([vol.reshape(b, g * d, h, w), feat], 1))
        a = F.leaky_relu(a + self.up(self.down(a)), 0.1)
        return self.out(a)


class Aggregation3d(nn.Module):
    """Light 3-D aggregation: three 3x3x3 conv layers (one residual) -> [B, D, h, w] scores.
    About 2x slower than :class:`Aggregation2d` on a CPU at the same size."""

    def __init__(self, groups: int, levels: int, feat_channels: int, k: int = 8) -> None:
        super().__init__()
        self.inp = nn.Sequential(nn.Conv3d(groups, k, 3, 1, 1), nn.LeakyReLU(0.1))
        self.mid = nn.Sequential(nn.Conv3d(k, k, 3, 1, 1), nn.LeakyReLU(0.1), nn.Conv3d(k, k, 3, 1, 1))
        self.out = nn.Conv3d(k, 1, 3, 1, 1)

    def forward(self, vol: torch.Tensor, feat: torch.Tensor) -> torch.Tensor:
        v = self.inp(vol)
        return self.out(F.leaky_relu(v + self.mid(v), 0.1))[:, 0]


def warp_right_to_left(img_r: torch.Tensor, disp: torch.Tensor) -> torch.Tensor:
    """The right image seen from the left view: ``out[..., y, x] = img_r[..., y, x - d(y, x)]``
    (bilinear, border-replicated), [B, C, H, W] for a [B, 1, H, W] disparity in px."""
    b, _, h, w = img_r.shape
    xs = torch.arange(w, dtype=disp.dtype, device=disp.device).view(1, 1, 1, w) - disp
    ys = torch.arange(h, dtype=disp.dtype, device=disp.device).view(1, 1, h, 1).expand_as(xs)
    grid = torch.stack([2.0 * xs / max(w - 1, 1) - 1.0, 2.0 * ys / max(h - 1, 1) - 1.0], dim=-1)[:, 0]
    return F.grid_sample(img_r, grid, mode="bilinear", padding_mode="border", align_corners=True)


def upsample_aligned(t: torch.Tensor, size: tuple[int, int], stride: int) -> torch.Tensor:
    """Bilinear upsampling of a stride-``stride`` map whose sample i sits at full-resolution pixel
    ``stride * i`` (what stride-2, 3x3, padding-1 convolutions give): pixel x takes the value at
    x / stride. ``F.interpolate(align_corners=False)`` would read it at x / stride - (stride - 1) /
    (2 stride), a shift of 1.5 px at stride 4, which puts every disparity gradient 1.5 px off."""
    b, _, h, w = t.shape
    hh, ww = size
    ys = torch.arange(hh, dtype=t.dtype, device=t.device) / stride
    xs = torch.arange(ww, dtype=t.dtype, device=t.device) / stride
    gy, gx = torch.meshgrid(2.0 * ys / max(h - 1, 1) - 1.0, 2.0 * xs / max(w - 1, 1) - 1.0, indexing="ij")
    grid = torch.stack([gx, gy], dim=-1)[None].expand(b, hh, ww, 2)
    return F.grid_sample(t, grid, mode="bilinear", padding_mode="border", align_corners=True)


class WarpRefinement(nn.Module):
    """Residual disparity refinement from [disparity / max_disp, left, warped right, left - warped
    right] (10 channels at full resolution): a 3x3 conv, dilated residual blocks (dilation 1, 2,
    4, 1) and a 3x3 conv to one channel, the correction in px."""

    def __init__(self, k: int = 24) -> None:
        super().__init__()
        self.inp = _conv(10, k)
        self.blocks = nn.ModuleList(nn.Sequential(nn.Conv2d(k, k, 3, 1, d, dilation=d, bias=False), nn.GroupNorm(4, k),
                                                  nn.LeakyReLU(0.1)) for d in (1, 2, 4, 1))
        self.out = nn.Conv2d(k, 1, 3, 1, 1)

    def forward(self, disp: torch.Tensor, x1: torch.Tensor, x2: torch.Tensor, max_disp: float) -> torch.Tensor:
        w2 = warp_right_to_left(x2, disp)
        a = self.inp(torch.cat([disp / max_disp, x1, w2, x1 - w2], 1))
        for blk in self.blocks:
            a = a + blk(a)
        return self.out(a)


class LocalCostRefinement(nn.Module):
    """Sub-pixel residual from a local cost volume at full resolution (the matching-cost
    refinement of HITNet / StereoNet's spirit): features of both images (three 3x3 convs, ``k``
    channels), the right features warped by the current disparity plus each offset δ in
    -radius..radius px, their correlations with the left features (2 radius + 1 channels), with the
    left image and the disparity -> a small conv -> scores over δ -> soft-argmin: the correction
    in px, a sub-pixel value from the costs around the estimate as a block matcher's parabola fit."""

    def __init__(self, k: int = 16, radius: int = 2) -> None:
        super().__init__()
        self.radius = int(radius)
        n = 2 * self.radius + 1
        self.feat = nn.Sequential(_conv(3, k), _conv(k, k), nn.Conv2d(k, k, 3, 1, 1))
        self.agg = nn.Sequential(_conv(n + 4, 32), _conv(32, 32), nn.Conv2d(32, n, 3, 1, 1))
        self.register_buffer("offsets", torch.arange(-self.radius, self.radius + 1, dtype=torch.float32).view(1, -1, 1, 1),
                             persistent=False)

    def forward(self, disp: torch.Tensor, x1: torch.Tensor, x2: torch.Tensor, max_disp: float) -> torch.Tensor:
        f1, f2 = self.feat(x1), self.feat(x2)
        corr = [(f1 * warp_right_to_left(f2, disp + float(d))).mean(1, keepdim=True)
                for d in range(-self.radius, self.radius + 1)]
        scores = self.agg(torch.cat([*corr, x1, disp / max_disp], 1))
        return (F.softmax(scores, dim=1) * self.offsets).sum(1, keepdim=True)


#: Cost aggregation of :class:`SmallStereoNet`: name -> class(groups, levels, feat_channels, k).
AGGREGATIONS: Registry[type[nn.Module]] = Registry("cost aggregation")
AGGREGATIONS.add("2d", Aggregation2d)
AGGREGATIONS.add("3d", Aggregation3d)


class SmallStereoNet(nn.Module):
    """The CPU baseline (see the module docstring).

    Parameters
    ----------
    max_disp
        Search range, px at full resolution (D; the volume has ceil(D/4) levels).
    channels
        Feature channels C at 1/4 resolution.
    groups
        Correlation groups G.
    aggregation
        A key of :data:`AGGREGATIONS` (``"2d"`` default, ``"3d"``).
    agg_channels
        Width of the aggregation (default 32 for 2-D, 8 for 3-D).
    refine
        ``True`` (or ``"image"``): the image-guided 2-D residual refinement at full resolution;
        ``"warp"``: :class:`WarpRefinement` (left image, warped right image and their
        difference); ``"local"``: :class:`LocalCostRefinement` (a local cost volume at full
        resolution around the estimate); ``False``: none.
    refine_channels
        Width of the ``"warp"`` refinement.
    full_res_regression
        Soft-argmin over 1-px levels at full resolution (see the module docstring, step 4).
    level_px
        Disparity step of the cost volume's levels, px: 4 (the feature stride: one level per
        1/4-resolution column, :func:`groupwise_correlation_volume`) or 1 or 2
        (:func:`phased_correlation_volume`: the right features are also computed on the right
        image shifted by 1, 2, 3 px, so level k compares the left feature at pixel 4 i with a
        right feature computed at exactly pixel 4 i - k px).
    volume_skip
        Non-zero: the volume's mean over the groups, times a learned gain initialised to this
        value, is added to the aggregation's scores, so the soft-argmin sees the matching cost
        of each level directly from the first step (the 2-D aggregation mixes all levels in its
        channels and must otherwise learn that level k of its input is level k of its output).
        0: no such path (and no parameter: older checkpoints load unchanged).
    """

    stride = 4

    def __init__(self, max_disp: int = 96, channels: int = 32, groups: int = 4, aggregation: str = "2d",
                 agg_channels: int | None = None, refine: bool | str = True, refine_channels: int = 24,
                 full_res_regression: bool = False, level_px: int = 4, volume_skip: float = 0.0) -> None:
        super().__init__()
        if max_disp < self.stride:
            raise ValueError(f"max_disp must be >= {self.stride}, got {max_disp}")
        if level_px not in (1, 2, 4):
            raise ValueError(f"level_px must be 1, 2 or 4 (a divisor of the stride 4), got {level_px!r}")
        self.max_disp = int(max_disp)
        self.level_px = int(level_px)
        self.levels = -(-self.max_disp // self.level_px)
        self.groups = groups
        self.features = FeatureExtractor(channels)
        agg = AGGREGATIONS.get_method(aggregation, key="model_kwargs.aggregation")
        k = agg_channels if agg_channels is not None else (32 if aggregation == "2d" else 8)
        self.aggregation = agg(groups, self.levels, channels, k)
        if refine not in (True, False, "image", "warp", "local"):
            raise ValueError(f"refine must be true, false, 'image', 'warp' or 'local', got {refine!r}")
        self.refine_kind = "image" if refine is True else refine
        self.full_res_regression = bool(full_res_regression)
        if self.full_res_regression:
            # linear interpolation along the disparity: level k (px) of the 1-px volume from
            # levels k // 4 and k // 4 + 1 of the 4-px one (k = 4l is level l exactly)
            n = self.level_px * (self.levels - 1) + 1
            w = torch.zeros(n, self.levels)
            for k in range(n):
                lo, f = divmod(k, self.level_px)
                w[k, lo] += 1.0 - f / self.level_px
                if f:
                    w[k, lo + 1] += f / self.level_px
            self.register_buffer("level_weights", w, persistent=False)
        self.volume_gain = nn.Parameter(torch.tensor(float(volume_skip))) if volume_skip else None
        self.refine: nn.Module | None = None
        if self.refine_kind == "image":
            self.refine = nn.Sequential(_conv(4, 16), _conv(16, 16), nn.Conv2d(16, 1, 3, 1, 1))
        elif self.refine_kind == "warp":
            self.refine = WarpRefinement(refine_channels)
        elif self.refine_kind == "local":
            self.refine = LocalCostRefinement(refine_channels)

    def cost_volume(self, x1: torch.Tensor, x2: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Normalised [B, 3, H, W] images (H, W multiples of the stride) -> the left features
        [B, C, H/4, W/4] and the volume [B, G, levels, H/4, W/4], level k = ``k level_px`` px."""
        if self.level_px == self.stride:
            f1, f2 = self.features(x1), self.features(x2)
            return f1, groupwise_correlation_volume(f1, f2, self.levels, self.groups)
        # the right features at every sub-stride phase the levels need, in one batch
        phases = sorted({(k * self.level_px) % self.stride for k in range(self.levels)})
        b = x1.shape[0]
        shifted = [F.pad(x2, (p, 0, 0, 0), mode="replicate")[..., :x2.shape[-1]] for p in phases]
        f = self.features(torch.cat([x1, *shifted], 0))
        f2 = {p: f[(i + 1) * b:(i + 2) * b] for i, p in enumerate(phases)}
        return f[:b], phased_correlation_volume(f[:b], f2, self.levels, self.level_px, self.stride, self.groups)

    def regress(self, scores: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
        """[B, L, h, w] scores over the 4-px levels -> [B, 1, H, W] disparity in px at full
        resolution ``size``; 1/4-resolution sample i sits at pixel 4 i in both branches
        (:func:`upsample_aligned`), so a disparity edge or slope is not moved."""
        if self.full_res_regression:
            fine = torch.einsum("kl,blhw->bkhw", self.level_weights, scores)
            return soft_argmin(upsample_aligned(fine, size, self.stride))
        return upsample_aligned(soft_argmin(scores) * self.level_px, size, self.stride)

    def forward(self, img1: torch.Tensor, img2: torch.Tensor) -> torch.Tensor:
        h, w = img1.shape[-2:]
        m = 2 * self.stride  # the 2-D hourglass halves 1/4 once more
        ph, pw = (-h) % m, (-w) % m
        x1, x2 = normalise_images(img1), normalise_images(img2)
        if ph or pw:  # pad right / bottom by replication; cropped off at the end
            x1 = F.pad(x1, (0, pw, 0, ph), mode="replicate")
            x2 = F.pad(x2, (0, pw, 0, ph), mode="replicate")
        f1, vol = self.cost_volume(x1, x2)
        scores = self.aggregation(vol, f1)  # [B, levels, h/4, w/4]
        if self.volume_gain is not None:
            scores = scores + self.volume_gain * vol.mean(1)
        disp = self.regress(scores, (x1.shape[-2], x1.shape[-1]))
        if self.refine_kind == "image":
            disp = disp + self.refine(torch.cat([disp / self.max_disp, x1], 1))
        elif self.refine_kind in ("warp", "local"):
            disp = disp + self.refine(disp, x1, x2, float(self.max_disp))
        return disp[..., :h, :w]


@MODELS.register("small")
def make_small(max_disp: int = 96, **kwargs: Any) -> nn.Module:
    return SmallStereoNet(max_disp=max_disp, **kwargs)


def count_parameters(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters() if p.requires_grad)


def final_prediction(out: torch.Tensor | list[torch.Tensor]) -> torch.Tensor:
    """The final [B, 1, H, W] disparity of a model output (the last of a list)."""
    return out[-1] if isinstance(out, (list, tuple)) else out
