"""The stereo rig as data: two rectified pinhole cameras and a projector between them.

Frames: the *rig frame* is the left camera's, in metres, OpenCV convention (x right towards the
right camera, y down, z forward along the optical axis). All cameras are axis-aligned with it
(rectified rig), so camera ``i`` sits at ``(i * baseline_m, 0, 0)`` and the projector at
``(projector.x_offset_m, projector.y_offset_m, 0)``.

Pixel convention: pixel ``(u, v)`` has its centre at integer coordinates (OpenCV/Middlebury), so
a principal point "at the centre" is ``cx = (W - 1) / 2``. Mitsuba's film puts pixel centres at
``i + 0.5`` with the optical axis at ``W / 2``, which is the same point.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from synth.rig.config import RigConfig
from synth.rig.lens import ProjectorOpticsConfig


@dataclass(frozen=True)
class PinholeCamera:
    """A rendered camera: intrinsics in pixels at the render resolution, centre in the rig frame."""

    width_px: int
    height_px: int
    fx_px: float
    fy_px: float
    cx_px: float
    cy_px: float
    centre_m: tuple[float, float, float]
    pixel_pitch_um: float
    #: the lens focal length (mm) and the sensor's native pixel pitch (µm); a render pixel at
    #: ``rig.resolution_scale`` s is a bin of (1/s)² native pixels (``pixel_pitch_um`` = native / s)
    focal_length_mm: float = 12.0
    native_pixel_pitch_um: float = 5.86

    @property
    def K(self) -> np.ndarray:
        """3x3 intrinsic matrix (float64)."""
        return np.array([[self.fx_px, 0.0, self.cx_px], [0.0, self.fy_px, self.cy_px], [0.0, 0.0, 1.0]])

    @property
    def fov_x_deg(self) -> float:
        """Horizontal FOV between the outer pixel edges, as Mitsuba's ``perspective`` takes it."""
        return math.degrees(2.0 * math.atan(0.5 * self.width_px / self.fx_px))

    def project(self, points_m: np.ndarray) -> np.ndarray:
        """Rig-frame points [..., 3] -> pixel coordinates [..., 2] (u, v)."""
        p = np.asarray(points_m, dtype=np.float64) - np.asarray(self.centre_m)
        z = p[..., 2]
        return np.stack([self.fx_px * p[..., 0] / z + self.cx_px, self.fy_px * p[..., 1] / z + self.cy_px], -1)


@dataclass(frozen=True)
class Projector:
    """The rendered projector: resolution, field of view, centre in the rig frame, the primaries'
    average radiant powers at full drive (W), and its lens (None: an ideal pinhole)."""

    width_px: int
    height_px: int
    fov_x_deg: float
    centre_m: tuple[float, float, float]
    power_w: tuple[float, float, float]
    optics: ProjectorOpticsConfig | None = None
    #: (x, y) projector pixels from the image centre to the lens axis (whole pixels; the lens
    #: offset, :attr:`ProjectorOpticsConfig.lens_offset`): an image above the axis has y > 0
    axis_offset_px: tuple[int, int] = (0, 0)

    @property
    def fx_px(self) -> float:
        return 0.5 * self.width_px / math.tan(math.radians(self.fov_x_deg) / 2.0)

    @property
    def principal_point_px(self) -> tuple[float, float]:
        """(cx, cy): where the lens axis meets the image, projector pixel coordinates."""
        return ((self.width_px - 1) / 2.0 + self.axis_offset_px[0], (self.height_px - 1) / 2.0 + self.axis_offset_px[1])

    @property
    def canvas_px(self) -> tuple[int, int, int, int]:
        """(width, height, left, top) of the frustum centred on the lens axis that holds the image:
        the slide padded with dark pixels (``left``, ``top``: the image's first column and row in
        it). The renderer's projector is this symmetric frustum."""
        ox, oy = self.axis_offset_px
        w, h = self.width_px + 2 * abs(ox), self.height_px + 2 * abs(oy)
        return w, h, max(-2 * ox, 0), max(-2 * oy, 0)

    @property
    def canvas_fov_x_deg(self) -> float:
        """Horizontal field of view of :attr:`canvas_px` (the image's own without a lens offset)."""
        if self.canvas_px[0] == self.width_px:
            return self.fov_x_deg
        return math.degrees(2.0 * math.atan(0.5 * self.canvas_px[0] / self.fx_px))

    def relative_illumination(self) -> np.ndarray:
        """[H, W] float32: the lens's fall-off ``cos^n θ`` at each image pixel (θ of its ray from the
        lens axis, ``n = optics.falloff_exponent``; 1 everywhere for n = 0)."""
        n = 0.0 if self.optics is None else float(self.optics.falloff_exponent)
        cx, cy = self.principal_point_px
        u = np.arange(self.width_px, dtype=np.float64) - cx
        v = np.arange(self.height_px, dtype=np.float64) - cy
        f2 = self.fx_px**2
        cos2 = f2 / (f2 + u[None, :] ** 2 + v[:, None] ** 2)
        return (cos2 ** (0.5 * n)).astype(np.float32)

    def centre_relative_illumination(self) -> float:
        """The fall-off ``cos^n θ`` towards the image centre (1 without a lens offset)."""
        n = 0.0 if self.optics is None else float(self.optics.falloff_exponent)
        tx, ty = self.image_centre_tan()
        return float((1.0 / (1.0 + tx * tx + ty * ty)) ** (0.5 * n))

    def image_centre_tan(self) -> tuple[float, float]:
        """(x/z, y/z) of the ray through the image centre (0, 0 without a lens offset)."""
        cx, cy = self.principal_point_px
        return (((self.width_px - 1) / 2.0 - cx) / self.fx_px, ((self.height_px - 1) / 2.0 - cy) / self.fx_px)

    @property
    def image_plane_area_m2(self) -> float:
        """Area of the projected image on the plane z = 1 m in front of the projector."""
        w = 2.0 * math.tan(math.radians(self.fov_x_deg) / 2.0)
        return w * w * self.height_px / self.width_px

    def project(self, points_m: np.ndarray) -> np.ndarray:
        """Rig-frame points [..., 3] -> projector pixel coordinates (u, v), centres at integers."""
        p = np.asarray(points_m, dtype=np.float64) - np.asarray(self.centre_m)
        f = self.fx_px
        cx, cy = self.principal_point_px
        return np.stack([f * p[..., 0] / p[..., 2] + cx, f * p[..., 1] / p[..., 2] + cy], -1)


