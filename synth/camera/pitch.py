"""The sensor's native pixel pitch for a rig rendered at ``rig.resolution_scale < 1``.

At a resolution scale s a render pixel is a bin of about (1/s)² native pixels
(:func:`synth.rig.geometry.build_rig`). A user who wants 640x400 data from the 1920x1200 rig
downsamples the *real camera's output*: the colour filter array, the noise and the demosaic act
at the native pitch, and the user's area-downsampling averages their artefacts. With
``camera.sensor.mosaic_pitch: native`` (the default) the camera stage does the same:

1. the optical image (mean electron rate, at the render pitch) is brought to the native pitch
   (:func:`render_to_native`, a method of :data:`PITCH_UPSAMPLERS`); each native pixel's rate is
   the bin's per-native-pixel rate (the etendue is the native pixel's, so electrons, shot noise,
   dark noise and the full well are those of one native pixel);
2. crosstalk, the Bayer mosaic, the EMVA 1288 noise and the demosaic run on that native grid
   (the raw image ``raw*.png`` is the native sensor's mosaic);
3. the ISP's linear RGB is area-downsampled back to the render grid (:func:`native_to_render`,
   the mean of each bin, what ``cv2.resize(..., INTER_AREA)`` does for an integer factor) before
   the rectification and the tone curve.

The native grid is the render grid with each pixel split into ``b x b`` (:func:`native_factor`,
``b = round(render pitch / native pitch)``), so a bin is whole native pixels and the GT stays on
the render grid. ``mosaic_pitch: binned`` keeps the big-pixel sensor of earlier releases (one
Bayer pixel per render pixel, of the bin's area: a camera with (native / s) µm pixels).
"""

from __future__ import annotations

from collections.abc import Callable

import cv2
import numpy as np
import numpy.typing as npt

from synth.errors import ConfigError
from synth.registry import Registry

__all__ = ["PITCH_UPSAMPLERS", "native_factor", "native_to_render", "render_to_native"]

F32Array = npt.NDArray[np.float32]

#: back-projection steps of the interpolating upsamplers before their exact per-bin rescaling
_BACK_PROJECTIONS = 1


def native_factor(render_pitch_um: float, native_pitch_um: float) -> int:
    """Native pixels per render pixel along each axis, ``round(render / native)`` (>= 1).

    >>> native_factor(17.58, 5.86), native_factor(5.86, 5.86)
    (3, 1)
    """
    if not (render_pitch_um > 0 and native_pitch_um > 0):
        raise ConfigError(f"pixel pitches must be > 0, got render {render_pitch_um} µm, native {native_pitch_um} µm")
    return max(1, int(round(render_pitch_um / native_pitch_um)))


def native_to_render(image: np.ndarray, factor: int) -> np.ndarray:
    """Area-downsample [b·H, b·W, ...] -> [H, W, ...]: the mean of each b x b bin (float32).

    >>> native_to_render(np.arange(16, dtype=np.float32).reshape(4, 4), 2).tolist()
    [[2.5, 4.5], [10.5, 12.5]]
    """
    if factor == 1:
        return image
    h, w = image.shape[0] // factor, image.shape[1] // factor
    if (h * factor, w * factor) != image.shape[:2]:
        raise ConfigError(f"native_to_render: shape {image.shape[:2]} is not a multiple of the factor {factor}")
    a = np.ascontiguousarray(image, dtype=np.float32)
    return cv2.resize(a, (w, h), interpolation=cv2.INTER_AREA)


def _replicate(image: F32Array, factor: int) -> F32Array:
    """Every native pixel of a bin gets the bin's value (exactly bin-consistent)."""
    return np.repeat(np.repeat(image, factor, axis=0), factor, axis=1)


def _interpolating(flag: int) -> Callable[[F32Array, int], F32Array]:
    def up(image: F32Array, factor: int) -> F32Array:
        """OpenCV resize (pixel-centre aligned) clipped at 0, one back-projection step
        (``u += up(b - down(u))``), then each bin scaled to its render pixel's mean exactly (a bin
        whose interpolation vanished takes its render pixel's value): non-negative, and every bin
        mean is the render pixel."""
        h, w = image.shape[:2]
        size = (w * factor, h * factor)
        u = cv2.resize(image, size, interpolation=flag)
        np.maximum(u, 0.0, out=u)
        for _ in range(_BACK_PROJECTIONS):
            u += cv2.resize(image - native_to_render(u, factor), size, interpolation=flag)
            np.maximum(u, 0.0, out=u)
        mean = native_to_render(u, factor)
        empty = mean <= 0
        ratio = np.divide(image, mean, out=np.zeros_like(image), where=~empty)
        u *= _replicate(ratio, factor)
        if empty.any():
            u += _replicate(np.where(empty, image, 0.0).astype(np.float32), factor)
        return u

    return up


#: how the render-pitch optical image is brought to the native pitch: ``fn(image [H, W, 3]
#: float32, factor) -> [b·H, b·W, 3]`` whose b x b bin means are the input
PITCH_UPSAMPLERS: Registry[Callable[[F32Array, int], F32Array]] = Registry("native-pitch upsampler")
PITCH_UPSAMPLERS.add("replicate", _replicate)
PITCH_UPSAMPLERS.add("linear", _interpolating(cv2.INTER_LINEAR))
PITCH_UPSAMPLERS.add("cubic", _interpolating(cv2.INTER_CUBIC))


def render_to_native(image: np.ndarray, factor: int, method: str) -> F32Array:
    """The render-pitch image [H, W, 3] (a per-native-pixel quantity, e.g. e-/s of one native
    pixel) at the native pitch, [b·H, b·W, 3] float32, by ``method`` (:data:`PITCH_UPSAMPLERS`)."""
    fn = PITCH_UPSAMPLERS.get_method(method, key="camera.sensor.native_upsample")
    a = np.ascontiguousarray(image, dtype=np.float32)
    return a if factor == 1 else fn(a, factor)
