"""Exact GT on sliver triangles at full-resolution sampling, against an independent float64
ray-triangle intersection (Möller-Trumbore, written here), and the GT check's power to catch a
wrong camera model or a wrong triangle.

Two real renders, the GT pass only (``render_sample(..., passes=())``):

* ``paper_cup``: the paper preset's rig (1920x1200, fx = 2047.8 px) and the three shapes of
  ``generate --config paper --seed 5`` sample 0 that its failing pixel needs (wall, floor and the
  container object_03, copied here so that the scene sampler can change without moving them).
  Mitsuba's float32 hit point at pixel (u, v) = (1067, 399) lies 0.0117 px off the pixel-centre
  ray (the wall of the cup seen at 89.7° incidence, a triangle of 109 x 5.8 mm): the GT built
  from that point failed its 0.01 px check, every time.
* ``slivers``: a 192x120 window of the paper camera (full-resolution fx) on a 256-section
  cylinder (side triangles 300 x 0.5 mm, aspect ratio 610, grazing at the silhouettes) and a
  superquadric with sliver fans at its poles, in front of a wall.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from synth.config import load_config
from synth.pipeline import GenerationContext
from synth.render.compile import build_meshes
from synth.render.ground_truth import check_left_disparity, position_to_depth, require_passed, surface_hits
from synth.render.passes import render_sample
from synth.rig.config import RigConfig
from synth.rig.geometry import build_rig
from synth.scene.analytic import plane_scene
from synth.scene.spec import AmbientSpec, MaterialSpec, SceneSpec, ShapeSpec, SpectrumSpec

pytestmark = pytest.mark.render

TOL_PX = 0.01  # render.gt_tolerance_px's default
MATTE = MaterialSpec(kind="diffuse", reflectance=SpectrumSpec.flat(0.5), label="flat:0.5")


def moller_trumbore(o: np.ndarray, d: np.ndarray, tri: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Ray o + t·d against triangles, float64, broadcasting ``d [..., 3]`` with ``tri [..., 3, 3]``:
    ``(t, b1, b2)`` (NaN where the ray is parallel to the plane)."""
    p0, p1, p2 = tri[..., 0, :], tri[..., 1, :], tri[..., 2, :]
    e1, e2 = p1 - p0, p2 - p0
    pvec = np.cross(d, e2)
    det = np.sum(e1 * pvec, axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = np.where(det != 0, 1.0 / det, np.nan)
        tvec = o - p0
        b1 = np.sum(tvec * pvec, axis=-1) * inv
        qvec = np.cross(tvec, e1)
        b2 = np.sum(d * qvec, axis=-1) * inv
        t = np.sum(e2 * qvec, axis=-1) * inv
    return t, b1, b2


def pixel_directions(cam) -> np.ndarray:
    """[H, W, 3] through the pixel centres (centres at integers), d_z = 1."""
    v, u = np.mgrid[0 : cam.height_px, 0 : cam.width_px].astype(np.float64)
    return np.stack([(u - cam.cx_px) / cam.fx_px, (v - cam.cy_px) / cam.fy_px, np.ones_like(u)], -1)


def closest_hits(o, dirs: np.ndarray, meshes) -> np.ndarray:
    """Brute force: the smallest t > 0 over every triangle of every mesh (+inf: no hit), [N]."""
    tris = np.concatenate([np.asarray(m[0], np.float64)[np.asarray(m[1])] for m in meshes])
    best = np.full(len(dirs), np.inf)
    for a in range(0, len(dirs), 64):
        d = dirs[a : a + 64, None, :]
        t, b1, b2 = moller_trumbore(o, d, tris[None])
        inside = (b1 >= 0) & (b2 >= 0) & (b1 + b2 <= 1) & (t > 0)
        best[a : a + 64] = np.where(inside, t, np.inf).min(axis=1)
    return best


def renderer_error_px(cam, g) -> np.ndarray:
    """How far Mitsuba's own float32 point lies from the pixel centre, through ``cam`` [H, W]."""
    uv = cam.project(g.hits.renderer_position_m.astype(np.float64))
    v, u = np.mgrid[0 : cam.height_px, 0 : cam.width_px]
    return np.where(g.hit, np.maximum(np.abs(uv[..., 0] - u), np.abs(uv[..., 1] - v)), 0.0)


def assert_depth_is_the_reference(rig, gts, spec) -> None:
    """Every hit: the z-depth and disparity are the float32 roundings of the reference t on the
    triangle Mitsuba hit (and t lies inside it), the point is o + t·d to 1e-12 m."""
    meshes = build_meshes(spec)
    for i, g in enumerate(gts):
        cam = rig.cameras[i]
        o = np.asarray(cam.centre_m)
        d = pixel_directions(cam)[g.hit]
        sid, pid = g.hits.shape_index[g.hit], g.hits.prim_index[g.hit]
        tri = np.stack([np.asarray(meshes[k][0])[np.asarray(meshes[k][1])[p]] for k, p in zip(sid, pid)]) \
            if len(sid) < 50_000 else _gather(meshes, sid, pid)
        t, b1, b2 = moller_trumbore(o, d, tri)
        assert np.all(np.isfinite(t))
        # inside its triangle up to float32's call at the edges (measured: 6e-5 at most)
        assert min(b1.min(), b2.min(), (1 - b1 - b2).min()) > -1e-3
        np.testing.assert_allclose(g.position_m[g.hit], o + t[:, None] * d, rtol=0, atol=1e-12)
        assert np.array_equal(g.depth_m[g.hit], t.astype(np.float32))
        d_ref = cam.fx_px * rig.baseline_m / t
        # rounded once from float64: within half a float32 ulp (plus float64 noise)
        ulp = np.spacing(d_ref.astype(np.float32)).astype(np.float64)
        assert np.all(np.abs(g.disparity_px[g.hit].astype(np.float64) - d_ref) <= 0.5 * ulp * (1 + 1e-9))


def _gather(meshes, sid, pid) -> np.ndarray:
    out = np.empty((len(sid), 3, 3))
    for k in np.unique(sid):
        sel = sid == k
        out[sel] = np.asarray(meshes[k][0])[np.asarray(meshes[k][1])[pid[sel]]]
    return out


# ---------------------------------------------------------------------------------------------
# the paper preset's failing pixel
# ---------------------------------------------------------------------------------------------

PAPER_CUP_SHAPES = [  # generate --config paper --seed 5, sample 0 (synth b182651), materials matte
    ("wall", "rectangle", {"width_m": 2.189767, "height_m": 1.234542},
     [[1.0, 0.0, 0.0, 0.0825], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 1.6205590855668666], [0.0, 0.0, 0.0, 1.0]]),
    ("floor", "rectangle", {"width_m": 2.189767, "height_m": 1.370559},
     [[1.0, 0.0, 0.0, 0.0825], [0.0, 0.0, 1.0, 0.34181119548782424], [0.0, -1.0, 0.0, 0.9352795427834333],
      [0.0, 0.0, 0.0, 1.0]]),
    ("object_03", "container", {"radius_m": 0.053503, "height_m": 0.108488, "taper": 0.824685, "wall_m": 0.003447,
                                "sections": 48},
     [[-0.14720012615171907, -0.2731673948108507, 0.9506375214944814, 0.022570907237467006],
      [-0.6138278709882538, 0.7788682335860588, 0.12876187133060815, -0.020555784150384268],
      [-0.775594912089388, -0.5645740421971109, -0.28232726261958674, 0.6904725363466462], [0.0, 0.0, 0.0, 1.0]]),
]


