"""Phase-safe stereo augmentations (numpy + OpenCV, no torch).

What is offered, and why nothing else:

* **random scale** (``scale_range``, log2 factors as RAFT-Stereo's ``--spatial_scale``; optional
  ``stretch_range`` for an extra x-only factor): images are resized bilinearly; the disparity is
  multiplied by the x-factor actually applied (``new_width / width``). ``+inf`` (no GT) is never
  interpolated into finite neighbours: invalid pixels are zeroed, the disparity and the validity
  mask are resized separately, and a pixel stays valid only where *all* its bilinear
  contributors were valid (and the nearest-resampled mask is valid); invalid pixels get disparity
  0 and valid 0.
* **random crop** (``crop_hw``): the same window in both images (no vertical jitter: the pair
  stays rectified).
* **stereo flip** (``flip_prob``): a horizontal flip is only correct as *swap + flip + right GT*:
  new left = flipped right image, new right = flipped left image, new disparity = flipped
  ``disp1`` (the right view's GT, with its own masks). RAFT-Stereo / IGEV's ``do_flip='h'`` swaps
  and flips the images but keeps the left disparity, which mislabels every pixel off a
  fronto-parallel plane; don't use it. A plain flip of both images would make disparities negative.
* **equal gain / offset** (``gain_range``, ``offset_range``; per image, left and right drawn
  independently): I -> ρ·I + a with the same ρ and a on R, G and B. PPN (the wrapped phase φ of
  the three-step model) is invariant to exactly this, so it simulates exposure and ambient
  changes without touching the code. Only for radiometric (``rgb``) input: a ``ppn`` image is a
  cos/sin/modulation *encoding* of φ, not a radiance, and a gain or offset would change cos φ and
  sin φ themselves (i.e. the phase). :class:`AugmentConfig` refuses it there.

Not offered, on purpose: hue jitter, saturation / desaturation, per-channel gains, colour-channel
swaps, gamma per channel, colour transfer. The pattern codes the projector column in the ratios
of R, G and B (paper eqs. 1-3); any colour augmentation changes φ and so destroys the code the
network must learn to read. (RAFT-Stereo and IGEV's ``FlowAugmentor`` always applies
``ColorJitter(hue=0.5/3.14, saturation=...)``; see the README for what that means for an export.)
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import cv2
import numpy as np

from synth.errors import ConfigError


@dataclass(frozen=True)
class AugmentConfig:
    """Augmentation parameters (all off by default).

    Attributes
    ----------
    crop_hw
        (height, width) of the random crop in px, or None for no crop.
    scale_range
        (min, max) of log2 of the isotropic scale factor, e.g. (-0.2, 0.4); None = no scaling.
        The scale is raised where needed so the scaled image still holds the crop.
    stretch_range
        (min, max) of log2 of an extra x-only factor (RAFT's stretch); None = isotropic only.
    flip_prob
        Probability of the stereo flip (swap + flip + right GT); needs the right view's GT.
    gain_range
        (min, max) of the per-image gain ρ applied equally to R, G, B (``rgb`` input only).
    offset_range
        (min, max) of the per-image offset a, in 0..255 units, equal on R, G, B (``rgb`` only).
    """

    crop_hw: tuple[int, int] | None = None
    scale_range: tuple[float, float] | None = None
    stretch_range: tuple[float, float] | None = None
    flip_prob: float = 0.0
    gain_range: tuple[float, float] | None = None
    offset_range: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        for name in ("scale_range", "stretch_range", "gain_range", "offset_range"):
            r = getattr(self, name)
            if r is not None and (len(r) != 2 or not r[0] <= r[1]):
                raise ConfigError(f"augment.{name}: expected (min, max) with min <= max, got {r!r}")
        if self.gain_range is not None and self.gain_range[0] <= 0:
            raise ConfigError(f"augment.gain_range: gains must be > 0, got {self.gain_range!r}")
        if not 0.0 <= self.flip_prob <= 1.0:
            raise ConfigError(f"augment.flip_prob: must lie in [0, 1], got {self.flip_prob!r}")
        if self.crop_hw is not None and (len(self.crop_hw) != 2 or min(self.crop_hw) < 1):
            raise ConfigError(f"augment.crop_hw: expected (height, width) >= 1, got {self.crop_hw!r}")

    @property
    def photometric(self) -> bool:
        return self.gain_range is not None or self.offset_range is not None

    def check_input(self, input_mode: str) -> None:
        """Refuse photometric jitter on phase-encoded input (see the module docstring)."""
        if self.photometric and input_mode != "rgb" and not input_mode.startswith("rgb"):
            raise ConfigError(
                f"augment.gain_range/offset_range: not allowed for input {input_mode!r}: a PPN image is a "
                "cos/sin/modulation encoding of the phase, not a radiometric image, so a gain or offset "
                "would change the phase it encodes (use it on 'rgb' input, where PPN is invariant to it)"
            )


@dataclass
class StereoSample:
    """One training pair in the augmentor's working form.

    ``left``/``right``: float32 [H, W, 3], 0..255; ``disp``: float32 [H, W] (+inf or any value
    where ``valid`` is False); ``valid``: bool [H, W]. ``disp_right``/``valid_right``: the right
    view's GT (only needed for the stereo flip)."""

    left: np.ndarray
    right: np.ndarray
    disp: np.ndarray
    valid: np.ndarray
    disp_right: np.ndarray | None = None
    valid_right: np.ndarray | None = None


def stereo_flip(s: StereoSample) -> StereoSample:
    """Swap + horizontal flip with the right view's GT: disparity stays positive and correct.

    A left pixel x_l = x_r + d1 of the right view maps to x' = W - 1 - x, so in the flipped,
    swapped pair x'_left - x'_right = x_l - x_r = d1.
    """
    if s.disp_right is None or s.valid_right is None:
        raise ConfigError("augment.flip_prob: the stereo flip needs the right view's GT (disp1.pfm and its masks)")
    def f(a):
        return np.ascontiguousarray(a[:, ::-1])
    return StereoSample(f(s.right), f(s.left), f(s.disp_right), f(s.valid_right), f(s.disp), f(s.valid))


def resize_disparity(disp: np.ndarray, valid: np.ndarray, size_wh: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Resize a disparity map to ``size_wh`` = (W', H') without spreading invalid values.

    Returns (disp', valid'): disp' is scaled by the x-factor W'/W and 0 where valid' is False.
    """
    w0 = disp.shape[1]
    v = valid & np.isfinite(disp)
    d0 = np.where(v, disp, 0.0).astype(np.float32)
    num = cv2.resize(d0, size_wh, interpolation=cv2.INTER_LINEAR)
    den = cv2.resize(v.astype(np.float32), size_wh, interpolation=cv2.INTER_LINEAR)
    near = cv2.resize(v.astype(np.uint8), size_wh, interpolation=cv2.INTER_NEAREST) > 0
    # den == 1 <=> every bilinear contributor was valid (weights sum to one)
    out_valid = near & (den > 1.0 - 1e-4)
    out = np.zeros_like(num)
    out[out_valid] = num[out_valid] / den[out_valid] * np.float32(size_wh[0] / w0)
    return out, out_valid


def rescale(s: StereoSample, size_wh: tuple[int, int]) -> StereoSample:
    """Resize the pair (bilinear) and its GT (see :func:`resize_disparity`) to (W', H')."""
    def im(a):
        return cv2.resize(a, size_wh, interpolation=cv2.INTER_LINEAR)
    d, v = resize_disparity(s.disp, s.valid, size_wh)
    dr = vr = None
    if s.disp_right is not None and s.valid_right is not None:
        dr, vr = resize_disparity(s.disp_right, s.valid_right, size_wh)
    return StereoSample(im(s.left), im(s.right), d, v, dr, vr)


def crop(s: StereoSample, y0: int, x0: int, h: int, w: int) -> StereoSample:
    """The same window of both images and the GT."""
    def c(a):
        return None if a is None else np.ascontiguousarray(a[y0:y0 + h, x0:x0 + w])
    return StereoSample(c(s.left), c(s.right), c(s.disp), c(s.valid), c(s.disp_right), c(s.valid_right))


def augment(s: StereoSample, cfg: AugmentConfig, rng: np.random.Generator) -> StereoSample:
    """Apply ``cfg`` in the order flip -> scale -> crop -> gain/offset, drawing from ``rng``.
    Returns a new :class:`StereoSample`; the input's arrays are not modified."""
    s = replace(s)
    if cfg.flip_prob > 0 and rng.random() < cfg.flip_prob:
        s = stereo_flip(s)
    h, w = s.disp.shape
    if cfg.scale_range is not None or cfg.stretch_range is not None:
        lo, hi = cfg.scale_range or (0.0, 0.0)
        sy = 2.0 ** rng.uniform(lo, hi)
        sx = sy * (2.0 ** rng.uniform(*cfg.stretch_range) if cfg.stretch_range else 1.0)
        if cfg.crop_hw is not None:  # keep the crop inside the scaled image
            sy = max(sy, cfg.crop_hw[0] / h)
            sx = max(sx, cfg.crop_hw[1] / w)
        size = (max(1, round(w * sx)), max(1, round(h * sy)))
        if cfg.crop_hw is not None:
            size = (max(size[0], cfg.crop_hw[1]), max(size[1], cfg.crop_hw[0]))
        if size != (w, h):
            s = rescale(s, size)
    if cfg.crop_hw is not None:
        ch, cw = cfg.crop_hw
        h, w = s.disp.shape
        if ch > h or cw > w:
            raise ConfigError(f"augment.crop_hw: crop {ch}x{cw} is larger than the image {h}x{w}")
        s = crop(s, rng.integers(0, h - ch + 1).item(), rng.integers(0, w - cw + 1).item(), ch, cw)
    if cfg.photometric:
        g0, g1 = cfg.gain_range or (1.0, 1.0)
        a0, a1 = cfg.offset_range or (0.0, 0.0)
        s.left = np.clip(s.left * np.float32(rng.uniform(g0, g1)) + np.float32(rng.uniform(a0, a1)), 0, 255)
        s.right = np.clip(s.right * np.float32(rng.uniform(g0, g1)) + np.float32(rng.uniform(a0, a1)), 0, 255)
    s.disp = np.where(s.valid, s.disp, 0.0).astype(np.float32)
    return s
