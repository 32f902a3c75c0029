"""Exact ground truth from the GT pass: z-depth, disparity, visibility masks and the check.

Everything here is geometry on arrays, plus ray casts against the already loaded Mitsuba scene
for visibility (shadow rays, ``scene.ray_test``). Depth is the z coordinate of the hit point in
the camera frame (computed from the ``position`` AOV), never the distance along the ray.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from synth.errors import GroundTruthError
from synth.rig.geometry import PinholeCamera, StereoRig


@dataclass(frozen=True)
class CameraGroundTruth:
    """Per-camera GT at render resolution. ``position_m``/``normal`` are in the rig frame."""

    position_m: np.ndarray  # float32 [H, W, 3]
    normal: np.ndarray  # float32 [H, W, 3], unit shading normals
    hit: np.ndarray  # bool [H, W]
    depth_m: np.ndarray  # float32 [H, W], z-depth, +inf where no surface
    disparity_px: np.ndarray  # float32 [H, W], fx·B/Z, +inf where no surface
    nonoccluded: np.ndarray  # bool [H, W]: the point is also seen by the other camera
    lit: np.ndarray  # bool [H, W]: inside the projector frustum and unshadowed


def pixel_grid(cam: PinholeCamera) -> tuple[np.ndarray, np.ndarray]:
    """Pixel-centre coordinates (u, v), float64 [H, W] each (centres at integers)."""
    v, u = np.mgrid[0 : cam.height_px, 0 : cam.width_px].astype(np.float64)
    return u, v


def position_to_depth(position_m: np.ndarray, hit: np.ndarray, cam: PinholeCamera) -> np.ndarray:
    """z-depth (m) in the camera frame from rig-frame hit points; +inf where ``hit`` is False.
    Rectified rig: every camera is axis-aligned with the rig frame."""
    z = position_m[..., 2].astype(np.float64) - cam.centre_m[2]
    return np.where(hit & (z > 0), z, np.inf).astype(np.float32)


def visible_from(scene, origin_m, points_m: np.ndarray, valid: np.ndarray, rel_eps: float = 1e-4, abs_eps_m: float = 1e-5) -> np.ndarray:
    """True where the segment origin -> point is free of geometry (the point itself excluded).

    ``points_m`` float [..., 3] in the rig frame; only ``valid`` entries are tested.
    """
    from synth.render.backend import mitsuba

    mi = mitsuba()
    flat = points_m.reshape(-1, 3).astype(np.float64)
    sel = np.flatnonzero(valid.ravel())
    out = np.zeros(flat.shape[0], dtype=bool)
    if sel.size == 0:
        return out.reshape(valid.shape)
    o = np.asarray(origin_m, dtype=np.float64)
    d = flat[sel] - o
    dist = np.linalg.norm(d, axis=1)
    d /= dist[:, None]
    maxt = dist * (1.0 - rel_eps) - abs_eps_m
    ray = mi.Ray3f(
        mi.Point3f(np.full(sel.size, o[0], np.float32), np.full(sel.size, o[1], np.float32), np.full(sel.size, o[2], np.float32)),
        mi.Vector3f(*(d[:, k].astype(np.float32) for k in range(3))),
    )
    ray.maxt = mi.Float(maxt.astype(np.float32))
    blocked = np.array(scene.ray_test(ray), dtype=bool)
    out[sel] = ~blocked & (maxt > 0)
    return out.reshape(valid.shape)


def in_image(uv: np.ndarray, width_px: int, height_px: int) -> np.ndarray:
    """Inside the image rectangle (pixel edges at -0.5 and W-0.5)."""
    u, v = uv[..., 0], uv[..., 1]
    return (u >= -0.5) & (u < width_px - 0.5) & (v >= -0.5) & (v < height_px - 0.5)


def facing(normal: np.ndarray, position_m: np.ndarray, origin_m) -> np.ndarray:
    return np.einsum("...k,...k->...", normal.astype(np.float64), np.asarray(origin_m) - position_m) > 0


def camera_ground_truth(scene, rig: StereoRig, index: int, position_m: np.ndarray, normal: np.ndarray, hit: np.ndarray) -> CameraGroundTruth:
    """Depth, disparity and masks of camera ``index`` (0 left, 1 right)."""
    cam, other = rig.cameras[index], rig.cameras[1 - index]
    depth = position_to_depth(position_m, hit, cam)
    disp = rig.depth_to_disparity(depth)
    p64 = position_m.astype(np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        uv_other = other.project(p64)
        in_other = hit & in_image(uv_other, other.width_px, other.height_px) & facing(normal, p64, other.centre_m)
    nonocc = visible_from(scene, other.centre_m, p64, in_other)
    proj = rig.projector
    with np.errstate(divide="ignore", invalid="ignore"):
        rel = p64 - np.asarray(proj.centre_m)
        uv_p = proj.project(p64)
        in_frustum = hit & (rel[..., 2] > 0) & in_image(uv_p, proj.width_px, proj.height_px) & facing(normal, p64, proj.centre_m)
    lit = visible_from(scene, proj.centre_m, p64, in_frustum)
    return CameraGroundTruth(position_m, normal, hit, depth, disp, nonocc, lit)


@dataclass(frozen=True)
class GroundTruthCheck:
    """Reprojection check of the left disparity (figures in pixels)."""

    max_error_px: float
    mean_error_px: float
    checked_pixels: int
    max_pixel_centre_error_px: float
    tolerance_px: float

    @property
    def passed(self) -> bool:
        return self.checked_pixels > 0 and max(self.max_error_px, self.max_pixel_centre_error_px) <= self.tolerance_px

    def as_dict(self) -> dict:
        return {
            "max_reprojection_error_px": self.max_error_px,
            "mean_reprojection_error_px": self.mean_error_px,
            "max_pixel_centre_error_px": self.max_pixel_centre_error_px,
            "checked_pixels": self.checked_pixels,
            "tolerance_px": self.tolerance_px,
            "passed": self.passed,
        }


def check_left_disparity(rig: StereoRig, gt_left: CameraGroundTruth, tolerance_px: float) -> GroundTruthCheck:
    """Reproject the left disparity into the right view.

    For every non-occluded left pixel (u, v) with disparity d, the 3-D point X (from the
    position AOV) must project into the right camera at (u − d, v), and into the left camera at
    the pixel centre (u, v) itself. The worst error over those pixels is the check figure.
    """
    left, right = rig.left, rig.right
    m = gt_left.nonoccluded & np.isfinite(gt_left.disparity_px)
    u, v = pixel_grid(left)
    x = gt_left.position_m.astype(np.float64)[m]
    uv_r = right.project(x)
    uv_l = left.project(x)
    d = gt_left.disparity_px.astype(np.float64)[m]
    err = np.maximum(np.abs(u[m] - d - uv_r[:, 0]), np.abs(v[m] - uv_r[:, 1]))
    err_c = np.maximum(np.abs(u[m] - uv_l[:, 0]), np.abs(v[m] - uv_l[:, 1]))
    n = int(m.sum())
    return GroundTruthCheck(
        max_error_px=float(err.max()) if n else float("nan"),
        mean_error_px=float(err.mean()) if n else float("nan"),
        checked_pixels=n,
        max_pixel_centre_error_px=float(err_c.max()) if n else float("nan"),
        tolerance_px=float(tolerance_px),
    )


def require_passed(check: GroundTruthCheck, what: str) -> None:
    if not check.passed:
        raise GroundTruthError(
            f"{what}: ground-truth check failed: max reprojection error {check.max_error_px:.3g} px, "
            f"pixel-centre error {check.max_pixel_centre_error_px:.3g} px over {check.checked_pixels} "
            f"non-occluded pixels (tolerance {check.tolerance_px} px); the sample is not written"
        )