@pytest.fixture(scope="module")
def paper_cup():
    cfg = load_config("paper", [])
    ctx = GenerationContext.build(cfg)
    spec = SceneSpec(seed=0, shapes=[ShapeSpec(name=n, kind=k, params=p, to_world=m, material=MATTE,
                                               role="background" if k == "rectangle" else "object")
                                     for n, k, p, m in PAPER_CUP_SHAPES],
                     ambient=AmbientSpec(illuminant="D65", radiance_w_m2_sr_nm=0.0))
    r = render_sample(spec, ctx.rig, ctx.projector_image, ctx.spectra, cfg.render, 0, passes=())
    return ctx.rig, spec, r.gt


def test_paper_sliver_pixel_is_exact_and_passes(paper_cup):
    rig, spec, gts = paper_cup
    err = renderer_error_px(rig.left, gts[0])
    # the defect: Mitsuba's point is off its pixel-centre ray near the tolerance at a sliver seen at
    # grazing incidence. Which of the sliver's triangles the ray hits depends on the BVH Mitsuba
    # builds, so where and how far varies between runs (measured: 0.0117 px at (v, u) = (399, 1067);
    # 0.0081 px at (419, 1169) in another run); the GT is exact either way
    worst = np.unravel_index(np.nanargmax(err), err.shape)
    assert err[worst] > 0.5 * TOL_PX
    check = check_left_disparity(rig, gts[0], TOL_PX, gts[1])
    print(check.as_dict(), "worst renderer pixel", worst, err[worst])
    require_passed(check, "paper cup")
    # ill-conditioned pixels are checked against their float32 error, not the tolerance; the
    # well-conditioned pixels meet the tolerance with room (measured: 1.1e-3 px; 225614
    # ill-conditioned pixels of 4608000)
    assert 0 < check.ill_conditioned_pixels < 0.1 * check.renderer_checked_pixels
    assert check.renderer_max_error_px < 0.3 * TOL_PX
    assert check.max_error_px < 1e-4  # float32 rounding of d (measured 3.1e-5 px)
    assert_depth_is_the_reference(rig, gts, spec)


