"""The visibility masks of the GT pass against references that do not share its code.

One scene: the wall of ``plane_scene(1 m)`` and a small board 0.4 m in front of the rig, off the
axis. The board hides different parts of the wall from each camera and from the projector (the
projector sits at x = B/2, the cameras at 0 and B), so

* its projector shadow on the wall is visible to both cameras: the ``lit`` mask must be False
  there, and the rendered projector pass (direct light only) is exactly zero there;
* the wall behind it is hidden from the other camera in a strip that is wider than, and offset
  from, the strip hidden from the projector: the ``nonoccluded`` mask must follow the other
  camera, which the other camera's own position AOV shows.

Real Mitsuba renders at 96x60 (``resolution_scale=0.05``), 4 spp, rendered once per module.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from synth.render.passes import render_sample
from synth.render.config import RenderConfig
from synth.rig.geometry import build_rig
from synth.rig.config import RigConfig
from synth.scene.analytic import plane_scene, translation_matrix
from synth.scene.spec import MaterialSpec, ShapeSpec, SpectrumSpec

pytestmark = pytest.mark.render

PROJ_W, PROJ_H = 1280, 720
WALL_Z_M = 1.0
BOARD_Z_M = 0.4
BOARD_W_M, BOARD_H_M = 0.08, 0.2


@pytest.fixture(scope="module")
def rig():
    # no lens fall-off (rig.projector.optics.falloff_exponent): the lit pixels' closed form below is
    # the uniform irradiance of a fronto-parallel plane
    return build_rig(RigConfig(resolution_scale=0.05, projector={"optics": {"falloff_exponent": 0.0}}), PROJ_W, PROJ_H)


@pytest.fixture(scope="module")
def board_scene(rig):
    """The wall plus the board, centred in front of the projector (x = B/2), no ambient light.

    Where the board's shadow and hidden strips fall on the wall, in left-image columns (fx =
    102.4 px, cx = 47.5, at z = 1 m): shadow from the projector u = 46..66, hidden from the left
    camera 58..79, hidden from the right camera 33..53. So the left camera sees ~12 columns of
    shadow, and ~20 columns of wall that the right camera cannot see, of which only ~7 are also
    hidden from the projector."""
    base = plane_scene(WALL_Z_M, baseline_m=rig.baseline_m, ambient_radiance_w_m2_sr_nm=0.0)
    board = ShapeSpec(
        name="board",
        kind="rectangle",
        params={"width_m": BOARD_W_M, "height_m": BOARD_H_M},
        to_world=translation_matrix(rig.projector.centre_m[0], 0.0, BOARD_Z_M),
        material=MaterialSpec(kind="diffuse", reflectance=SpectrumSpec.flat(0.8), label="flat:0.8"),
        role="object",
    )
    return base.model_copy(update={"shapes": [*base.shapes, board]})


@pytest.fixture(scope="module")
def rendered(board_scene, rig, spectral_inputs):
    white = np.ones((PROJ_H, PROJ_W, 3), np.float32)
    # projector_max_depth=2: direct light only, so a shadowed point receives no projector light
    cfg = RenderConfig(projector_spp=4, projector_max_depth=2)
    return render_sample(board_scene, rig, white, spectral_inputs, cfg, seed=1, passes=("projector",))


def _near_boundary(mask: np.ndarray) -> np.ndarray:
    """Pixels whose 3x3 neighbourhood holds both values of ``mask``: a camera pixel there may
    straddle the boundary, so its rendered value is a partial coverage."""
    m = mask.astype(np.uint8)
    k = np.ones((3, 3), np.uint8)
    return (cv2.dilate(m, k) != cv2.erode(m, k))


def _in_projector_image(rig, points_m: np.ndarray, margin_px: float) -> np.ndarray:
    uv = rig.projector.project(points_m.astype(np.float64))
    w, h = rig.projector.width_px, rig.projector.height_px
    return (uv[..., 0] > -0.5 + margin_px) & (uv[..., 0] < w - 0.5 - margin_px) & \
        (uv[..., 1] > -0.5 + margin_px) & (uv[..., 1] < h - 0.5 - margin_px)


@pytest.mark.parametrize("cam", [0, 1])
def test_lit_mask_is_zero_projector_light_in_the_board_shadow(rendered, rig, cam):
    """The ``lit`` mask against the rendered projector pass (white pattern, direct light only):

    * in-frustum pixels that the mask calls unlit receive exactly no projector light (a shadow,
      not the frustum edge: those pixels are well inside the projector image);
    * pixels it calls lit receive the closed-form irradiance of a fronto-parallel plane under the
      projector, E ∝ 1/Z² (both the wall and the board are fronto-parallel), i.e. value·Z² is the
      same on every lit pixel, wall or board;
    * there are many such shadow pixels (so a mask that ignores shadows fails here)."""
    g, img = rendered.gt[cam], rendered.projector[cam].astype(np.float64)
    # a margin of one camera-pixel footprint in projector pixels (15 px at this scale): the
    # pixel's whole footprint is inside the projector image
    footprint = rig.projector.fx_px / rig.cameras[cam].fx_px
    in_frustum = g.hit & _in_projector_image(rig, g.position_m, footprint)
    clear = in_frustum & ~_near_boundary(g.lit) & ~_near_boundary(g.depth_m < 0.5 * (WALL_Z_M + BOARD_Z_M))
    shadow = clear & ~g.lit
    lit = clear & g.lit
    signal = img.sum(axis=-1)
    print(f"cam{cam}: {int(shadow.sum())} shadow px (max value {signal[shadow].max(initial=0):.3g}), {int(lit.sum())} lit px")
    # measured: 506 shadow pixels away from every boundary in each camera (~12 columns x 51 rows,
    # less the bands); a mask without the shadow test has none
    assert shadow.sum() > 400
    assert np.all(signal[shadow] == 0.0)
    z = g.depth_m.astype(np.float64)
    scaled = signal[lit] * z[lit] ** 2
    # measured: within 1.4e-6 of the median (the projector texture is per unit image-plane area,
    # so a fronto-parallel plane at Z gets E = P/(A·Z²) everywhere)
    np.testing.assert_allclose(scaled, np.median(scaled), rtol=1e-5)
    on_board = lit & (z < 0.5 * (WALL_Z_M + BOARD_Z_M))
    assert on_board.sum() > 100 and (lit & ~on_board).sum() > 1000  # measured 2944 lit px in all


def _other_view_at_match(rig, rendered, cam: int):
    """For each pixel of camera ``cam``: its match column in the other view (u ∓ d), whether it
    lands inside the other image, and the other view's GT points/depths at the two pixel columns
    around the match (floor and ceil)."""
    g, go = rendered.gt[cam], rendered.gt[1 - cam]
    h, w = g.depth_m.shape
    v, u = np.mgrid[0:h, 0:w]
    d = np.where(np.isfinite(g.disparity_px), g.disparity_px, 0.0).astype(np.float64)
    x = u - d if cam == 0 else u + d
    inside = g.hit & (x >= -0.5) & (x < w - 0.5)
    cols = [np.clip(np.floor(x), 0, w - 1).astype(int), np.clip(np.ceil(x), 0, w - 1).astype(int)]
    pos = [go.position_m[v, c].astype(np.float64) for c in cols]
    depth = [go.depth_m[v, c].astype(np.float64) for c in cols]
    return inside, pos, depth


@pytest.mark.parametrize("cam", [0, 1])
def test_nonoccluded_mask_agrees_with_the_other_view(rendered, rig, cam):
    """The ``nonoccluded`` mask of one camera against the other camera's own GT pass:

    * where the mask says the point is seen by the other camera, one of the two other-view
      pixels around the match u ∓ d sees the same 3-D point, within one pixel footprint Z/fx
      (the match lies between the two pixel centres; at an occluder edge the nearer of the two
      may be the occluder, the other one is then at most 1 px from the match);
    * where it says occluded (match inside the other image), one of the two sees a point at
      least 0.3 m nearer (the board, 0.6 m in front of the wall);
    * there are many occluded pixels inside the other image (the board's strip)."""
    g = rendered.gt[cam]
    inside, pos, depth = _other_view_at_match(rig, rendered, cam)
    x = g.position_m.astype(np.float64)
    z = g.depth_m.astype(np.float64)
    tol_m = 1.01 * z / rig.cameras[cam].fx_px
    same = np.minimum(*(np.linalg.norm(p - x, axis=-1) for p in pos)) <= tol_m
    nearer = np.maximum(*(z - dz for dz in depth)) > 0.3
    seen = inside & g.nonoccluded
    hidden = inside & ~g.nonoccluded
    print(f"cam{cam}: {int(seen.sum())} non-occluded px, {int(hidden.sum())} occluded inside the other image; "
          f"same point {int((seen & same).sum())}, nearer {int((hidden & nearer).sum())}")
    # measured: 3700 non-occluded and 1040 occluded pixels inside the other image in each camera;
    # the mask computed toward the projector instead gets 624 of the first kind and 260 of the
    # second kind wrong
    assert seen.sum() > 3000
    assert np.all(same[seen]), f"{int((seen & ~same).sum())} 'non-occluded' pixels whose match sees another point"
    assert hidden.sum() > 800  # ~20 columns x 51 rows
    assert np.all(nearer[hidden]), f"{int((hidden & ~nearer).sum())} 'occluded' pixels whose match sees the same surface"
