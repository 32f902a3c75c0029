"""The projector's missing caustics (synth.studies.caustics), against closed forms.

* the tracer on a tilted smooth mirror and a fronto-parallel wall: the reflected spot lands where
  the mirror image of the projector puts it, with radiance ``(ρ/π) R I(θ) cos θ' / d'²``, and the
  flux leaving the mirror is R times the flux of the rays that hit it (the mirror's central
  projection onto the z = 1 m plane, for 1 W m⁻² there);
* a scene without smooth metals gives exactly no caustic, and the direct light of a Lambertian
  plane at Z is ``ρ / (π Z²)`` at every lit pixel (the projector's 1/cos³ intensity cancels the
  cos / d² falloff), from the camera side and through the ray-tube splatting alike;
* the Mitsuba experiment: with the path integrator a delta projector leaves the mirror-lit wall
  exactly black, and a hittable 2 cm aperture renders the closed-form mean with the predicted
  Bernoulli noise; the particle tracer renders the delta projector's caustic.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from synth.config import load_config
from synth.pipeline import GenerationContext
from synth.render.backend import mitsuba
from synth.render.compile import compile_scene
from synth.scene.analytic import plane_scene
from synth.studies.caustics import (
    CausticStudyConfig,
    MirrorRoom,
    aperture_experiment,
    caustic_figures,
    mirror_caustic_irradiance,
    mirror_room_spec,
    splat_footprints,
    trace_caustics,
)


@pytest.fixture(scope="module")
def ctx():
    return GenerationContext.build(load_config(None, ["rig.resolution_scale=0.1"]))


def _load(spec, ctx):
    mi = mitsuba()
    white = np.ones((2, 2, 3), dtype=np.float32)
    return mi.load_dict(compile_scene(spec, ctx.rig, white, ctx.spectra, "projector", spp=1, max_depth=2, sampler="independent"))


def _erode(m: np.ndarray, k: int = 1) -> np.ndarray:
    """``k`` 4-neighbour erosions; the image border counts as outside."""
    for _ in range(k):
        e = np.pad(m, 1, constant_values=False)
        m = m & e[:-2, 1:-1] & e[2:, 1:-1] & e[1:-1, :-2] & e[1:-1, 2:]
    return m


def _mirror_closed_form(room: MirrorRoom, rig) -> tuple[np.ndarray, np.ndarray]:
    """Per left pixel: the wall's caustic radiance (closed form) and the spot mask."""
    cam, proj = rig.left, rig.projector
    v, u = np.mgrid[0 : cam.height_px, 0 : cam.width_px].astype(np.float64)
    x = np.stack([(u - cam.cx_px) / cam.fx_px, (v - cam.cy_px) / cam.fy_px, np.ones_like(u)], -1) * room.wall_z_m
    x0, x1 = room.wall_x_range_m
    on_wall = (x[..., 0] >= x0) & (x[..., 0] <= x1) & (np.abs(x[..., 1]) <= room.wall_half_height_m)
    p = np.asarray(room.light_centre_m)
    p_virtual = room.reflect_point(p)
    t, y, n = room.mirror_frame
    m = room.mirror_centre_m
    a, b = room.mirror_half_size_m
    d = p_virtual - x
    s = ((m - x) @ n) / (d @ n)
    q = x + s[..., None] * d - m
    spot = on_wall & (s > 0) & (s < 1) & (np.abs(q @ t) <= a) & (np.abs(q @ y) <= b)
    x_mirrored = room.reflect_point(x)  # the projector ray's direction is x_mirrored - p
    uv = proj.project(x_mirrored)
    spot &= (uv[..., 0] >= -0.5) & (uv[..., 0] < proj.width_px - 0.5) & (uv[..., 1] >= -0.5) & (uv[..., 1] < proj.height_px - 0.5)
    rel = x_mirrored - p
    cos_proj = rel[..., 2] / np.linalg.norm(rel, axis=-1)
    dist = np.linalg.norm(x - p_virtual, axis=-1)
    cos_wall = (x[..., 2] - p_virtual[2]) / dist
    radiance = room.wall_reflectance / math.pi * room.mirror_reflectance / cos_proj**3 * cos_wall / dist**2
    return np.where(spot, radiance, 0.0), spot