def test_paper_sliver_pixel_against_brute_force(paper_cup):
    """Around the failing pixel, the closest hit over every triangle of the scene (no use of
    Mitsuba's triangle index) gives the GT depth."""
    rig, spec, gts = paper_cup
    cam, g = rig.left, gts[0]
    win = (slice(399 - 16, 399 + 16), slice(1067 - 16, 1067 + 16))
    d = pixel_directions(cam)[win].reshape(-1, 3)
    t = closest_hits(np.asarray(cam.centre_m), d, build_meshes(spec))
    depth = g.depth_m[win].ravel()
    assert np.isfinite(t).all() and np.array_equal(depth, t.astype(np.float32))


# ---------------------------------------------------------------------------------------------
# sliver meshes at full-resolution sampling
# ---------------------------------------------------------------------------------------------

SLIVER_BASELINE_M = 0.02  # the right camera sees the objects too


@pytest.fixture(scope="module")
def slivers(spectral_inputs):
    rig = build_rig(RigConfig(camera={"width_px": 192, "height_px": 120}, resolution_scale=1.0,
                              baseline_m=SLIVER_BASELINE_M), 1280, 720)
    b = SLIVER_BASELINE_M
    up = math.radians(90.0)
    cylinder = ShapeSpec(name="cylinder", kind="cylinder", params={"radius_m": 0.02, "height_m": 0.3, "sections": 256},
                         to_world=[[1, 0, 0, b / 2], [0, math.cos(up), -math.sin(up), 0.0],
                                   [0, math.sin(up), math.cos(up), 0.7], [0, 0, 0, 1]], material=MATTE, role="object")
    blob = ShapeSpec(name="superquadric", kind="superquadric",
                     params={"extents_m": [0.008, 0.008, 0.012], "e1": 1.9, "e2": 1.0, "rings": 12, "sections": 96},
                     to_world=[[0.8, 0.6, 0, b / 2 - 0.012], [0, 0, -1, 0.008], [-0.6, 0.8, 0, 0.65], [0, 0, 0, 1]],
                     material=MATTE, role="object")
    base = plane_scene(1.0, baseline_m=b, ambient_radiance_w_m2_sr_nm=0.0)
    spec = base.model_copy(update={"shapes": [*base.shapes, cylinder, blob]})
    from synth.render.config import RenderConfig

    r = render_sample(spec, rig, np.ones((720, 1280, 3), np.float32), spectral_inputs, RenderConfig(), 0, passes=())
    return rig, spec, r.gt


