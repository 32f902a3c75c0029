"""The config of the render stage (:class:`RenderConfig`): Monte Carlo samples, samplers, the
spectral split of the passes, path lengths. Plain typed data, importable without Mitsuba; the
spectral methods are checked against :mod:`synth.render.compile`'s registries when a config is
validated. Everything here acts at render time.
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field, model_validator

from synth.config_base import RegistryName, StrictModel

__all__ = ["RenderConfig", "SamplerName"]

SamplerName = Literal["ldsampler", "multijitter", "orthogonal", "stratified", "independent", "grid"]


class RenderConfig(StrictModel):
    """Monte Carlo settings (the noise budget: ``python -m synth.bench.noise``, the ``noise`` section
    of ``make bench``). The projector pass carries the signal and most of the render noise: a
    camera pixel straddles speckle-cell edges (at 1/3 resolution nearly all do). The defaults put
    its samples where that noise is made: a deterministic ``grid`` of sample positions with the
    ``box`` pre-filter of the pattern (each sample integrates its stratum's footprint exactly:
    on a fronto-parallel plane a 16 x 16 grid matches a 32 x 32 one to 1e-5), one ``primary``
    render per LED (each ray's wavelengths stratified across the line), direct light only.
    Measured on 3 sampled scenes at 640x400 against a converged reference (1024 spp; phase RMS on
    lit, modulated pixels): 0.032 rad for 16 multi-jittered samples with the point lookup (one
    joint render), 0.017 for a 4 x 4 grid with the box filter (joint), 0.0076 for the default.
    The ambient pass, a smooth 3-30 % of the signal, is rendered with direct light (one
    three-band render per camera)."""

    projector_spp: int = Field(16, ge=1, le=4096, description="samples per pixel, projector pass (per render)")
    ambient_spp: int = Field(16, ge=1, le=4096, description="samples per pixel, ambient pass (per render)")
    sampler: SamplerName = Field(
        "multijitter", description="Mitsuba sampler for the radiance passes. 'multijitter' (correlated "
        "multi-jittered) is the default: 'ldsampler' draws every 2-D dimension from one scrambled (0,2) point "
        "set, only permuted, which correlates the thin lenses' aperture samples with the pixel samples and "
        "biases defocus (measured: a thin-lens projector's blur came out 25 % too weak)")
    projector_sampler: SamplerName | None = Field(
        "grid", description="sampler of the projector pass (None: 'sampler'). 'grid' (the non-jittered "
        "stratified sampler: the strata's centres) with projector_filter 'box' integrates each pixel's footprint "
        "on a fronto-parallel surface exactly, so the pass carries almost no Monte Carlo noise; only slanted "
        "surfaces and curvature leave a small deterministic quadrature error")
    projector_max_depth: int = Field(
        2, ge=2, le=64, description="path length in the projector pass (2 = direct light only, the default; 3 adds "
        "one interreflection, at a cost in noise: measured on a sampled scene with glossy objects, 0.2 rad of phase "
        "noise from the interreflections at 4 spp, against 0.016 rad for the direct light at 64; see "
        "projector_indirect_spp)")
    projector_indirect_spp: int | None = Field(
        None, ge=1, le=4096, description="with projector_max_depth > 2: render the interreflections apart, at "
        "this sample count (the path tracer at projector_max_depth minus the path tracer at depth 2, same seed: "
        "the direct light cancels exactly), and the direct light with the cheap direct integrator at "
        "projector_spp; None: one path tracer at projector_spp for both")
    ambient_light_samples: int = Field(
        1, ge=1, le=64, description="emitter and BSDF samples (each, MIS-combined) per camera sample of the ambient "
        "pass's direct light: more shadow rays per camera ray, where the ambient's Monte Carlo noise comes from "
        "(the visibility of the environment and the area lights)")
    ambient_max_depth: int = Field(
        2, ge=2, le=64, description="path length in the ambient pass (2 = direct light only, the default: ambient interreflections are a small, smooth term)"
    )
    projector_spectral: RegistryName("synth.render.compile:PROJECTOR_SPECTRAL_METHODS") = Field(
        "primary",
        description="how the projector pass is split into renders (synth.render.compile): 'primary' (3 per "
        "camera, one per LED with a three-band film: each ray's four wavelengths stratified across the LED line; "
        "the default), 'exact' (9 per camera, primary x channel: no spectral noise at all), 'joint' (1 per "
        "camera, a 10-band film, one wavelength per LED line and ray: at speckle edges which wavelength meets "
        "which sub-pixel position matters, 3x the phase error of 'primary' at the same samples), 'factorised' "
        "(3 per camera; up to ~5 % bias on saturated colours) or 'joint_factorised' (1 per camera, 4 bands; "
        "its factorisation bias, 0.015 rad of phase on sampled scenes, exceeds the noise budget). Measured on "
        "3 sampled scenes at 640x400 with a 4 x 4 grid, phase against a converged reference: exact 0.0062 rad, "
        "primary 0.0076, joint 0.017")
    ambient_spectral: RegistryName("synth.render.compile:AMBIENT_SPECTRAL_METHODS") = Field(
        "joint", description="how the ambient pass is split into renders: 'channel' (3 per camera, one per "
        "camera channel) or 'joint' (1 per camera, a three-band film); see synth.render.compile")
    projector_filter: Literal["nearest", "bilinear", "box"] = Field(
        "box", description="lookup of the projector pattern: 'box' (the exact average of the pixel-constant "
        "pattern over the footprint of one sample's stratum, 0.5 fx_p/fx_c/sqrt(spp) projector px each side on "
        "a fronto-parallel surface: the strata tile the camera pixel, so the pixel's integral is kept and the "
        "cell edges no longer jump between samples; the default), 'nearest' (each projector pixel a constant "
        "square: a point lookup) or 'bilinear' (the average over a one-projector-pixel box: more blur)")
    gt_tolerance_px: float = Field(0.01, gt=0, le=1.0, description="largest allowed GT check error (px): the left "
        "disparity reprojected into the right view, and Mitsuba's own hit points against the pixel-centre rays of "
        "both views (on ill-conditioned triangles: 16x their float32 error, see synth.render.ground_truth)")

    @property
    def projector_sampler_name(self) -> str:
        return self.projector_sampler or self.sampler

    @model_validator(mode="after")
    def _check_sample_counts(self) -> "RenderConfig":
        spps = {"projector_spp": (self.projector_sampler_name, self.projector_spp),
                "ambient_spp": (self.sampler, self.ambient_spp)}
        if self.projector_indirect_spp is not None:
            spps["projector_indirect_spp"] = (self.projector_sampler_name, self.projector_indirect_spp)
        for key, (sampler, n) in spps.items():
            if sampler == "ldsampler" and (n < 4 or n & (n - 1) or (n.bit_length() - 1) % 2):
                raise ValueError(f"{key}={n}: the {sampler} sampler needs a power of four >= 4 (4, 16, 64, ...)")
            if sampler in ("stratified", "orthogonal", "grid", "multijitter"):
                r = int(round(n**0.5))
                if r * r != n:
                    # Mitsuba would round it up silently (multijitter: to a near product, e.g. 32 -> 35)
                    raise ValueError(f"{key}={n}: the {sampler} sampler needs a square number (4, 9, 16, 25, 36, ...)")
                if sampler == "grid" and r % 2:
                    # measured on 3 sampled scenes against a converged reference: odd grids are
                    # far off (3 x 3: 0.083 rad, 5 x 5: 0.031, 1 x 1: 1.5 rad, every ray at the same
                    # wavelengths) where 2 x 2 is 0.038 and 4 x 4 0.017 rad
                    raise ValueError(f"{key}={n}: the grid sampler needs an even square (4, 16, 36, 64, ...)")
        return self
