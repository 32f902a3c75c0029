"""Caustics of the projector through mirror-like metals: what the renderer misses, and how much.

The projector pass lights a diffuse point x along the path  projector -> x -> camera  (emitter
sampling at x) and through other diffuse or glossy surfaces. The path  projector -> smooth metal
-> diffuse x -> camera  (a caustic) is missing: the projector (Mitsuba's ``projector``, or
``synth_thinlens_projector``, a point light per sample) is a delta light, and the smooth metal a
delta BSDF, so neither emitter sampling at x (the metal is in the way of no straight line) nor
BSDF sampling at x (it can never hit a point) finds it. Two measurements:

1. :func:`aperture_experiment`: does a *finite* aperture make Mitsuba render the caustic? The
   analytic scene :class:`MirrorRoom` (a smooth mirror that sends the light onto a diffuse wall
   the light cannot see; the light sits at the bottom of a black tube) is rendered from the left
   camera's centre with the ``path`` integrator, once with the projector replaced by a hittable
   ``area`` emitter on a ``disk`` of the aperture's radius (same position and on-axis radiant
   intensity), once with the delta projectors. The wall's mean radiance is compared with the closed
   form (:func:`mirror_caustic_irradiance`: the mirror image of the aperture, through the mirror),
   and the per-pixel noise with its Bernoulli prediction: a camera sample of the wall point x
   reaches the aperture only if its cosine-sampled direction hits the aperture's mirror image, with
   probability ``p = ∫ cos θ dω / π = E / (π R L)`` (E the caustic irradiance, R the mirror
   reflectance, L the aperture's radiance), so the relative noise per pixel is
   ``sqrt((1 - p) / (N p))`` at N samples.
2. :func:`trace_caustics`: the size of the missing light in sampled scenes. Rays from the
   projector centre through a grid of projector pixels (equal flux per ray: Mitsuba's projector
   puts the same irradiance on every pixel of its z = 1 m image plane) hit the scene
   (``scene.ray_intersect`` on the scene of :func:`synth.render.compile.compile_scene`); the ones
   that hit a smooth ``conductor`` are reflected by its own BSDF (``bsdf.sample``: the measured
   Fresnel reflectance at the ray's angle and wavelength), hit the scene again and, on a
   non-specular surface seen by the left camera (shadow ray to its centre), add radiance
   ``f(x; camera, mirror) · E`` to the camera pixels that their ray tube covers (the footprint of
   the ray's projector-pixel cell, measured by two neighbour rays offset by a fraction of a cell
   and traced the same way: a convex mirror spreads the light over many pixels, a concave one
   focuses it). The direct projector light of every
   camera pixel is computed exactly from the camera side (pixel-centre ray, projector shadow ray,
   ``f · I(θ) / d²``). Per scene: the share of lit pixels whose caustic exceeds 1 % / 10 % of
   their direct light, the pixels lit *only* by caustics, and the caustic share of the projector
   light in the image (the sum of pixel radiances).

Approximations of the tracer (stated where the figures are reported): one mirror bounce (light
bouncing between two mirrors is dropped, so the figures are lower bounds); each tube's footprint
is the parallelogram of its linearised landing map, spread uniformly (where neither neighbour ray
stays on the same pair of surfaces, the tube's light goes to one pixel: ``point_splat_share``);
rays start at the projector's centre (the pinhole; a thin lens's defocus is ignored); the
receiving BSDF is Mitsuba's own (``bsdf.eval``); the spectral factors (mirror Fresnel, receiver BSDF) are averaged
over the three LED peak wavelengths, weighted by the primaries' powers.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from pydantic import Field, field_validator

from synth.config_base import StrictModel
from synth.registry import Registry
from synth.render.backend import mitsuba
from synth.render.compile import cv_camera_to_world
from synth.render.ground_truth import in_image, visible_from
from synth.rig.geometry import StereoRig

if TYPE_CHECKING:
    from synth.scene.spec import SceneSpec

__all__ = [
    "MirrorRoom",
    "EXPERIMENT_LIGHTS",
    "EXPERIMENT_INTEGRATORS",
    "mirror_room_dict",
    "mirror_room_spec",
    "mirror_caustic_irradiance",
    "aperture_experiment",
    "CausticStudyConfig",
    "CausticImages",
    "SPECULAR_KINDS",
    "splat_footprints",
    "trace_caustics",
    "caustic_figures",
    "measure_sampled_scenes",
]

#: the film band of the experiment, nm (flat; ``specfilm`` stores ∫ L(λ) band(λ) dλ)
_BAND_NM = (400.0, 700.0)


# --------------------------------------------------------------------------------------------
# 1. The finite-aperture experiment
# --------------------------------------------------------------------------------------------


def _unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


@dataclass(frozen=True)
class MirrorRoom:
    """The analytic caustic scene, in the rig frame (metres, x right, y down, z forward).

    The light sits at ``light_centre_m`` facing +z, at the bottom of a black square tube
    (``tube_half_width_m``, ``tube_length_m``) that lets it see the mirror and nothing of the wall.
    The mirror, a rectangle of half sizes ``mirror_half_size_m`` (along its tilted axis, along y),
    stands at ``mirror_distance_m`` on the light's axis, its normal tilted by ``mirror_tilt_deg``
    from -z towards -x, so that the reflected axis leaves at 180° - 2·tilt from +z: with 67.5°,
    at 45° towards -x, and lands on the fronto-parallel diffuse wall at ``wall_z_m`` (x from
    ``wall_x_range_m``), which the camera at the origin sees face on. The light's on-axis radiant
    intensity is ``intensity_w_sr_nm`` for every light model (π: Mitsuba's ``projector`` with a
    texture of 1)."""

    light_centre_m: tuple[float, float, float] = (0.0825, 0.0, 0.0)
    mirror_distance_m: float = 1.0
    mirror_tilt_deg: float = 67.5
    mirror_half_size_m: tuple[float, float] = (0.06, 0.03)
    mirror_reflectance: float = 0.9
    wall_z_m: float = 1.5
    wall_x_range_m: tuple[float, float] = (-0.9, -0.2)
    wall_half_height_m: float = 0.4
    wall_reflectance: float = 0.5
    tube_half_width_m: float = 0.035
    tube_length_m: float = 0.4
    intensity_w_sr_nm: float = math.pi

    @property
    def mirror_centre_m(self) -> np.ndarray:
        c = np.asarray(self.light_centre_m, dtype=np.float64)
        return c + np.array([0.0, 0.0, self.mirror_distance_m])

    @property
    def mirror_frame(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(tilted axis t, y axis, normal n) of the mirror; t × y = n, n faces the light."""
        th = math.radians(self.mirror_tilt_deg)
        n = np.array([-math.sin(th), 0.0, -math.cos(th)])
        t = np.array([-math.cos(th), 0.0, math.sin(th)])
        return t, np.array([0.0, 1.0, 0.0]), n

    def reflect_point(self, p: np.ndarray) -> np.ndarray:
        n = self.mirror_frame[2]
        p = np.asarray(p, dtype=np.float64)
        return p - 2.0 * ((p - self.mirror_centre_m) @ n)[..., None] * n

    def reflect_vector(self, v: np.ndarray) -> np.ndarray:
        n = self.mirror_frame[2]
        v = np.asarray(v, dtype=np.float64)
        return v - 2.0 * (v @ n)[..., None] * n

    @property
    def spot_centre_m(self) -> np.ndarray:
        """Where the reflected light axis lands on the wall."""
        d = self.reflect_vector(np.array([0.0, 0.0, 1.0]))
        m = self.mirror_centre_m
        return m + d * (self.wall_z_m - m[2]) / d[2]