def test_mirror_spot_lands_and_carries_reflectance_times_flux(ctx):
    rig = ctx.rig
    room = MirrorRoom(light_centre_m=tuple(rig.projector.centre_m))
    spec = mirror_room_spec(room)
    images = trace_caustics(_load(spec, ctx), spec, rig, ctx.spectra, CausticStudyConfig(projector_step_px=2))
    expected, spot = _mirror_closed_form(room, rig)
    assert spot.sum() > 150
    core = _erode(spot, 2)
    ratio = images.caustic[core] / expected[core]
    assert np.all(np.abs(ratio - 1.0) < 0.12), (ratio.min(), ratio.max())
    assert abs(np.median(ratio) - 1.0) < 0.02
    # nothing lands outside the spot (grown by the splat's reach), and the image sums the spot's light
    assert np.all(images.caustic[_erode(~spot, 2)] == 0.0)
    assert images.caustic.sum() / expected.sum() == pytest.approx(1.0, abs=0.03)
    # flux: the rays that hit the mirror carry its central projection's area on the z = 1 m plane
    t, y, _ = room.mirror_frame
    a, b = room.mirror_half_size_m
    corners = np.array([room.mirror_centre_m + i * a * t + j * b * y for i, j in ((-1, -1), (1, -1), (1, 1), (-1, 1))])
    xy = (corners - np.asarray(room.light_centre_m))[:, :2] / (corners[:, 2:3] - room.light_centre_m[2])
    area = 0.5 * abs(np.dot(xy[:, 0], np.roll(xy[:, 1], 1)) - np.dot(xy[:, 1], np.roll(xy[:, 0], 1)))
    assert images.flux_mirror == pytest.approx(area, rel=0.03)
    assert images.flux_reflected == pytest.approx(room.mirror_reflectance * images.flux_mirror, rel=1e-6)
    assert images.flux_caustic_seen == pytest.approx(images.flux_reflected, rel=1e-9)  # the whole spot is in view
    fig = caustic_figures(images)
    assert fig["reflected_seen_share"] == pytest.approx(1.0)
    assert 0.0 < fig["energy_share"] < 1.0 and fig["share_lit_above_0.1"] > 0.0


def test_no_smooth_metal_no_caustic_and_direct_closed_form(ctx):
    z_m, rho = 1.0, 0.8
    spec = plane_scene(z_m, reflectance=rho)
    images = trace_caustics(_load(spec, ctx), spec, ctx.rig, ctx.spectra, with_direct_splat=True)
    assert np.all(images.caustic == 0.0)
    assert images.flux_mirror == 0.0 and images.flux_reflected == 0.0
    fig = caustic_figures(images)
    assert fig["energy_share"] == 0.0 and fig["share_lit_above_0.01"] == 0.0 and fig["caustic_only_pixels"] == 0
    lit = images.direct > 0
    assert lit.mean() > 0.5
    np.testing.assert_allclose(images.direct[lit], rho / (math.pi * z_m**2), rtol=1e-4)
    core = _erode(lit, 2)
    np.testing.assert_allclose(images.direct_splat[core], images.direct[core], rtol=0.05)
    assert images.direct_splat[core].mean() == pytest.approx(images.direct[core].mean(), rel=0.005)


def test_splat_conserves_and_spreads():
    rng = np.random.default_rng(0)
    uv = rng.uniform(20, 40, size=(50, 2))
    weight = rng.uniform(0.5, 2.0, size=50)
    du = rng.normal(0, 6, size=(50, 2))
    dv = rng.normal(0, 0.3, size=(50, 2))
    img = splat_footprints((64, 64), uv, weight, du, dv)
    assert img.sum() == pytest.approx(weight.sum(), rel=1e-12)
    one = splat_footprints((64, 64), np.array([[30.0, 30.0]]), np.array([16.0]), np.array([[4.0, 0.0]]), np.array([[0.0, 4.0]]))
    assert np.count_nonzero(one) >= 16 and one.max() <= 1.0 + 1e-12


def test_aperture_image_closed_form_point_limit():
    room = MirrorRoom()
    e, vis = mirror_caustic_irradiance(room, room.spot_centre_m[None], 1e-4)
    unfolded_m = room.mirror_distance_m + (room.wall_z_m - room.mirror_distance_m) / math.cos(math.radians(45.0))
    point = room.mirror_reflectance * room.intensity_w_sr_nm * math.cos(math.radians(45.0)) / unfolded_m**2
    assert vis[0] == 1.0
    assert e[0] == pytest.approx(point, rel=1e-6)


def test_experiment_delta_black_and_finite_aperture_renders_caustic():
    r0 = 0.0061 / (2 * 1.8)
    runs = aperture_experiment(cases=[("projector", "smooth", r0, 256), ("thinlens_projector", "smooth", r0, 256),
                                      ("projector", "diffuse", r0, 256), ("area_disk", "smooth", 0.02, 16384),
                                      ("projector", "smooth", r0, 1024, "ptracer")])
    by = {(r.light, r.mirror): r for r in runs if r.integrator == "path"}
    for light in ("projector", "thinlens_projector"):
        assert by[(light, "smooth")].mean_radiance == 0.0 and by[(light, "smooth")].fraction_lit == 0.0
    assert by[("projector", "diffuse")].mean_radiance > 0.0  # the path integrator does carry one diffuse bounce
    disk = by[("area_disk", "smooth")]
    assert disk.pixels > 200
    assert disk.mean_ratio == pytest.approx(1.0, abs=0.15)
    assert disk.relative_rms == pytest.approx(disk.predicted_relative_rms, rel=0.15)
    # a pixel stays black with the Poisson probability exp(-N p)
    assert disk.fraction_lit == pytest.approx(1.0 - math.exp(-disk.spp * disk.hit_probability), abs=0.05)
    # light tracing does render the delta projector's caustic (paths start at the light)
    (pt,) = [r for r in runs if r.integrator == "ptracer"]
    assert pt.mean_ratio == pytest.approx(1.0, abs=0.05) and pt.relative_rms < 0.5
