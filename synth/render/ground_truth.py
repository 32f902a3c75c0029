"""Exact ground truth from the GT pass: hit points, z-depth, disparity, visibility masks and the check.

Everything here is geometry on arrays, plus ray casts against the already loaded Mitsuba scene
for visibility (shadow rays, ``scene.ray_test``). The GT pass tells, per pixel, which triangle
the pixel-centre ray hit (``shape_index``, ``prim_index``); the hit point itself is then
reconstructed in float64 (:func:`surface_hits`): the pixel-centre ray of the pinhole model, exact
from the intrinsics, meets the plane of that triangle of the float64 world-space mesh the scene
was built from. Mitsuba's own ``position`` AOV interpolates the point in float32 and is off the
ray by up to ~1e-2 px at full resolution on long thin triangles at grazing incidence (measured:
0.0117 px at 1920x1200, and a disparity 0.02 px off), so it only serves the check. Depth is the z
coordinate of the hit point in the camera frame, never the distance along the ray.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from synth.errors import GroundTruthError
from synth.rig.geometry import PinholeCamera, StereoRig

#: The unit roundoff of float32, 2⁻²⁴: the relative rounding of each float32 operation by which
#: the renderer intersects a ray with a triangle and interpolates the hit point.
FLOAT32_UNIT_ROUNDOFF = 2.0**-24

#: How far the renderer's float32 hit point may stray from the exact one, in units of its
#: expected rounding error ``e`` (:attr:`SurfaceHits.rounding_px`), on a pixel where that exceeds
#: the GT tolerance (an ill-conditioned triangle). Measured with llvm_ad_spectral (Embree) at
#: 1920x1200 over both views of twelve scenes of the paper preset (seeds 5 (samples 0-2) and
#: 6-14, sample 0; 55 M pixels): at most 5.0 e on the ill-conditioned pixels (the container wall
#: that first failed, 0.0117 px), at most 9.1 e anywhere (well-shaped triangles at grazing
#: incidence, checked against the tolerance); slivers of aspect ratio > 30 stay under 0.1 e.
RENDERER_ERROR_FACTOR = 16.0

#: Hit pixels per chunk of :func:`surface_hits` (bounds its temporary arrays to ~100 MB).
_CHUNK = 1 << 18


@dataclass(frozen=True)
class SurfaceHits:
    """Where the pixel-centre rays of one camera meet the scene (rig frame, metres).

    ``position_m`` is the exact point, ``renderer_position_m`` Mitsuba's float32 one.
    ``rounding_px`` is ``e = u·fx·|d|·κ``, the renderer's expected float32 error of that point
    across the ray in pixels (:data:`FLOAT32_UNIT_ROUNDOFF` u, the ray direction d with
    d_z = 1, the hit triangle's aspect ratio κ = longest edge / shortest altitude, ≥ 2/√3): the
    rounding of a hit at distance R is u·R, a sliver triangle amplifies it by κ (its barycentric
    coordinates are that much more sensitive), and fx·|d|/R turns metres at distance R into
    pixels. +inf where the triangle has no usable plane (degenerate, or parallel to the ray): there
    ``position_m`` is the renderer's point. ``outside_triangle_px``: how far the exact point lies
    outside its triangle (0 inside): the step in the triangle's plane onto the nearest edge's
    line, its part across the ray, in pixels at the point's depth; +inf where the ray meets the
    plane behind the camera (that is not the triangle it hit)."""

    position_m: np.ndarray  # float64 [H, W, 3]; 0 where no hit
    hit: np.ndarray  # bool [H, W]
    renderer_position_m: np.ndarray  # float32 [H, W, 3]
    rounding_px: np.ndarray  # float32 [H, W]; 0 where no hit
    outside_triangle_px: np.ndarray  # float32 [H, W]
    shape_index: np.ndarray  # int32 [H, W]: index into the meshes, -1 where no hit
    prim_index: np.ndarray  # int32 [H, W]: the face of that mesh, -1 where no hit

    @property
    def degenerate(self) -> np.ndarray:
        """bool [H, W]: hits whose triangle gave no exact point."""
        return self.hit & ~np.isfinite(self.rounding_px)


@dataclass(frozen=True)
class CameraGroundTruth:
    """Per-camera GT at render resolution. ``position_m``/``normal`` are in the rig frame."""

    position_m: np.ndarray  # float64 [H, W, 3], the exact hit points (``hits.position_m``)
    normal: np.ndarray  # float32 [H, W, 3], unit shading normals
    hit: np.ndarray  # bool [H, W]
    depth_m: np.ndarray  # float32 [H, W], z-depth, +inf where no surface
    disparity_px: np.ndarray  # float32 [H, W], fx·B/Z, +inf where no surface
    nonoccluded: np.ndarray  # bool [H, W]: the point is also seen by the other camera
    lit: np.ndarray  # bool [H, W]: inside the projector frustum and unshadowed
    hits: SurfaceHits  # the reconstruction and the renderer's points, for the check


def pixel_grid(cam: PinholeCamera) -> tuple[np.ndarray, np.ndarray]:
    """Pixel-centre coordinates (u, v), float64 [H, W] each (centres at integers)."""
    v, u = np.mgrid[0 : cam.height_px, 0 : cam.width_px].astype(np.float64)
    return u, v


def pixel_rays(cam: PinholeCamera) -> np.ndarray:
    """Directions of the pixel-centre rays, float64 [H, W, 3], rig frame, scaled to d_z = 1 (so
    the ray parameter t of ``centre + t·d`` is the z-depth): ``((u − cx)/fx, (v − cy)/fy, 1)``."""
    u, v = pixel_grid(cam)
    return np.stack([(u - cam.cx_px) / cam.fx_px, (v - cam.cy_px) / cam.fy_px, np.ones_like(u)], axis=-1)


def surface_hits(cam: PinholeCamera, meshes, shape_index: np.ndarray, prim_index: np.ndarray, hit: np.ndarray,
                 renderer_position_m: np.ndarray) -> SurfaceHits:
    """The exact hit point of every pixel-centre ray of ``cam``: its intersection, in float64,
    with the plane of the triangle the renderer hit.

    Parameters
    ----------
    cam
        The camera (its pinhole intrinsics give the rays, :func:`pixel_rays`).
    meshes
        ``(vertices float64 [V, 3], faces int [F, 3], ...)`` per shape, rig frame
        (:func:`synth.render.compile.build_meshes`: the vertices the scene was built from).
    shape_index, prim_index
        int [H, W]: the index into ``meshes`` and the face of the hit triangle (the GT pass's
        ``shape_index``/``prim_index`` AOVs); ignored where ``hit`` is False.
    hit
        bool [H, W].
    renderer_position_m
        float32 [H, W, 3], the renderer's ``position`` AOV (kept for the check; used as the
        point only where the triangle is degenerate).
    """
    h, w = hit.shape
    sel = np.flatnonzero(hit.ravel())
    shape = shape_index.ravel()[sel].astype(np.int64)
    prim = prim_index.ravel()[sel].astype(np.int64)
    n_faces = np.array([len(m[1]) for m in meshes], dtype=np.int64)
    if np.any(shape < 0) or np.any(shape >= len(meshes)):
        raise GroundTruthError(f"the GT pass hit {int(((shape < 0) | (shape >= len(meshes))).sum())} pixels on "
                               f"no shape of the scene's {len(meshes)}")
    if np.any(prim < 0) or np.any(prim >= n_faces[shape]):
        raise GroundTruthError("the GT pass reports a triangle index outside its mesh")
    faces = _TriangleTable(meshes, cam.centre_m)
    tri = np.concatenate([[0], np.cumsum(n_faces)]).astype(np.int64)[shape] + prim
    o = np.asarray(cam.centre_m, dtype=np.float64)
    raw = np.ascontiguousarray(renderer_position_m, dtype=np.float32).reshape(-1, 3)
    pos = np.zeros((h * w, 3), np.float64)
    rounding = np.zeros(h * w, np.float32)
    outside = np.zeros(h * w, np.float32)
    for a in range(0, sel.size, _CHUNK):
        pix, f = sel[a : a + _CHUNK], tri[a : a + _CHUNK]
        d = _rays(cam, pix)
        with np.errstate(divide="ignore", invalid="ignore"):
            denom = np.einsum("ij,ij->i", faces.normal[f], d)
            t = faces.plane_offset[f] / denom  # where the ray meets the plane
            x = o + t[:, None] * d
            # signed in-plane distances to the three edges' lines (positive inside); outside, the
            # step back onto the nearest edge's line, seen from the camera (its part across the
            # ray: at grazing incidence a step along the plane is mostly along the ray)
            inner = np.einsum("ikj,ij->ik", faces.edge_normal[f], x) - faces.edge_offset[f]
            k = inner.argmin(axis=1)
            step = np.maximum(0.0, -inner[np.arange(k.size), k])[:, None] * faces.edge_normal[f, k]
            d_hat = d / np.linalg.norm(d, axis=1)[:, None]
            across = step - np.einsum("ij,ij->i", step, d_hat)[:, None] * d_hat
            out = np.linalg.norm(across, axis=1) * cam.fx_px / t
            e = FLOAT32_UNIT_ROUNDOFF * cam.fx_px * np.linalg.norm(d, axis=1) * faces.aspect[f]
        plane = np.isfinite(e) & (denom != 0)  # a triangle with a plane the ray crosses
        ok = plane & np.isfinite(t) & (t > 0) & np.isfinite(out)
        pos[pix] = np.where(ok[:, None], x, raw[pix])
        rounding[pix] = np.where(plane, e, np.inf)
        # crossing behind the camera: not the triangle the ray hit (infinitely outside it)
        outside[pix] = np.where(ok, out, np.where(plane, np.inf, 0.0))
    shape_out = np.full(h * w, -1, np.int32)
    prim_out = np.full(h * w, -1, np.int32)
    shape_out[sel], prim_out[sel] = shape, prim
    return SurfaceHits(pos.reshape(h, w, 3), hit, raw.reshape(h, w, 3), rounding.reshape(h, w), outside.reshape(h, w),
                       shape_out.reshape(h, w), prim_out.reshape(h, w))


def _rays(cam: PinholeCamera, pixels: np.ndarray) -> np.ndarray:
    """:func:`pixel_rays` of the flat pixel indices ``pixels`` (row-major), float64 [n, 3]."""
    v, u = np.divmod(pixels, cam.width_px)
    return np.stack([(u - cam.cx_px) / cam.fx_px, (v - cam.cy_px) / cam.fy_px, np.ones(u.shape)], axis=-1)


class _TriangleTable:
    """Per-face geometry of all meshes (faces numbered mesh after mesh), float64: the normal n
    (|n| = twice the area), ``n·(p0 − o)`` for the ray origin o, the in-plane unit normals of the
    edges (pointing inwards) with their offsets, and the aspect ratio κ = longest edge² / |n|
    (longest edge / shortest altitude). Degenerate faces get NaN (no usable plane)."""

    def __init__(self, meshes, origin_m) -> None:
        v_off = np.concatenate([[0], np.cumsum([len(m[0]) for m in meshes])]).astype(np.int64)
        verts = np.concatenate([np.asarray(m[0], dtype=np.float64) for m in meshes]) if meshes else np.zeros((0, 3))
        faces = (np.concatenate([np.asarray(m[1], dtype=np.int64).reshape(-1, 3) + v_off[k] for k, m in enumerate(meshes)])
                 if meshes else np.zeros((0, 3), np.int64))
        p = verts[faces]  # [F, 3 vertices, 3]
        edges = np.roll(p, -1, axis=1) - p  # edge k runs from vertex k to k+1
        n = np.cross(edges[:, 0], -edges[:, 2])  # (p1 - p0) x (p2 - p0)
        with np.errstate(divide="ignore", invalid="ignore"):
            area2 = np.linalg.norm(n, axis=1)
            n_hat = n / area2[:, None]
            length = np.linalg.norm(edges, axis=2)
            inward = np.cross(n_hat[:, None, :], edges) / length[..., None]
            self.normal = n
            self.plane_offset = np.einsum("ij,ij->i", n, p[:, 0] - np.asarray(origin_m, dtype=np.float64))
            self.edge_normal = inward  # [F, 3 edges, 3]
            self.edge_offset = np.einsum("ikj,ikj->ik", inward, p)
            self.aspect = np.where(area2 > 0, length.max(axis=1) ** 2 / area2, np.nan)


def position_to_depth(position_m: np.ndarray, hit: np.ndarray, cam: PinholeCamera) -> np.ndarray:
    """z-depth (m) in the camera frame from rig-frame hit points; +inf where ``hit`` is False.
    Rectified rig: every camera is axis-aligned with the rig frame. float64 (round it once,
    where it is stored: the disparity is computed from this, not from a rounded depth)."""
    z = position_m[..., 2].astype(np.float64) - cam.centre_m[2]
    return np.where(hit & (z > 0), z, np.inf)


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


def camera_ground_truth(scene, rig: StereoRig, index: int, hits: SurfaceHits, normal: np.ndarray) -> CameraGroundTruth:
    """Depth, disparity and masks of camera ``index`` (0 left, 1 right) from its exact hit points."""
    cam, other = rig.cameras[index], rig.cameras[1 - index]
    position_m, hit = hits.position_m, hits.hit
    depth64 = position_to_depth(position_m, hit, cam)
    depth = depth64.astype(np.float32)
    disp = rig.depth_to_disparity(depth64)  # d = fx·B/Z in float64, rounded once
    p64 = position_m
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
    return CameraGroundTruth(position_m, normal, hit, depth, disp, nonocc, lit, hits)


@dataclass(frozen=True)
class GroundTruthCheck:
    """What the GT check measured (figures in pixels; see :func:`check_left_disparity`)."""

    max_error_px: float  # right-view reprojection of the left disparity
    mean_error_px: float
    checked_pixels: int  # non-occluded left pixels with a disparity
    max_pixel_centre_error_px: float  # the exact points back through the left camera
    tolerance_px: float
    #: the renderer's points against the pixel-centre rays, over the hits of both cameras
    renderer_checked_pixels: int = 0
    renderer_max_error_px: float = float("nan")  # well-conditioned pixels (allowance = tolerance)
    ill_conditioned_pixels: int = 0  # hits whose allowance RENDERER_ERROR_FACTOR·e exceeds the tolerance
    degenerate_pixels: int = 0  # hits on a triangle without a usable plane (no exact point)
    renderer_max_error_ill_conditioned_px: float = float("nan")
    renderer_max_error_ratio: float = float("nan")  # max error / e over every hit (≤ RENDERER_ERROR_FACTOR)
    max_outside_triangle_px: float = float("nan")
    within_allowance: bool = False  # every hit's renderer error and triangle distance within its allowance

    @property
    def passed(self) -> bool:
        return (self.checked_pixels > 0 and self.renderer_checked_pixels > 0 and self.within_allowance
                and max(self.max_error_px, self.max_pixel_centre_error_px) <= self.tolerance_px)

    def as_dict(self) -> dict:
        return {
            "max_reprojection_error_px": self.max_error_px,
            "mean_reprojection_error_px": self.mean_error_px,
            "max_pixel_centre_error_px": self.max_pixel_centre_error_px,
            "checked_pixels": self.checked_pixels,
            "renderer_checked_pixels": self.renderer_checked_pixels,
            "renderer_max_error_px": _figure(self.renderer_max_error_px),
            "ill_conditioned_pixels": self.ill_conditioned_pixels,
            "degenerate_pixels": self.degenerate_pixels,
            "renderer_max_error_ill_conditioned_px": _figure(self.renderer_max_error_ill_conditioned_px),
            "renderer_max_error_ratio": _figure(self.renderer_max_error_ratio),
            "renderer_error_factor": RENDERER_ERROR_FACTOR,
            "max_outside_triangle_px": _figure(self.max_outside_triangle_px),
            "tolerance_px": self.tolerance_px,
            "passed": self.passed,
        }


def _max(a: np.ndarray) -> float:
    return float(a.max()) if a.size else float("nan")


def _figure(x: float) -> float | None:
    """A figure for meta.json: None where nothing was measured (no such pixel)."""
    return None if np.isnan(x) else x


def check_left_disparity(rig: StereoRig, gt_left: CameraGroundTruth, tolerance_px: float,
                         gt_right: CameraGroundTruth | None = None) -> GroundTruthCheck:
    """Check the GT of a sample against the camera model of ``rig``.

    * Reprojection: for every non-occluded left pixel (u, v) with disparity d, the exact 3-D
      point X must project into the right camera at (u − d, v), and into the left camera at the
      pixel centre (u, v) itself (a wrong disparity, baseline or intrinsics in the GT assembly).
    * The renderer: Mitsuba's own float32 hit point of every hit pixel of each camera given
      (``gt_left``, and ``gt_right`` when given) must project through that camera to the pixel
      centre, and the exact point must lie inside the triangle Mitsuba hit. Both within the
      pixel's allowance ``max(tolerance, RENDERER_ERROR_FACTOR·e)``: the tolerance, except on
      ill-conditioned triangles (sliver triangles, where the renderer's float32 error ``e``
      grows with the aspect ratio, :class:`SurfaceHits`), which are counted. A camera model that
      differs from what Mitsuba rendered (intrinsics off by 0.1 %: ~1 px at the image edge) or a
      wrong triangle fails here.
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

    well, ill, ratio, outside, bad = [], [], [], [], 0
    n_hit = n_ill = n_degenerate = 0
    for cam, gt in ((left, gt_left), (right, gt_right)):
        if gt is None:
            continue
        hits = gt.hits
        sel = hits.hit
        cu, cv = pixel_grid(cam)
        with np.errstate(divide="ignore", invalid="ignore"):
            uv = cam.project(hits.renderer_position_m.astype(np.float64)[sel])
        e_r = np.maximum(np.abs(cu[sel] - uv[:, 0]), np.abs(cv[sel] - uv[:, 1]))
        e_r = np.where(np.isfinite(e_r), e_r, np.inf)
        e = hits.rounding_px[sel]
        allowance = np.maximum(tolerance_px, RENDERER_ERROR_FACTOR * e)
        is_ill = allowance > tolerance_px
        out = hits.outside_triangle_px[sel]
        bad += int(np.count_nonzero((e_r > allowance) | (out > allowance)))
        well.append(e_r[~is_ill])
        ill.append(e_r[is_ill & np.isfinite(e)])
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio.append((e_r / e)[np.isfinite(e) & (e > 0)])
        outside.append(out)
        n_hit += int(sel.sum())
        n_ill += int(is_ill.sum())
        n_degenerate += int(np.count_nonzero(~np.isfinite(e)))
    cat = lambda parts: np.concatenate(parts) if parts else np.zeros(0)  # noqa: E731
    return GroundTruthCheck(
        max_error_px=float(err.max()) if n else float("nan"),
        mean_error_px=float(err.mean()) if n else float("nan"),
        checked_pixels=n,
        max_pixel_centre_error_px=float(err_c.max()) if n else float("nan"),
        tolerance_px=float(tolerance_px),
        renderer_checked_pixels=n_hit,
        renderer_max_error_px=_max(cat(well)),
        ill_conditioned_pixels=n_ill,
        degenerate_pixels=n_degenerate,
        renderer_max_error_ill_conditioned_px=_max(cat(ill)),
        renderer_max_error_ratio=_max(cat(ratio)),
        max_outside_triangle_px=_max(cat(outside)),
        within_allowance=n_hit > 0 and bad == 0,
    )


def require_passed(check: GroundTruthCheck, what: str) -> None:
    if not check.passed:
        raise GroundTruthError(
            f"{what}: ground-truth check failed (tolerance {check.tolerance_px} px): max reprojection error "
            f"{check.max_error_px:.3g} px, pixel-centre error {check.max_pixel_centre_error_px:.3g} px over "
            f"{check.checked_pixels} non-occluded pixels; renderer's points off the pixel-centre rays by "
            f"{check.renderer_max_error_px:.3g} px over {check.renderer_checked_pixels - check.ill_conditioned_pixels} "
            f"pixels, {check.renderer_max_error_ratio:.3g} times their float32 error (allowed "
            f"{RENDERER_ERROR_FACTOR:g}) on {check.ill_conditioned_pixels} ill-conditioned ones, exact points up to "
            f"{check.max_outside_triangle_px:.3g} px outside their triangles; the sample is not written"
        )
