"""Hand-made analytic scenes: the closed-form test planes (``scenes/plane_*.yaml``)."""

from __future__ import annotations

import math

from synth.scene.spec import AmbientSpec, MaterialSpec, SceneSpec, ShapeSpec, SpectrumSpec

__all__ = ["plane_scene", "slanted_edge_scene", "translation_matrix"]

def translation_matrix(x_m: float, y_m: float, z_m: float) -> list[list[float]]:
    """Row-major 4x4 translation."""
    return [
        [1.0, 0.0, 0.0, float(x_m)],
        [0.0, 1.0, 0.0, float(y_m)],
        [0.0, 0.0, 1.0, float(z_m)],
        [0.0, 0.0, 0.0, 1.0],
    ]


def plane_scene(
    z_m: float,
    baseline_m: float = 0.165,
    width_m: float = 3.0,
    height_m: float = 2.0,
    reflectance: float = 0.8,
    ambient_radiance_w_m2_sr_nm: float = 2e-4,
) -> SceneSpec:
    """The analytic scene: one fronto-parallel diffuse rectangle at depth ``z_m`` (every vertex
    has z == z_m exactly) centred between the cameras, flat reflectance, low D65 ambient."""
    wall = ShapeSpec(
        name="plane",
        kind="rectangle",
        params={"width_m": float(width_m), "height_m": float(height_m)},
        to_world=translation_matrix(0.5 * baseline_m, 0.0, z_m),
        material=MaterialSpec(
            kind="diffuse",
            reflectance=SpectrumSpec.flat(reflectance),
            label=f"flat:{reflectance:g}",
        ),
        role="background",
    )
    return SceneSpec(
        seed=0,
        shapes=[wall],
        ambient=AmbientSpec(illuminant="D65", radiance_w_m2_sr_nm=ambient_radiance_w_m2_sr_nm),
        notes=f"analytic scene: fronto-parallel Lambertian plane at z = {z_m:g} m, "
        f"{width_m:g} m x {height_m:g} m, reflectance {reflectance:g}",
    )


def slanted_edge_scene(
    z_m: float,
    angle_deg: float = 5.0,
    centre_m: tuple[float, float] = (0.0, 0.0),
    light_reflectance: float = 0.8,
    dark_reflectance: float = 0.1,
    size_m: float = 3.0,
) -> SceneSpec:
    """A slanted-edge card (ISO 12233) at depth ``z_m``: two coplanar fronto-parallel diffuse
    rectangles that meet exactly along a straight edge through ``centre_m`` (x, y at ``z_m``),
    tilted ``angle_deg`` from the vertical (clockwise in the image, whose v axis points down):
    the light half (``light_reflectance``) on the image's left, the dark half on its right. The
    edge is geometric (no texture filtering); every vertex has z == z_m exactly, no ambient light.

    The edge's unit normal in the image (u, v), pointing from light to dark, is
    ``(cos a, sin a)``.
    """
    a = math.radians(angle_deg)
    c, s = math.cos(a), math.sin(a)
    x0, y0 = float(centre_m[0]), float(centre_m[1])
    half = 0.5 * float(size_m)
    shapes = []
    for name, side, rho in (("card_light", -1.0, light_reflectance), ("card_dark", 1.0, dark_reflectance)):
        # the rectangle's centre half a width from the edge along its normal, rotated about z
        cx, cy = x0 + side * half * c, y0 + side * half * s
        to_world = [[c, -s, 0.0, cx], [s, c, 0.0, cy], [0.0, 0.0, 1.0, float(z_m)], [0.0, 0.0, 0.0, 1.0]]
        shapes.append(ShapeSpec(
            name=name, kind="rectangle", params={"width_m": float(size_m), "height_m": 2.0 * float(size_m)},
            to_world=to_world,
            material=MaterialSpec(kind="diffuse", reflectance=SpectrumSpec.flat(rho), label=f"flat:{rho:g}"),
            role="background"))
    return SceneSpec(
        seed=0, shapes=shapes, ambient=AmbientSpec(illuminant="D65", radiance_w_m2_sr_nm=0.0),
        notes=f"analytic scene: slanted-edge card at z = {z_m:g} m, edge through ({x0:g}, {y0:g}) m tilted "
              f"{angle_deg:g} deg, reflectances {light_reflectance:g} / {dark_reflectance:g}")