def test_sliver_meshes_pass_with_exact_depth(slivers):
    rig, spec, gts = slivers
    kinds = [spec.shapes[k].kind for k in np.unique(gts[0].hits.shape_index[gts[0].hit])]
    assert kinds == ["rectangle", "cylinder", "superquadric"]
    check = check_left_disparity(rig, gts[0], TOL_PX, gts[1])
    print(check.as_dict())
    require_passed(check, "slivers")
    # aspect ratios up to 610 make ill-conditioned pixels even at this fx (measured: 27123 of
    # 46080, none off by more than 2.3e-4 px)
    assert check.ill_conditioned_pixels > 1000
    assert_depth_is_the_reference(rig, gts, spec)


def test_sliver_meshes_against_brute_force(slivers):
    """Every 3rd pixel of each camera: the closest hit over all triangles gives the GT depth,
    except where the ray passes within 1e-7 m of an edge on a silhouette (float32 and float64 may
    then disagree on which surface it hits; measured: none)."""
    rig, spec, gts = slivers
    meshes = build_meshes(spec)
    for i, g in enumerate(gts):
        cam = rig.cameras[i]
        d = pixel_directions(cam)[::3, ::3].reshape(-1, 3)
        t = closest_hits(np.asarray(cam.centre_m), d, meshes)
        depth = g.depth_m[::3, ::3].ravel()
        same = depth == t.astype(np.float32)
        assert same.mean() == 1.0, f"camera {i}: {int((~same).sum())} of {same.size} pixels differ"


@pytest.mark.parametrize("what", ["fx", "cx", "baseline"])
def test_check_catches_a_wrong_camera_model(slivers, what):
    """The check's rig off by 0.1 % (fx, cx) or 0.1 % of the baseline: Mitsuba's points no longer
    project to the pixel centres or the disparity no longer lands on the right view's match."""
    rig, _, gts = slivers
    assert check_left_disparity(rig, gts[0], TOL_PX, gts[1]).passed

    def off(cam):
        if what == "fx":
            return dataclasses.replace(cam, fx_px=cam.fx_px * 1.001, fy_px=cam.fy_px * 1.001)
        if what == "cx":
            return dataclasses.replace(cam, cx_px=cam.cx_px * 1.001)
        return cam

    wrong = dataclasses.replace(rig, cameras=tuple(off(c) for c in rig.cameras))
    if what == "baseline":
        right = rig.right
        wrong = dataclasses.replace(rig, baseline_m=rig.baseline_m * 1.001, cameras=(
            rig.left, dataclasses.replace(right, centre_m=(right.centre_m[0] * 1.001, *right.centre_m[1:]))))
    check = check_left_disparity(wrong, gts[0], TOL_PX, gts[1])
    print(what, check.as_dict())
    assert not check.passed
    # the size of the mistake: 0.001·96 px at the image edge for fx, 0.001·95.5 px for cx,
    # 0.001·d (d = fx·B/Z ≈ 41 px on the wall) for the baseline
    worst = max(check.max_error_px, check.max_pixel_centre_error_px, check.renderer_max_error_px)
    assert worst > 0.03


