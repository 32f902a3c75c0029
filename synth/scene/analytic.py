"""Hand-made analytic scenes: the closed-form test planes (``scenes/plane_*.yaml``)."""

from __future__ import annotations

from synth.scene.spec import AmbientSpec, MaterialSpec, SceneSpec, ShapeSpec, SpectrumSpec

__all__ = ["plane_scene", "translation_matrix"]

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