def _rect(centre, axis_s, axis_t, normal) -> list[list[float]]:
    """Row-major to_world of Mitsuba's rectangle ([-1, 1]², normal +z) with half-axes s, t."""
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = axis_s, axis_t, normal, centre
    return m.tolist()


def _flat(value: float) -> dict[str, Any]:
    return {"type": "uniform", "value": float(value)}


def _room_shapes(room: MirrorRoom, mirror_bsdf: dict[str, Any]) -> dict[str, Any]:
    mi = mitsuba()
    out: dict[str, Any] = {}
    c = np.asarray(room.light_centre_m, dtype=np.float64)
    w, ell = room.tube_half_width_m, room.tube_length_m
    black = {"type": "diffuse", "reflectance": _flat(0.0)}
    zc = 0.5 * (ell - 0.01)  # the tube reaches 1 cm behind the light
    half_len = 0.5 * (ell + 0.01)
    for k, (axis, sign) in enumerate(((0, -1), (0, 1), (1, -1), (1, 1))):
        centre = c.copy()
        centre[axis] += sign * w
        centre[2] = c[2] + zc
        other = np.zeros(3)
        other[1 - axis] = w
        normal = np.zeros(3)
        normal[axis] = -sign
        along = np.array([0.0, 0.0, half_len])
        # right-handed: s × t = normal
        s, t = (along, other) if np.dot(np.cross(along, other), normal) > 0 else (other, along)
        out[f"tube_{k}"] = {"type": "rectangle", "to_world": mi.ScalarTransform4f(_rect(centre, s, t, normal)), "bsdf": black}
    t, y, n = room.mirror_frame
    a, b = room.mirror_half_size_m
    out["mirror"] = {"type": "rectangle", "to_world": mi.ScalarTransform4f(_rect(room.mirror_centre_m, a * t, b * y, n)),
                     "bsdf": mirror_bsdf}
    x0, x1 = room.wall_x_range_m
    wall_c = np.array([0.5 * (x0 + x1), 0.0, room.wall_z_m])
    out["wall"] = {"type": "rectangle",
                   "to_world": mi.ScalarTransform4f(_rect(wall_c, [0.5 * (x1 - x0), 0, 0], [0, -room.wall_half_height_m, 0], [0, 0, -1])),
                   "bsdf": {"type": "diffuse", "reflectance": _flat(room.wall_reflectance)}}
    return out


def mirror_room_spec(room: MirrorRoom) -> SceneSpec:
    """The room's mirror (a smooth ``conductor``: Mitsuba's perfect mirror ``none`` tinted by
    ``mirror_reflectance``, so R is that at every angle and wavelength) and wall (Lambertian) as a
    :class:`~synth.scene.spec.SceneSpec`, without the tube: the closed-form scene of the tracer
    (the wall is then lit directly too, where the projector's frustum reaches it)."""
    from synth.scene.spec import AmbientSpec, MaterialSpec, SceneSpec, ShapeSpec, SpectrumSpec

    t, y, n = room.mirror_frame
    m = np.eye(4)
    # the local rectangle faces -z: local z -> -n, local x -> -t (right-handed: (-t) x y = -n)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = -t, y, -n, room.mirror_centre_m
    a, b = room.mirror_half_size_m
    x0, x1 = room.wall_x_range_m
    wall = np.eye(4)
    wall[:3, 3] = (0.5 * (x0 + x1), 0.0, room.wall_z_m)
    shapes = [
        ShapeSpec(name="wall", kind="rectangle", params={"width_m": x1 - x0, "height_m": 2.0 * room.wall_half_height_m},
                  to_world=wall.tolist(), role="background",
                  material=MaterialSpec(kind="diffuse", reflectance=SpectrumSpec.flat(room.wall_reflectance))),
        ShapeSpec(name="mirror", kind="rectangle", params={"width_m": 2.0 * a, "height_m": 2.0 * b}, to_world=m.tolist(),
                  material=MaterialSpec(kind="conductor", conductor="none", reflectance=SpectrumSpec.flat(room.mirror_reflectance))),
    ]
    return SceneSpec(seed=0, shapes=shapes, ambient=AmbientSpec(illuminant="D65", radiance_w_m2_sr_nm=0.0),
                     notes="caustic closed-form scene: a tilted smooth mirror and a fronto-parallel wall")


#: light model of the experiment -> ``fn(room, aperture_radius_m) -> {key: Mitsuba dict}``
EXPERIMENT_LIGHTS: Registry[Callable[[MirrorRoom, float], dict[str, Any]]] = Registry("caustic experiment light")


@EXPERIMENT_LIGHTS.register("area_disk")
def _area_disk(room: MirrorRoom, radius_m: float) -> dict[str, Any]:
    """A hittable ``area`` emitter on a ``disk`` of the aperture's radius, facing +z; radiance
    ``I / (π r²)`` gives the on-axis radiant intensity I of the projector."""
    mi = mitsuba()
    radiance = room.intensity_w_sr_nm / (math.pi * radius_m**2)
    to_world = mi.ScalarTransform4f().translate(list(room.light_centre_m)) @ mi.ScalarTransform4f().scale([radius_m, radius_m, 1.0])
    return {"light": {"type": "disk", "to_world": to_world, "emitter": {"type": "area", "radiance": _flat(radiance)},
                      "bsdf": {"type": "diffuse", "reflectance": _flat(0.0)}}}


def _white_bitmap():
    mi = mitsuba()
    return {"type": "bitmap", "bitmap": mi.Bitmap(np.ones((8, 8, 1), dtype=np.float32)), "raw": True,
            "filter_type": "nearest"}


@EXPERIMENT_LIGHTS.register("projector")
def _delta_projector(room: MirrorRoom, radius_m: float) -> dict[str, Any]:
    """Mitsuba's ``projector`` (pinhole, delta position) with a white texture of 1 (intensity π)."""
    return {"light": {"type": "projector", "irradiance": _white_bitmap(), "fov": 20.0, "fov_axis": "x",
                      "scale": room.intensity_w_sr_nm / math.pi, "to_world": cv_camera_to_world(room.light_centre_m)}}


@EXPERIMENT_LIGHTS.register("thinlens_projector")
def _thinlens_projector(room: MirrorRoom, radius_m: float) -> dict[str, Any]:
    """``synth_thinlens_projector`` with the aperture's radius, focused on the mirror: a point
    light on the aperture per sample."""
    from synth.render.projector import thinlens_projector_class

    thinlens_projector_class()
    return {"light": {"type": "synth_thinlens_projector", "irradiance": _white_bitmap(), "fov": 20.0,
                      "scale": room.intensity_w_sr_nm / math.pi, "to_world": cv_camera_to_world(room.light_centre_m),
                      "aperture_radius": float(radius_m), "focus_distance": float(room.mirror_distance_m)}}


#: mirror surface of the experiment -> Mitsuba BSDF dict (``smooth``: the caustic case)
MIRROR_SURFACES: Registry[Callable[[MirrorRoom], dict[str, Any]]] = Registry("caustic experiment mirror surface")
MIRROR_SURFACES.add("smooth", lambda room: {"type": "conductor", "material": "none",
                                            "specular_reflectance": _flat(room.mirror_reflectance)})
MIRROR_SURFACES.add("diffuse", lambda room: {"type": "diffuse", "reflectance": _flat(room.mirror_reflectance)})
for _alpha in (0.05, 0.2):
    MIRROR_SURFACES.add(f"rough_{_alpha:g}", lambda room, a=_alpha: {
        "type": "roughconductor", "material": "none", "distribution": "ggx", "alpha": a,
        "specular_reflectance": _flat(room.mirror_reflectance)})


