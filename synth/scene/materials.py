"""Material sampling: physically described BSDFs with spectral reflectances and textures.

:func:`sample_material` draws a :class:`~synth.scene.spec.MaterialSpec` from a
:class:`~synth.scene.config.SceneSamplerConfig`:

* reflectance source (:data:`REFLECTANCE_SOURCES`): ``colorchecker`` (colour-science's measured
  patches), ``munsell`` (renotation colours through ``colour.XYZ_to_sd``, Otsu 2018) or
  ``random`` (smooth random spectra, :func:`synth.rig.spectra.smooth_random_reflectance`);
* albedo class: ``dark`` (scaled so that max ρ < 0.05), ``bright`` (scaled to max ρ = 0.9..0.95)
  or as drawn;
* BSDF: ``diffuse`` (Lambertian), ``roughplastic`` (glossy), ``roughconductor`` (measured metal
  IOR, GGX α), ``conductor`` (smooth metal, specular);
* optional procedural texture (:class:`~synth.scene.spec.TextureSpec`) mixing the reflectance
  with a second one drawn the same way.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from synth.rig import spectra
from synth.registry import Registry
from synth.scene.config import SceneSamplerConfig
from synth.scene.spec import MaterialSpec, SpectrumSpec, TextureSpec

__all__ = ["REFLECTANCE_SOURCES", "SamplerConfig", "sample_reflectance", "sample_material"]

#: The scene sampler's config (its module validates names against the registries of this module and
#: of :mod:`synth.scene.layouts` only when a config is validated, so both can import it).
SamplerConfig = SceneSamplerConfig

ReflectanceSource = Callable[[SamplerConfig, np.random.Generator], tuple[np.ndarray, np.ndarray, str]]
#: source -> ``fn(cfg, rng) -> (wavelength_nm, reflectance, label)``
REFLECTANCE_SOURCES: Registry[ReflectanceSource] = Registry("reflectance source")


@REFLECTANCE_SOURCES.register("colorchecker")
def _colorchecker(cfg: SamplerConfig, rng: np.random.Generator):
    names = spectra.patch_names(cfg.colorchecker_chart)
    patch = names[int(rng.integers(0, len(names)))]
    wl, r = spectra.colorchecker_reflectance(patch, cfg.colorchecker_chart)
    return wl, r, f"colorchecker:{patch}"


@REFLECTANCE_SOURCES.register("munsell")
def _munsell(cfg: SamplerConfig, rng: np.random.Generator):
    names = spectra.munsell_names()
    name = names[int(rng.integers(0, len(names)))]
    wl, r = spectra.munsell_reflectance(name)
    return wl, r, f"munsell:{name}"


@REFLECTANCE_SOURCES.register("random")
def _random(cfg: SamplerConfig, rng: np.random.Generator):
    wl, r = spectra.smooth_random_reflectance(rng)
    return wl, r, "random"


def sample_reflectance(cfg: SamplerConfig, rng: np.random.Generator, albedo: str = "as_drawn") -> tuple[SpectrumSpec, str]:
    """A reflectance spectrum and its label (``source:name[,dark|bright]``)."""
    if rng.uniform() < cfg.p_colorchecker:
        source = "colorchecker"
    elif rng.uniform() < cfg.p_munsell:
        source = "munsell"
    else:
        source = "random"
    wl, r, label = REFLECTANCE_SOURCES.get_method(source)(cfg, rng)
    r = np.clip(np.asarray(r, float), 0.0, 1.0)
    peak = max(float(r.max()), 1e-6)
    if albedo == "dark":
        r = r * (rng.uniform(0.01, 0.045) / peak)
        label += ",dark"
    elif albedo == "bright":
        r = r * (rng.uniform(0.9, 0.95) / peak)
        label += ",bright"
    return SpectrumSpec.from_arrays(wl, np.clip(r, 0.0, 1.0)), label


def _sample_texture(cfg: SamplerConfig, rng: np.random.Generator, mapping: str) -> TextureSpec:
    kind = cfg.texture_kinds[int(rng.integers(0, len(cfg.texture_kinds)))]
    refl_b, _ = sample_reflectance(cfg, rng)
    lo, hi = cfg.texture_period_m
    return TextureSpec(
        kind=kind,
        reflectance_b=refl_b,
        period_m=round(float(np.exp(rng.uniform(np.log(lo), np.log(hi)))), 6),
        mapping=mapping,
        angle_deg=round(float(rng.uniform(0.0, 180.0)), 3),
        duty=round(float(rng.uniform(0.3, 0.7)), 4),
        seed=int(rng.integers(0, 2**31 - 1)),
    )


def sample_material(
    cfg: SamplerConfig, rng: np.random.Generator, allow_glossy: bool = True, mapping: str = "box"
) -> MaterialSpec:
    """Draw one material (background surfaces pass ``allow_glossy=False``: Lambertian only,
    still possibly dark, bright or textured, ``mapping="planar"``)."""
    u = rng.uniform()
    albedo = "dark" if u < cfg.p_dark else ("bright" if u < cfg.p_dark + cfg.p_bright else "as_drawn")
    refl, label = sample_reflectance(cfg, rng, albedo)
    texture = _sample_texture(cfg, rng, mapping) if rng.uniform() < cfg.p_texture else None
    if texture is not None:
        label += f",texture:{texture.kind}"
    v = rng.uniform()
    if allow_glossy and v < cfg.p_conductor:
        metals = cfg.conductor_materials
        metal = metals[int(rng.integers(0, len(metals)))]
        specular = rng.uniform() < cfg.p_specular_given_conductor
        tint = SpectrumSpec.flat(1.0)
        kind = "conductor" if specular else "roughconductor"
        alpha = round(float(rng.uniform(*cfg.conductor_alpha_range)), 6)
        return MaterialSpec(kind=kind, reflectance=tint, alpha=alpha, conductor=metal,
                            label=f"metal:{metal}" + (",specular" if specular else ""), texture=None)
    if allow_glossy and v < cfg.p_conductor + cfg.p_roughplastic:
        alpha = round(float(rng.uniform(*cfg.alpha_range)), 6)
        return MaterialSpec(kind="roughplastic", reflectance=refl, alpha=alpha, label=label, texture=texture)
    return MaterialSpec(kind="diffuse", reflectance=refl, label=label, texture=texture)