def assembled(rig, meshes, gts, prim_index=None):
    """The GT of each camera assembled anew from the GT pass's triangles for ``rig`` (the hits,
    depth and disparity; the masks as rendered): self-consistent whatever ``rig`` is."""
    out = []
    for i, (cam, g) in enumerate(zip(rig.cameras, gts)):
        prim = g.hits.prim_index if prim_index is None or i else prim_index
        hits = surface_hits(cam, meshes, g.hits.shape_index, prim, g.hit, g.hits.renderer_position_m)
        depth = position_to_depth(hits.position_m, g.hit, cam)
        out.append(dataclasses.replace(g, hits=hits, position_m=hits.position_m, depth_m=depth.astype(np.float32),
                                       disparity_px=rig.depth_to_disparity(depth)))
    return out


def test_check_catches_a_wrong_triangle(slivers):
    """The GT built on the neighbouring face instead of the one Mitsuba hit: self-consistent (its
    disparity reprojects), but the exact points land outside the faces they claim."""
    rig, spec, gts = slivers
    meshes = build_meshes(spec)
    g = gts[0]
    faces = np.array([len(m[1]) for m in meshes])[np.maximum(g.hits.shape_index, 0)]
    wrong = assembled(rig, meshes, gts, np.where(g.hit, (g.hits.prim_index + 1) % faces, -1))
    check = check_left_disparity(rig, wrong[0], TOL_PX, wrong[1])
    print(check.as_dict())
    assert check.max_error_px < TOL_PX and check.renderer_max_error_px < TOL_PX
    assert not check.passed and check.max_outside_triangle_px > 1.0


@pytest.fixture(scope="module")
def one_triangle(spectral_inputs, tmp_path_factory):
    """A plane at z = 1 m made of one triangle whose edges lie far outside the view (a 192x120
    window at full-resolution fx): no pixel lies near an edge."""
    obj = tmp_path_factory.mktemp("mesh") / "triangle.obj"
    # wound clockwise seen from the cameras: its normal faces them
    obj.write_text("v -3 -3 0\nv 3 -3 0\nv -3 3 0\nf 1 3 2\n", encoding="utf-8")
    rig = build_rig(RigConfig(camera={"width_px": 192, "height_px": 120}, resolution_scale=1.0,
                              baseline_m=SLIVER_BASELINE_M), 1280, 720)
    plane = ShapeSpec(name="triangle", kind="mesh_file", params={"path": str(obj), "size_m": 6.0},
                      to_world=[[1, 0, 0, 2.0], [0, 1, 0, 2.0], [0, 0, 1, 1.0], [0, 0, 0, 1]], material=MATTE,
                      role="background")
    spec = SceneSpec(seed=0, shapes=[plane], ambient=AmbientSpec(illuminant="D65", radiance_w_m2_sr_nm=0.0))
    from synth.render.config import RenderConfig

    r = render_sample(spec, rig, np.ones((720, 1280, 3), np.float32), spectral_inputs, RenderConfig(), 0, passes=())
    return rig, spec, r.gt


def test_check_catches_a_renderer_camera_that_differs_from_the_rig(one_triangle):
    """The GT assembled for a rig whose fx is 0.1 % off what Mitsuba rendered (say a wrong field
    of view in the scene dict): the GT is self-consistent (its points lie on that rig's rays, the
    disparity is that rig's, no ray comes near an edge), so only Mitsuba's own points tell."""
    rig, spec, gts = one_triangle
    assert gts[0].hit.all() and gts[1].hit.all()
    assert check_left_disparity(rig, gts[0], TOL_PX, gts[1]).passed
    wrong = dataclasses.replace(rig, cameras=tuple(dataclasses.replace(c, fx_px=c.fx_px * 1.001, fy_px=c.fy_px * 1.001)
                                                   for c in rig.cameras))
    gw = assembled(wrong, build_meshes(spec), gts)
    check = check_left_disparity(wrong, gw[0], TOL_PX, gw[1])
    print(check.as_dict())
    assert check.max_error_px < 1e-4 and check.max_pixel_centre_error_px < 1e-9  # self-consistent
    assert check.max_outside_triangle_px == 0.0
    assert not check.passed and check.renderer_max_error_px > 0.05  # 0.001·96 px at the edge