@dataclass(frozen=True)
class ExperimentIntegrator:
    """An integrator of the experiment and the radiance film it writes: ``film(width_px)`` is
    the sensor-0 film dict, and a pixel value divided by ``film_to_radiance`` is the radiance of a
    spectrally flat scene (W m⁻² sr⁻¹ nm⁻¹)."""

    integrator: Callable[[int], dict[str, Any]]
    film: Callable[[int], dict[str, Any]]
    film_to_radiance: float


def _band_film(width_px: int) -> dict[str, Any]:
    band = {"type": "irregular", "wavelengths": f"{_BAND_NM[0]:g}, {_BAND_NM[1]:g}", "values": "1, 1"}
    return {"type": "specfilm", "width": width_px, "height": width_px, "band": band, "component_format": "float32",
            "rfilter": {"type": "box"}}


def _luminance_film(width_px: int) -> dict[str, Any]:
    return {"type": "hdrfilm", "width": width_px, "height": width_px, "pixel_format": "luminance",
            "component_format": "float32", "rfilter": {"type": "box"}}


#: integrator of the experiment -> :class:`ExperimentIntegrator`. ``path``: the dataset's (camera
#: paths: emitter sampling at each vertex, BSDF sampling between them); ``ptracer``: Mitsuba's
#: particle tracer (paths from the light, each vertex connected to the camera: a delta projector
#: through a delta mirror onto a diffuse wall is one of its paths; its spp are particles per
#: pixel; its films cannot be ``specfilm``, hence the luminance film, which reads 1 for a flat
#: spectrum of 1)
EXPERIMENT_INTEGRATORS: Registry[ExperimentIntegrator] = Registry("caustic experiment integrator")
EXPERIMENT_INTEGRATORS.add("path", ExperimentIntegrator(
    lambda depth: {"type": "path", "max_depth": int(depth), "hide_emitters": True}, _band_film, _BAND_NM[1] - _BAND_NM[0]))
EXPERIMENT_INTEGRATORS.add("ptracer", ExperimentIntegrator(
    lambda depth: {"type": "ptracer", "max_depth": int(depth), "hide_emitters": True}, _luminance_film, 1.0))


def mirror_room_dict(room: MirrorRoom, light: str, radius_m: float, *, width_px: int = 48, fov_deg: float = 6.0,
                     spp: int = 16, max_depth: int = 3, mirror: str = "smooth", integrator: str = "path") -> dict[str, Any]:
    """Scene dict of the experiment: the room, the light (:data:`EXPERIMENT_LIGHTS`), the
    integrator (:data:`EXPERIMENT_INTEGRATORS`), and two square sensors at the rig origin aimed at
    the spot centre: sensor 0 the radiance (independent sampler), sensor 1 the pixel-centre
    positions (1 spp, non-jittered)."""
    mi = mitsuba()
    integ = EXPERIMENT_INTEGRATORS.get_method(integrator, key="integrator")
    to_world = mi.ScalarTransform4f().look_at(origin=[0.0, 0.0, 0.0], target=room.spot_centre_m.tolist(), up=[0.0, -1.0, 0.0])
    base = {"type": "perspective", "fov": float(fov_deg), "fov_axis": "x", "to_world": to_world,
            "near_clip": 0.01, "far_clip": 100.0}
    scene: dict[str, Any] = {
        "type": "scene",
        "integrator": integ.integrator(max_depth),
        "sensor_0": {**base, "sampler": {"type": "independent", "sample_count": int(spp)}, "film": integ.film(width_px)},
        "sensor_1": {**base, "sampler": {"type": "stratified", "sample_count": 1, "jitter": False},
                     "film": {"type": "hdrfilm", "width": width_px, "height": width_px, "pixel_format": "rgb",
                              "component_format": "float32", "rfilter": {"type": "box"}}},
    }
    scene.update(_room_shapes(room, MIRROR_SURFACES.get_method(mirror, key="mirror")(room)))
    scene.update(EXPERIMENT_LIGHTS.get_method(light, key="light")(room, radius_m))
    return scene


def mirror_caustic_irradiance(room: MirrorRoom, points_m: np.ndarray, radius_m: float,
                              n_radial: int = 12, n_angular: int = 48) -> tuple[np.ndarray, np.ndarray]:
    """Closed-form caustic irradiance on the wall, W m⁻² nm⁻¹, and the visible fraction of the aperture.

    The mirror makes the wall see the aperture's mirror image: a disc of radius r at
    ``reflect(c)`` with normal ``reflect(+z)``, of radiance ``L = I / (π r²)``, through the mirror
    rectangle (the window), times the reflectance R:
    ``E(x) = R ∫_disc L cos θ_e cos θ_x / |x - y|² V(x, y) dA_y``, V = 1 where the segment crosses
    the mirror inside its edges. Midpoint quadrature on ``n_radial × n_angular`` equal-area cells.
    For r ≪ |x - y| and V = 1 this is ``R I cos θ_e cos θ_x / d²``: the projector's light at the
    unfolded distance d. ``points_m`` [..., 3] on the wall (normal -z).
    """
    pts = np.asarray(points_m, dtype=np.float64)
    flat = pts.reshape(-1, 3)
    centre = room.reflect_point(np.asarray(room.light_centre_m, dtype=np.float64))
    normal = room.reflect_vector(np.array([0.0, 0.0, 1.0]))
    ex = room.reflect_vector(np.array([1.0, 0.0, 0.0]))
    ey = room.reflect_vector(np.array([0.0, 1.0, 0.0]))
    rr = radius_m * np.sqrt((np.arange(n_radial) + 0.5) / n_radial)
    aa = 2.0 * math.pi * (np.arange(n_angular) + 0.5) / n_angular
    rr, aa = np.meshgrid(rr, aa, indexing="ij")
    ys = centre + (rr * np.cos(aa)).reshape(-1, 1) * ex + (rr * np.sin(aa)).reshape(-1, 1) * ey  # [Q, 3]
    da = math.pi * radius_m**2 / ys.shape[0]
    radiance = room.intensity_w_sr_nm / (math.pi * radius_m**2)
    t, yax, n = room.mirror_frame
    m = room.mirror_centre_m
    a, b = room.mirror_half_size_m
    e = np.zeros(flat.shape[0])
    vis = np.zeros(flat.shape[0])
    wall_n = np.array([0.0, 0.0, -1.0])
    for i0 in range(0, flat.shape[0], 512):
        x = flat[i0 : i0 + 512, None, :]  # [P, 1, 3]
        d = ys[None] - x  # x -> y
        dist2 = np.sum(d * d, -1)
        u = d / np.sqrt(dist2)[..., None]
        cos_x = np.clip(u @ wall_n, 0.0, None)
        cos_e = np.clip(-(u @ normal), 0.0, None)
        # crossing of the segment with the mirror plane, inside the rectangle
        s = ((m - x) @ n) / (d @ n)
        q = x + s[..., None] * d - m
        inside = (s > 0) & (s < 1) & (np.abs(q @ t) <= a) & (np.abs(q @ yax) <= b)
        e[i0 : i0 + 512] = room.mirror_reflectance * radiance * da * np.sum(cos_x * cos_e / dist2 * inside, -1)
        vis[i0 : i0 + 512] = inside.mean(-1)
    return e.reshape(pts.shape[:-1]), vis.reshape(pts.shape[:-1])