@dataclass(frozen=True)
class StereoRig:
    """The rig at render resolution: ``cameras[0]`` is the left (reference) camera."""

    cameras: tuple[PinholeCamera, PinholeCamera]
    projector: Projector
    baseline_m: float
    resolution_scale: float

    @property
    def left(self) -> PinholeCamera:
        return self.cameras[0]

    @property
    def right(self) -> PinholeCamera:
        return self.cameras[1]

    def depth_to_disparity(self, depth_m: np.ndarray) -> np.ndarray:
        """z-depth (m) -> disparity (px), d = fx·B/Z; +inf where depth is not finite or <= 0."""
        depth_m = np.asarray(depth_m)
        with np.errstate(divide="ignore", invalid="ignore"):
            d = self.left.fx_px * self.baseline_m / depth_m
        return np.where(np.isfinite(depth_m) & (depth_m > 0), d, np.inf).astype(np.float32)

    def disparity_range_px(self, z_min_m: float, z_max_m: float) -> tuple[float, float]:
        f = self.left.fx_px * self.baseline_m
        return f / z_max_m, f / z_min_m


def build_rig(cfg: RigConfig, projector_width_px: int, projector_height_px: int) -> StereoRig:
    """Turn the rig config into render-resolution cameras and the projector.

    The resolution scale keeps the sensor size, the lens and the field of view and changes the
    pixel count, as binning does: ``W' = round(W·s)``; the pixel pitch grows by ``W/W'`` and the
    focal length in pixels shrinks by ``W'/W``. A render pixel is a bin of native pixels: it
    collects the light of its whole area (the etendue of the light collection uses
    ``pixel_pitch_um``), and the lens blur, defocus and aberrations keep their physical size.
    """
    cam = cfg.camera
    w = max(8, int(round(cam.width_px * cfg.resolution_scale)))
    h = max(8, int(round(cam.height_px * cfg.resolution_scale)))
    s_x = w / cam.width_px
    fx_native = cam.focal_length_mm * 1e3 / cam.pixel_pitch_um
    fx = fx_native * s_x
    cams = tuple(
        PinholeCamera(
            width_px=w,
            height_px=h,
            fx_px=fx,
            fy_px=fx,
            cx_px=(w - 1) / 2.0,
            cy_px=(h - 1) / 2.0,
            centre_m=(i * cfg.baseline_m, 0.0, 0.0),
            pixel_pitch_um=cam.pixel_pitch_um / s_x,
            focal_length_mm=cam.focal_length_mm,
            native_pixel_pitch_um=cam.pixel_pitch_um,
        )
        for i in range(2)
    )
    p = cfg.projector
    x_off = cfg.baseline_m / 2.0 if p.x_offset_m is None else p.x_offset_m
    proj = Projector(
        width_px=projector_width_px,
        height_px=projector_height_px,
        fov_x_deg=math.degrees(p.fov_x_rad()),
        centre_m=(x_off, p.y_offset_m, 0.0),
        power_w=tuple(p.power_w),
        optics=p.optics,
        # the image above the axis (offset up, +) puts the axis below the image centre (+v)
        axis_offset_px=(-int(round(p.optics.lens_offset[1] * projector_width_px / 2.0)),
                        int(round(p.optics.lens_offset[0] * projector_height_px / 2.0))),
    )
    return StereoRig(cameras=cams, projector=proj, baseline_m=cfg.baseline_m, resolution_scale=cfg.resolution_scale)