def _erode(mask: np.ndarray) -> np.ndarray:
    out = mask.copy()
    out[1:] &= mask[:-1]
    out[:-1] &= mask[1:]
    out[:, 1:] &= mask[:, :-1]
    out[:, :-1] &= mask[:, 1:]
    return out


@dataclass
class ExperimentRun:
    """One render of the experiment and its figures over the spot's interior pixels (where the
    whole aperture image is visible through the mirror, eroded by one pixel). The per-pixel
    reference is the closed form for a smooth mirror (:func:`mirror_caustic_irradiance`; its
    point limit for a delta light), except for a delta light and the ``path`` integrator, where
    it is zero (no path exists); for the other mirror surfaces the highest-spp render of the same
    setup (``reference``: ``closed_form``, ``zero`` or ``render@<spp>``)."""

    light: str
    mirror: str
    radius_m: float
    spp: int
    integrator: str
    pixels: int
    mean_radiance: float  # W m^-2 sr^-1 nm^-1, rendered, over the interior
    reference_radiance: float  # mean of the reference over the interior
    reference: str
    fraction_lit: float  # of interior pixels with any light
    relative_rms: float  # sqrt(mean((v / v_ref - 1)²)) over the interior (nan for a zero reference)
    hit_probability: float  # p per camera sample (finite aperture, smooth mirror), else nan
    seconds: float

    @property
    def mean_ratio(self) -> float:
        return self.mean_radiance / self.reference_radiance if self.reference_radiance > 0 else float("nan")

    @property
    def predicted_relative_rms(self) -> float:
        p = self.hit_probability
        return math.sqrt((1.0 - p) / (self.spp * p)) if p > 0 else float("nan")

    def as_dict(self) -> dict[str, Any]:
        return {**{k: getattr(self, k) for k in self.__dataclass_fields__}, "mean_ratio": self.mean_ratio,
                "predicted_relative_rms": self.predicted_relative_rms,
                "spp_for_1pct": spp_for_relative_noise(self.hit_probability, 0.01)}


def spp_for_relative_noise(p: float, target: float) -> float:
    """Samples per pixel for a per-pixel relative noise ``target`` at hit probability p:
    ``(1 - p) / (p target²)`` (nan when p is not defined).

    >>> round(spp_for_relative_noise(1e-4, 0.01))
    99990000
    """
    return (1.0 - p) / (p * target**2) if p > 0 else float("nan")


def default_cases(aperture_radius_m: float, quick: bool = False) -> list[tuple]:
    """The experiment's cases ``(light, mirror, aperture_radius_m, spp)``: the hittable disc at
    the projector's aperture at 16 / 256 / 4096 (and 65536) spp; a 2 cm disc (140x the hit
    probability) as the check of the closed form; the two delta projectors; the diffuse control
    (the mirror made a diffuse board: the path integrator carries its one-bounce light onto the
    wall) and a rough mirror (GGX α 0.05: a glossy caustic, which the delta projector does light),
    both against their own 16384-spp render; and the delta projector with the ``ptracer``
    integrator (a fifth entry: the integrator, ``path`` when absent)."""
    r0 = aperture_radius_m
    spps = (16, 256, 4096) if quick else (16, 256, 4096, 65536)
    cases = [("area_disk", "smooth", r0, n) for n in spps]
    cases += [("area_disk", "smooth", 0.02, n) for n in ((4096, 16384) if quick else (4096, 65536))]
    cases += [("projector", "smooth", r0, 4096), ("thinlens_projector", "smooth", r0, 4096)]
    cases += [("projector", mirror, r0, n) for mirror in ("diffuse", "rough_0.05") for n in (16, 256, 4096, 16384)]
    cases += [("projector", "smooth", r0, n, "ptracer") for n in (16, 256, 4096)]
    return cases


def aperture_experiment(room: MirrorRoom | None = None, cases: Sequence[tuple] | None = None, *,
                        width_px: int = 48, fov_deg: float = 6.0, max_depth: int = 3, seed: int = 0,
                        rig: StereoRig | None = None, quick: bool = False) -> list[ExperimentRun]:
    """Render the experiment for each ``(light, mirror, aperture_radius_m, spp[, integrator])``
    case (default: :func:`default_cases`).

    ``rig`` places the light at the projector's centre, with its lens's aperture radius
    ``f / (2N)`` (1.69 mm for the default f = 6.1 mm, N = 1.8).
    """
    import time

    import drjit as dr

    from synth.rig.lens import ProjectorOpticsConfig

    mi = mitsuba()
    r0 = ProjectorOpticsConfig().aperture_radius_m
    if rig is not None:
        room = MirrorRoom(light_centre_m=tuple(float(x) for x in rig.projector.centre_m)) if room is None else room
        if rig.projector.optics is not None:
            r0 = rig.projector.optics.aperture_radius_m
    room = room or MirrorRoom()
    cases = default_cases(r0, quick) if cases is None else list(cases)
    aov = mi.load_dict({"type": "aov", "aovs": "pos:position"})
    positions = None
    rendered: dict[tuple, tuple[np.ndarray, float]] = {}
    for case in cases:
        light, mirror, radius, spp = case[:4]
        integrator = case[4] if len(case) > 4 else "path"
        scene = mi.load_dict(mirror_room_dict(room, light, radius, width_px=width_px, fov_deg=fov_deg, spp=spp,
                                              max_depth=max_depth, mirror=mirror, integrator=integrator))
        if positions is None:
            positions = np.array(mi.render(scene, sensor=1, spp=1, integrator=aov), dtype=np.float64)[..., 0:3]
        t0 = time.perf_counter()
        img = np.array(mi.render(scene, sensor=0, spp=spp, seed=seed), dtype=np.float64)[..., 0]
        dr.sync_thread()
        img /= EXPERIMENT_INTEGRATORS.get_method(integrator).film_to_radiance
        rendered[(light, mirror, radius, spp, integrator)] = (img, time.perf_counter() - t0)
    runs: list[ExperimentRun] = []
    for (light, mirror, radius, spp, integrator), (img, seconds) in rendered.items():
        finite = light == "area_disk"
        e, vis = mirror_caustic_irradiance(room, positions, radius)
        interior = _erode(vis >= 1.0)
        p = float("nan")
        top = spp
        if mirror == "smooth" and finite:
            ref, name = room.wall_reflectance / math.pi * e, "closed_form"
            radiance = room.intensity_w_sr_nm / (math.pi * radius**2)
            p = float(np.mean(e[interior] / (math.pi * room.mirror_reflectance * radiance)))
        elif mirror == "smooth" and integrator == "path":
            ref, name = np.zeros_like(img), "zero"
        elif mirror == "smooth":
            ref, name = room.wall_reflectance / math.pi * mirror_caustic_irradiance(room, positions, 1e-4)[0], "closed_form"
        else:
            top = max(k[3] for k in rendered if (k[0], k[1], k[2], k[4]) == (light, mirror, radius, integrator))
            ref, name = rendered[(light, mirror, radius, top, integrator)][0], f"render@{top}"
        v, x = img[interior], ref[interior]
        with np.errstate(divide="ignore", invalid="ignore"):
            rms = float(np.sqrt(np.mean((v / x - 1.0) ** 2))) if np.all(x > 0) and not (name.startswith("render") and top == spp) else float("nan")
        runs.append(ExperimentRun(light, mirror, float(radius), int(spp), integrator, int(interior.sum()), float(v.mean()),
                                  float(x.mean()), name, float(np.mean(v > 0)), rms, p, seconds))
    return runs


# --------------------------------------------------------------------------------------------
# 2. The missing caustic light in sampled scenes
# --------------------------------------------------------------------------------------------

#: material kinds that act as mirrors (delta BSDFs: their caustics are missing from the renders)
SPECULAR_KINDS = frozenset({"conductor"})


class CausticStudyConfig(StrictModel):
    """The caustic measurement over sampled scenes (:func:`measure_sampled_scenes`)."""

    num_scenes: int = Field(20, ge=1, le=100000, description="scenes sampled, seeds first_seed .. first_seed + num_scenes - 1")
    first_seed: int = Field(0, ge=0, le=2**31 - 1, description="seed of the first scene (synth.scene.sampler.sample_scene)")
    resolution_scale: float = Field(1.0 / 6.0, gt=0.01, le=1.0, description="rig.resolution_scale of the camera grid the "
                                    "light is accumulated on (1/6: 320x200)")
    projector_step_px: int = Field(2, ge=1, le=64, description="trace one ray per step x step block of projector pixels "
                                   "(through its centre); each carries the block's flux")
    differential: float = Field(0.25, gt=0.0, le=1.0, description="offset of the two neighbour rays that measure a ray "
                                "tube's footprint, in grid cells (the footprint is their landing offset / this)")
    max_footprint_px: float = Field(256.0, gt=0.0, le=4096.0, description="longest edge of a ray tube's footprint in camera "
                                    "pixels; longer edges (grazing landings, folds) are shortened to it")
    thresholds: tuple[float, ...] = Field((0.01, 0.1), description="caustic / direct radiance ratios whose pixel shares are "
                                          "reported")

    @field_validator("thresholds")
    @classmethod
    def _positive(cls, v: tuple[float, ...]) -> tuple[float, ...]:
        if not v or any(not (t > 0 and math.isfinite(t)) for t in v):
            raise ValueError(f"thresholds must be positive finite ratios, got {list(v)}")
        return v


@dataclass
class CausticImages:
    """What :func:`trace_caustics` accumulates on the left camera's pixel grid, float64 [H, W],
    radiances (W m⁻² sr⁻¹, power-weighted over the LED peaks) for a white projector that puts
    1 W m⁻² on its z = 1 m image plane: ``direct`` (the projector's direct light, exact at each
    pixel centre) and ``caustic`` (light that reached the surface via one smooth-metal bounce);
    ``direct_splat``: the direct light accumulated like the caustic, from the projector side
    (None unless asked: the self-check of the splatting).

    Fluxes (W, same normalisation): ``flux_hit`` (projector flux on any surface),
    ``flux_mirror`` (of it, on smooth metals), ``flux_reflected`` (leaving them: times their
    Fresnel reflectance), ``flux_caustic_seen`` (of that, landing on surfaces the camera sees);
    ``point_splat_share``: the caustic light whose ray tube could not be measured (both
    neighbour rays left the surface pair), splatted to one pixel; ``clamped_share``: the caustic
    light whose footprint was shortened to ``max_footprint_px``; ``mirror_pixels``: camera pixels
    showing a smooth metal."""

    direct: np.ndarray
    caustic: np.ndarray
    direct_splat: np.ndarray | None = None
    flux_hit: float = 0.0
    flux_mirror: float = 0.0
    flux_reflected: float = 0.0
    flux_caustic_seen: float = 0.0
    point_splat_share: float = 0.0
    clamped_share: float = 0.0
    mirror_pixels: int = 0


def _spectral_weights(rig: StereoRig, spectra) -> tuple[np.ndarray, np.ndarray]:
    """Four wavelengths (Mitsuba's spectral lanes): the R, G, B LED peaks (and G again, weight 0),
    and the primaries' power shares."""
    peaks = spectra.wavelength_nm[np.argmax(spectra.projector_spd, axis=0)]
    p = np.asarray(rig.projector.power_w, dtype=np.float64)
    w = p / p.sum() if p.sum() > 0 else np.full(3, 1.0 / 3.0)
    return np.array([peaks[0], peaks[1], peaks[2], peaks[1]], dtype=np.float64), np.array([w[0], w[1], w[2], 0.0])


def _vec(mi_type, a: np.ndarray):
    return mi_type(*(np.ascontiguousarray(a[:, k], dtype=np.float32) for k in range(3)))


def _ray(o: np.ndarray, d: np.ndarray, wavelengths_nm: np.ndarray):
    mi = mitsuba()
    ray = mi.Ray3f(_vec(mi.Point3f, np.broadcast_to(np.asarray(o, dtype=np.float64), d.shape)), _vec(mi.Vector3f, d))
    n = d.shape[0]
    ray.wavelengths = mi.Spectrum(*(mi.Float(np.full(n, w, dtype=np.float32)) for w in wavelengths_nm))
    return ray


def _np3(v) -> np.ndarray:
    import drjit as dr

    dr.eval(v)  # one kernel for the three components
    return np.stack([np.array(v[k], dtype=np.float64) for k in range(3)], -1)


def _npspec(v) -> np.ndarray:
    import drjit as dr

    dr.eval(v)
    return np.stack([np.array(v[k], dtype=np.float64) for k in range(4)], -1)


def _shape_index(scene, si) -> np.ndarray:
    """Index into ``spec.shapes`` of each lane's hit shape (-1: none), from the mesh ids
    ``shape_<i:03d>_<name>`` that :func:`~synth.render.compile.compile_scene` gives (a JIT
    variant's shape pointer is the shape's registry id)."""
    import drjit as dr

    mi = mitsuba()
    ids = np.array(dr.reinterpret_array(mi.UInt32, si.shape), dtype=np.int64)
    lut: dict[int, int] = {}
    for sh in scene.shapes():
        sid = sh.id()
        if sid.startswith("shape_"):
            lut[int(np.array(dr.reinterpret_array(mi.UInt32, mi.ShapePtr(sh)))[0])] = int(sid[6:9])
    keys = np.array(sorted(lut), dtype=np.int64)
    vals = np.array([lut[k] for k in keys], dtype=np.int64)
    pos = np.clip(np.searchsorted(keys, ids), 0, max(len(keys) - 1, 0))
    out = np.full(ids.shape[0], -1, dtype=np.int64)
    if len(keys):
        found = keys[pos] == ids
        out[found] = vals[pos[found]]
    return np.where(np.array(si.is_valid(), dtype=bool), out, -1)


def _eval_f(si, bsdf, to_camera: np.ndarray, to_light: np.ndarray, active: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``f(x; camera, light) · cos θ_light`` [n, 4] (Mitsuba's ``bsdf.eval`` in radiance mode:
    ``wi`` towards the camera, ``wo`` towards the light) and ``cos θ_light`` [n]."""
    mi = mitsuba()
    si.wi = si.to_local(_vec(mi.Vector3f, to_camera))
    wo = si.to_local(_vec(mi.Vector3f, to_light))
    val = bsdf.eval(mi.BSDFContext(), si, wo, mi.Bool(active))
    return _npspec(val) * active[:, None], np.array(wo.z, dtype=np.float64)


def projector_grid(rig: StereoRig, step_px: int) -> tuple[np.ndarray, float]:
    """Projector-pixel coordinates [Gh*Gw, 2] (u, v; centres at integers, row-major) of the
    centres of its ``step x step`` blocks, and the flux of one block (W) for 1 W m⁻² on the
    z = 1 m image plane: ``(step / f)²``."""
    proj = rig.projector
    u = step_px * np.arange(proj.width_px // step_px) + 0.5 * (step_px - 1)
    v = step_px * np.arange(proj.height_px // step_px) + 0.5 * (step_px - 1)
    uu, vv = np.meshgrid(u, v)
    return np.stack([uu.ravel(), vv.ravel()], -1), (step_px / proj.fx_px) ** 2


def projector_directions(rig: StereoRig, uv_px: np.ndarray) -> np.ndarray:
    """Unit rig-frame directions [n, 3] of projector-pixel coordinates [n, 2] (the inverse of
    :meth:`~synth.rig.geometry.Projector.project`)."""
    proj = rig.projector
    f = proj.fx_px
    d = np.stack([(uv_px[:, 0] - (proj.width_px - 1) / 2.0) / f, (uv_px[:, 1] - (proj.height_px - 1) / 2.0) / f,
                  np.ones(uv_px.shape[0])], -1)
    return _unit(d)


def _camera_weight(cam, points: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """``cos θ_c / (d² Ω_pix)``: a patch of area A at ``points`` covers ``A ·`` this many camera
    px² (Ω_pix = cos³θ_pix / (fx fy), the solid angle of a pixel in the direction of the point)."""
    rel = points - np.asarray(cam.centre_m)
    d2 = np.sum(rel * rel, -1)
    d = np.sqrt(d2)
    cos_c = np.abs(np.sum(normals * rel, -1)) / d
    cos_pix = rel[:, 2] / d
    return cos_c / d2 * cam.fx_px * cam.fy_px / cos_pix**3


@dataclass
class _Landing:
    """Rays from the projector that reach a surface the camera sees, directly or via one
    smooth-metal bounce: camera pixel coordinates ``uv`` [n, 2] (nan where not), ``key`` [n]
    (the surfaces hit, -1 where not), ``weight`` [n]: radiance x camera px² per unit flux
    (``Σ_λ w_λ R_λ f_λ cos θ_c / (d² Ω_pix)``, R the metal's reflectance, 1 without a bounce),
    and the flux factors ``hit`` / ``mirror`` (first hit anywhere / on a metal) and
    ``reflectance`` (power-weighted R, 0 without a bounce)."""

    uv: np.ndarray
    key: np.ndarray
    weight: np.ndarray
    hit: np.ndarray
    mirror: np.ndarray
    reflectance: np.ndarray


def _land(scene, spec, rig: StereoRig, spectra, uv_proj: np.ndarray, bounce: bool) -> _Landing:
    """Trace projector rays through ``uv_proj`` (projector pixels) to where the camera sees them
    land: on the first surface (``bounce=False``, a non-specular one) or, after a smooth metal
    (``bounce=True``), on the next surface (non-specular)."""
    mi = mitsuba()
    cam, proj = rig.left, rig.projector
    specular = np.array([s.material.kind in SPECULAR_KINDS for s in spec.shapes] + [False])  # [-1]: no hit
    wl, wts = _spectral_weights(rig, spectra)
    c_cam = np.asarray(cam.centre_m, dtype=np.float64)
    d1 = projector_directions(rig, uv_proj)
    n = d1.shape[0]
    ray = _ray(np.asarray(proj.centre_m, dtype=np.float64), d1, wl)
    si = scene.ray_intersect(ray)
    idx1 = _shape_index(scene, si)
    hit = idx1 >= 0
    mirror = hit & specular[idx1]
    refl = np.zeros((n, 4))
    key = idx1.copy()
    d_in = d1
    if bounce:
        bsdf = si.bsdf(ray)
        bs, r = bsdf.sample(mi.BSDFContext(), si, mi.Float(0.5), mi.Point2f(0.5, 0.5), mi.Bool(mirror))
        refl = _npspec(r) * mirror[:, None]
        go = mirror & (refl @ wts > 0)
        wo = si.to_world(bs.wo)
        d_in = np.where(go[:, None], _unit(np.where(go[:, None], _np3(wo), 1.0)), 0.0)
        ray2 = si.spawn_ray(wo)
        ray2.wavelengths = ray.wavelengths
        si = scene.ray_intersect(ray2, mi.Bool(go))
        ray = ray2
        idx2 = np.where(go, _shape_index(scene, si), -1)
        key = np.where(idx2 >= 0, idx1 * 1024 + idx2, -1)
        recv = (idx2 >= 0) & ~specular[idx2]
    else:
        recv = hit & ~specular[idx1]
    p = _np3(si.p)
    with np.errstate(divide="ignore", invalid="ignore"):
        uvc = cam.project(p)
        seen = recv & ((p - c_cam)[:, 2] > 0) & in_image(uvc, cam.width_px, cam.height_px)
    seen = visible_from(scene, c_cam, p, seen)
    p_safe = np.where(seen[:, None], p, c_cam + np.array([0.0, 0.0, 1.0]))
    val, cos_l = _eval_f(si, si.bsdf(ray), _unit(c_cam - p_safe), -np.where(seen[:, None], d_in, 1.0), seen)
    with np.errstate(divide="ignore", invalid="ignore"):
        f = np.where(seen[:, None] & (cos_l[:, None] > 0), val / cos_l[:, None], 0.0)
    spectral = f * (refl if bounce else 1.0)
    weight = (spectral @ wts) * np.where(seen, _camera_weight(cam, p_safe, _np3(si.n)), 0.0)
    seen &= weight > 0
    return _Landing(np.where(seen[:, None], uvc, np.nan), np.where(seen, key, -1), np.where(seen, weight, 0.0),
                    hit, mirror, refl @ wts)


def _footprints(scene, spec, rig: StereoRig, spectra, uv_proj: np.ndarray, main: _Landing, step_px: int,
                eps: float, bounce: bool, max_px: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The edges ``du``, ``dv`` [n, 2] (camera pixels) of each landed ray's tube footprint, from
    two neighbour rays offset by ``eps`` grid cells along each projector axis (the opposite side
    where the neighbour leaves the surface pair; the other edge's perpendicular of equal length
    where both do), scaled to one cell; ``point`` [n]: no edge measured (splatted to one pixel);
    ``clamped`` [n]: an edge longer than ``max_px``, shortened."""
    n = uv_proj.shape[0]
    edges = []
    ok_axes = []
    for axis in (0, 1):
        ok = np.zeros(n, dtype=bool)
        edge = np.zeros((n, 2))
        for sign in (1.0, -1.0):
            todo = np.flatnonzero(~ok)
            if todo.size == 0:
                break
            off = uv_proj[todo].copy()
            off[:, axis] += sign * eps * step_px
            nb = _land(scene, spec, rig, spectra, off, bounce)
            good = (nb.key == main.key[todo]) & np.isfinite(nb.uv[:, 0])
            edge[todo[good]] = sign * (nb.uv[good] - main.uv[todo[good]]) / eps
            ok[todo[good]] = True
        edges.append(edge)
        ok_axes.append(ok)
    du, dv = edges
    ok_u, ok_v = ok_axes
    perp = lambda a: np.stack([-a[:, 1], a[:, 0]], -1)  # noqa: E731
    du = np.where((~ok_u & ok_v)[:, None], perp(dv), du)
    dv = np.where((ok_u & ~ok_v)[:, None], perp(du), dv)
    point = ~ok_u & ~ok_v
    clamped = np.zeros(n, dtype=bool)
    for d in (du, dv):
        length = np.linalg.norm(d, axis=-1)
        long = length > max_px
        d[long] *= (max_px / length[long])[:, None]
        clamped |= long
    return du, dv, point, clamped


def splat_footprints(shape_hw: tuple[int, int], uv: np.ndarray, weight: np.ndarray, du: np.ndarray, dv: np.ndarray) -> np.ndarray:
    """Spread each ray's ``weight`` (radiance x camera px²) uniformly over its parallelogram
    footprint ``uv + a du + b dv`` (a, b in [-1/2, 1/2]; camera pixels, centres at integers) as
    ``ceil(|du|) x ceil(|dv|)`` sub-points, each splatted bilinearly: radiance per pixel, [H, W].
    The image sums the weights of the sub-points inside it (pixel edges at -1/2 and W - 1/2).

    >>> img = splat_footprints((3, 3), np.array([[1.0, 1.0]]), np.array([9.0]), np.array([[3.0, 0.0]]), np.array([[0.0, 3.0]]))
    >>> img.tolist()
    [[1.0, 1.0, 1.0], [1.0, 1.0, 1.0], [1.0, 1.0, 1.0]]
    """
    h, w = shape_hw
    img = np.zeros(h * w, dtype=np.float64)
    ku = np.maximum(1, np.ceil(np.linalg.norm(du, axis=-1) - 1e-9)).astype(np.int64)
    kv = np.maximum(1, np.ceil(np.linalg.norm(dv, axis=-1) - 1e-9)).astype(np.int64)
    n_sub = ku * kv
    start = 0
    while start < uv.shape[0]:
        stop = start + max(1, int(np.searchsorted(np.cumsum(n_sub[start:]), 4_000_000)))  # ~4 M sub-points a chunk
        sl = slice(start, stop)
        start = stop
        ns = n_sub[sl]
        ray = np.repeat(np.arange(ns.size), ns)
        s = np.arange(ray.size) - (np.cumsum(ns) - ns)[ray]
        kuu, kvv = ku[sl][ray], kv[sl][ray]
        a = (s % kuu + 0.5) / kuu - 0.5
        b = (s // kuu + 0.5) / kvv - 0.5
        p = uv[sl][ray] + a[:, None] * du[sl][ray] + b[:, None] * dv[sl][ray]
        wt = weight[sl][ray] / ns[ray]
        # sub-points outside the image are lost; a bilinear share that falls off the edge of the
        # image from a point inside it stays in the border pixel
        inside = (p[:, 0] >= -0.5) & (p[:, 0] < w - 0.5) & (p[:, 1] >= -0.5) & (p[:, 1] < h - 0.5)
        p, wt = p[inside], wt[inside]
        x0 = np.floor(p[:, 0]).astype(np.int64)
        y0 = np.floor(p[:, 1]).astype(np.int64)
        fx, fy = p[:, 0] - x0, p[:, 1] - y0
        for dx, dy, ww in ((0, 0, (1 - fx) * (1 - fy)), (1, 0, fx * (1 - fy)), (0, 1, (1 - fx) * fy), (1, 1, fx * fy)):
            xi, yi = np.clip(x0 + dx, 0, w - 1), np.clip(y0 + dy, 0, h - 1)
            img += np.bincount(yi * w + xi, weights=wt * ww, minlength=h * w)
    return img.reshape(h, w)


def _splat_landing(scene, spec, rig, spectra, uv_proj, flux, cfg, bounce) -> tuple[np.ndarray, _Landing, float, float]:
    main = _land(scene, spec, rig, spectra, uv_proj, bounce)
    sel = np.flatnonzero(main.key >= 0)
    shape = (rig.left.height_px, rig.left.width_px)
    if sel.size == 0:
        return np.zeros(shape), main, 0.0, 0.0
    sub = _Landing(main.uv[sel], main.key[sel], main.weight[sel], main.hit[sel], main.mirror[sel], main.reflectance[sel])
    du, dv, point, clamped = _footprints(scene, spec, rig, spectra, uv_proj[sel], sub, cfg.projector_step_px,
                                         cfg.differential, bounce, cfg.max_footprint_px)
    wgt = flux * sub.weight
    img = splat_footprints(shape, sub.uv, wgt, du, dv)
    total = float(wgt.sum())
    return img, main, float(wgt[point].sum()) / total, float(wgt[clamped].sum()) / total


def trace_caustics(scene, spec, rig: StereoRig, spectra, cfg: CausticStudyConfig | None = None, *,
                   with_direct_splat: bool = False) -> CausticImages:
    """Direct and one-bounce smooth-metal (caustic) projector light on the left camera's pixels.

    ``scene``: the Mitsuba scene of ``compile_scene(spec, rig, ..., "projector", ...)`` (meshes
    named ``shape_<i:03d>``); ``spectra``: :class:`~synth.render.compile.SpectralInputs`. The
    projector is the pinhole at its centre, white: 1 W m⁻² on its z = 1 m image plane, so a ray
    through a ``step x step`` block carries ``(step/f)²`` W and the radiant intensity is
    ``1 / cos³θ`` W/sr at θ off its axis. A ray tube of flux Φ landing on area A gives irradiance
    Φ/A and radiance ``f Φ / A`` towards the camera; its footprint covers ``A cos θ_c / (d² Ω_pix)``
    camera px², over which it is spread (:func:`splat_footprints`), so the pixels sum to
    ``Σ f Φ cos θ_c / (d² Ω_pix)`` whatever the footprint's estimate.
    """
    import drjit as dr

    cfg = cfg or CausticStudyConfig()
    cam, proj = rig.left, rig.projector
    specular = np.array([s.material.kind in SPECULAR_KINDS for s in spec.shapes] + [False])
    wl, wts = _spectral_weights(rig, spectra)
    h, w = cam.height_px, cam.width_px
    c_cam = np.asarray(cam.centre_m, dtype=np.float64)
    c_proj = np.asarray(proj.centre_m, dtype=np.float64)

    # ---- direct light, exact at the camera's pixel centres: f cos θ_x I(θ) / d²
    vv, uu = np.mgrid[0:h, 0:w].astype(np.float64)
    dcam = _unit(np.stack([(uu - cam.cx_px) / cam.fx_px, (vv - cam.cy_px) / cam.fy_px, np.ones_like(uu)], -1).reshape(-1, 3))
    ray = _ray(c_cam, dcam, wl)
    si = scene.ray_intersect(ray)
    idx = _shape_index(scene, si)
    x = _np3(si.p)
    hit = idx >= 0
    recv = hit & ~specular[idx]
    with np.errstate(divide="ignore", invalid="ignore"):
        uvp = proj.project(x)
        in_frustum = recv & ((x - c_proj)[:, 2] > 0) & in_image(uvp, proj.width_px, proj.height_px)
    lit = visible_from(scene, c_proj, x, in_frustum)
    x_safe = np.where(lit[:, None], x, c_proj + np.array([0.0, 0.0, 1.0]))
    val, _ = _eval_f(si, si.bsdf(ray), -dcam, _unit(c_proj - x_safe), lit)
    rel = x_safe - c_proj
    dist2 = np.sum(rel * rel, -1)
    cos_p = rel[:, 2] / np.sqrt(dist2)
    direct = np.where(lit, (val @ wts) / (cos_p**3 * dist2), 0.0)

    uv_proj, flux = projector_grid(rig, cfg.projector_step_px)
    caustic, main, point, clamped = _splat_landing(scene, spec, rig, spectra, uv_proj, flux, cfg, bounce=True)
    out = CausticImages(
        direct=direct.reshape(h, w), caustic=caustic, direct_splat=None,
        flux_hit=float(flux * main.hit.sum()), flux_mirror=float(flux * main.mirror.sum()),
        flux_reflected=float(flux * main.reflectance.sum()),
        flux_caustic_seen=float(flux * main.reflectance[main.key >= 0].sum()),
        point_splat_share=point, clamped_share=clamped, mirror_pixels=int(np.sum(hit & specular[idx])),
    )
    if with_direct_splat:
        out.direct_splat = _splat_landing(scene, spec, rig, spectra, uv_proj, flux, cfg, bounce=False)[0]
    dr.sync_thread()
    return out


def caustic_figures(images: CausticImages, thresholds: Sequence[float] = (0.01, 0.1)) -> dict[str, Any]:
    """Per-scene figures of :func:`trace_caustics`'s images.

    ``lit_pixels``: pixels with direct projector light; ``share_lit_above_<t>``: of them, the share
    whose caustic exceeds t x their direct light; ``caustic_only_share``: pixels without direct
    light whose caustic exceeds 1 % of the median direct radiance, as a share of the lit pixels;
    ``energy_share``: Σ caustic / Σ (direct + caustic) over the image (the caustic's share of the
    projector light in the picture); ``mirror_flux_share``: the projector flux on smooth metals /
    the flux on any surface; ``reflected_seen_share``: of the flux the metals reflect, the share
    that lands where the camera sees it."""
    d, c = images.direct, images.caustic
    lit = d > 0
    n_lit = int(lit.sum())
    ratio = np.where(lit, c / np.where(lit, d, 1.0), 0.0)
    med = float(np.median(d[lit])) if n_lit else 0.0
    total = float(d.sum() + c.sum())
    fig: dict[str, Any] = {
        "lit_pixels": n_lit,
        "pixels": int(d.size),
        "mirror_pixels": images.mirror_pixels,
        "caustic_pixels": int(np.sum(c > 0)),
        "energy_share": float(c.sum()) / total if total > 0 else 0.0,
        "mirror_flux_share": images.flux_mirror / images.flux_hit if images.flux_hit > 0 else 0.0,
        "reflected_seen_share": images.flux_caustic_seen / images.flux_reflected if images.flux_reflected > 0 else 0.0,
        "caustic_only_pixels": int(np.sum(~lit & (c > 0.01 * med))) if n_lit else int(np.sum(c > 0)),
        "point_splat_share": images.point_splat_share,
        "clamped_share": images.clamped_share,
    }
    fig["caustic_only_share"] = fig["caustic_only_pixels"] / n_lit if n_lit else 0.0
    for t in thresholds:
        fig[f"share_lit_above_{t:g}"] = float(np.sum(lit & (ratio > t))) / n_lit if n_lit else 0.0
    return fig


def measure_sampled_scenes(cfg: CausticStudyConfig | None = None, overrides: Sequence[str] = ()) -> dict[str, Any]:
    """:func:`trace_caustics` over ``cfg.num_scenes`` scenes of the default config (plus
    ``overrides``, ``--set`` style), at ``cfg.resolution_scale``: per-scene figures
    (:func:`caustic_figures`) and their aggregate: the mean over scenes of each share, the pooled
    shares (pixel counts and light summed over all scenes), the largest per-scene share, and the
    number of scenes with a smooth metal (and with one in the projector's light)."""
    import time

    from synth.config import load_config
    from synth.pipeline import GenerationContext
    from synth.render.compile import compile_scene
    from synth.scene.sampler import sample_scene

    mi = mitsuba()
    cfg = cfg or CausticStudyConfig()
    ctx = GenerationContext.build(load_config(None, [f"rig.resolution_scale={cfg.resolution_scale!r}", *overrides]))
    white = np.ones((2, 2, 3), dtype=np.float32)
    per_scene: list[dict[str, Any]] = []
    sums: dict[Any, float] = {"direct": 0.0, "caustic": 0.0, "lit": 0, "only": 0, **{t: 0 for t in cfg.thresholds}}
    t0 = time.perf_counter()
    for seed in range(cfg.first_seed, cfg.first_seed + cfg.num_scenes):
        spec = sample_scene(ctx.cfg.scene, seed, ctx.scene_rig)
        scene = mi.load_dict(compile_scene(spec, ctx.rig, white, ctx.spectra, "projector", spp=1, max_depth=2,
                                           sampler="independent"))
        images = trace_caustics(scene, spec, ctx.rig, ctx.spectra, cfg)
        fig = caustic_figures(images, cfg.thresholds)
        fig["seed"] = seed
        fig["smooth_metals"] = sum(s.material.kind in SPECULAR_KINDS for s in spec.shapes)
        per_scene.append(fig)
        sums["direct"] += float(images.direct.sum())
        sums["caustic"] += float(images.caustic.sum())
        sums["lit"] += fig["lit_pixels"]
        sums["only"] += fig["caustic_only_pixels"]
        for t in cfg.thresholds:
            sums[t] += round(fig[f"share_lit_above_{t:g}"] * fig["lit_pixels"])
    keys = ["energy_share", "mirror_flux_share", "caustic_only_share", *[f"share_lit_above_{t:g}" for t in cfg.thresholds]]
    lit = sums["lit"]
    light = sums["direct"] + sums["caustic"]
    lit_by_mirror = [f for f in per_scene if f["mirror_flux_share"] > 0]
    agg: dict[str, Any] = {
        "scenes": len(per_scene),
        "scenes_with_smooth_metal": sum(f["smooth_metals"] > 0 for f in per_scene),
        "scenes_with_mirror_light": sum(f["mirror_flux_share"] > 0 for f in per_scene),
        "resolution": f"{ctx.rig.left.width_px}x{ctx.rig.left.height_px}",
        "projector_rays": len(projector_grid(ctx.rig, cfg.projector_step_px)[0]),
        "seconds": time.perf_counter() - t0,
        "mean": {k: float(np.mean([f[k] for f in per_scene])) for k in keys},
        "max": {k: float(np.max([f[k] for f in per_scene])) for k in keys},
        # over the scenes where a smooth metal is in the projector's light
        "mean_given_mirror_light": {k: float(np.mean([f[k] for f in lit_by_mirror])) if lit_by_mirror else 0.0 for k in keys},
        "pooled": {
            "energy_share": sums["caustic"] / light if light > 0 else 0.0,
            "caustic_only_share": sums["only"] / lit if lit else 0.0,
            **{f"share_lit_above_{t:g}": sums[t] / lit if lit else 0.0 for t in cfg.thresholds},
        },
    }
    return {"config": cfg.model_dump(mode="json"), "aggregate": agg, "per_scene": per_scene}


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m synth.studies.caustics [--num-scenes N] [--first-seed S] [--experiment] [--quick]``:
    the sampled-scene measurement (and, with ``--experiment``, the Mitsuba experiment) as JSON."""
    import argparse
    import json

    p = argparse.ArgumentParser(prog="python -m synth.studies.caustics", description=main.__doc__.split(":")[0])
    p.add_argument("--num-scenes", type=int, default=CausticStudyConfig().num_scenes)
    p.add_argument("--first-seed", type=int, default=0)
    p.add_argument("--experiment", action="store_true", help="also run the finite-aperture experiment")
    p.add_argument("--quick", action="store_true", help="the experiment without its 65536-spp renders")
    p.add_argument("--per-scene", action="store_true", help="print every scene's figures too")
    args = p.parse_args(argv)
    out: dict[str, Any] = {}
    if args.experiment:
        from synth.config import load_config
        from synth.pipeline import GenerationContext

        rig = GenerationContext.build(load_config(None)).rig
        out["experiment"] = [r.as_dict() for r in aperture_experiment(rig=rig, quick=args.quick)]
    res = measure_sampled_scenes(CausticStudyConfig(num_scenes=args.num_scenes, first_seed=args.first_seed))
    out["scenes"] = res if args.per_scene else {k: v for k, v in res.items() if k != "per_scene"}
    print(json.dumps(out, indent=2, default=float))
    return 0


if __name__ == "__main__":
    import sys

    sys.exit(main())
