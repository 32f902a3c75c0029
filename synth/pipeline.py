"""The wiring of the stages: config -> rig, pattern, spectra -> scene -> render -> camera images.

This is the one module that knows every stage (``tests/test_layout.py`` checks it): the stages
themselves are functions of arrays plus a typed config and never import each other beyond the
data flow, and the dataset writer (:mod:`synth.dataset.writer`) only lays out folders.

* :class:`GenerationContext`: everything the samples of one config share (the rig, the pattern
  and the projector's emitted image, the spectral tables, the camera set-ups), built once per
  process (:func:`context_for`);
* :func:`camera_setups`: what the camera stages of each camera need;
* :func:`render_and_develop`: one scene spec rendered (projector and ambient passes, GT) and
  developed into both cameras' images, from exactly what the pass files will hold (their
  encoding), so that a sweep of the stored passes reproduces the images bit for bit.
"""

from __future__ import annotations

import functools
import json
import time
from dataclasses import dataclass
from typing import Any
import numpy as np

from synth.camera.isp import ProjectorWhite
from synth.camera.pipeline import CameraImages, CameraSetup, develop_pair, resolve_illuminant
from synth.config import GenerateConfig, config_to_dict
from synth.errors import ConfigError, SynthError
from synth.io.passes import PASS_ENCODINGS, PASS_UNIT_PHOTONS, PassNoise, primary_channel_shares, stored_passes
from synth.render.compile import SpectralInputs
from synth.render.ground_truth import GroundTruthCheck, check_left_disparity
from synth.render.passes import RenderedSample, render_sample
from synth.rig.geometry import StereoRig, build_rig
from synth.rig.pattern import Pattern, make_pattern
from synth.scene.config import SceneRig, projector_mean_emission
from synth.scene.spec import SceneSpec

__all__ = ["GenerationContext", "camera_setups", "context_for", "render_and_develop"]


def camera_setups(cfg: GenerateConfig, rig: StereoRig) -> tuple[CameraSetup, CameraSetup]:
    """What the camera stages of each camera need (:class:`synth.camera.pipeline.CameraSetup`):
    lens, sensor, ISP, the rig's QE table and the projector's post-render parts (its per-primary
    gains and colour sequence)."""
    cam = cfg.camera
    sensors, isps, lenses = cam.sensors(), cam.isps(), cam.lenses()
    proj = cfg.rig.projector
    return tuple(CameraSetup(rig.cameras[i], lenses[i], sensors[i], isps[i], cfg.rig.camera_qe,  # type: ignore[return-value]
                             tuple(proj.response.gain), proj.sequence)
                 for i in range(2))


def _stage(key: str, fn, *args):
    """Run one stage builder; a value that validated but that the stage cannot use (a bound the
    stage's config lacks) becomes a :class:`ConfigError` naming the section, not a traceback."""
    try:
        return fn(*args)
    except SynthError:
        raise
    except (ValueError, TypeError, ArithmeticError, OverflowError, MemoryError) as exc:
        raise ConfigError(f"{key}: the values validated but cannot be used ({type(exc).__name__}: {exc})") from None


@dataclass(frozen=True)
class GenerationContext:
    """Everything shared by the samples of one dataset (built once per process)."""

    cfg: GenerateConfig
    rig: StereoRig
    pattern: Pattern
    spectra: SpectralInputs

    @classmethod
    def build(cls, cfg: GenerateConfig) -> GenerationContext:
        from synth.limits import check_sizes, check_table_name
        from synth.rig.spectra import WAVELENGTH_GRID_NM, camera_qe, projector_spds

        check_sizes(cfg)
        check_table_name(cfg.rig.camera_qe, "rig.camera_qe")
        check_table_name(cfg.rig.projector.spds, "rig.projector.spds")
        pattern = _stage("pattern", make_pattern, cfg.pattern, cfg.rig.projector.response)
        rig = _stage("rig", build_rig, cfg.rig, cfg.pattern.width_px, cfg.pattern.height_px)
        qe = _stage("rig.camera_qe", camera_qe, cfg.rig.camera_qe)
        spd = _stage("rig.projector.spds", projector_spds, cfg.rig.projector.spds)
        grid = np.asarray(WAVELENGTH_GRID_NM)
        if not (np.array_equal(qe.wavelength_nm, grid) and np.array_equal(spd.wavelength_nm, grid)):
            raise ConfigError("rig.camera_qe / rig.projector.spds must lie on the 5 nm grid 360..830 nm")
        if cfg.rig.projector.sequence.renders_bitplanes:
            _check_bitplane_exposure(cfg)
        if any(cfg.rig.projector.optics.lens_offset):
            _check_projector_lights_the_views(cfg, rig)
        return cls(cfg, rig, pattern, SpectralInputs(grid, np.asarray(qe.values), np.asarray(spd.values)))

    @property
    def projector_white(self) -> ProjectorWhite:
        """The projector's actual full white (its primaries at the average powers they emit at
        full drive, times the device's per-primary gains), the illuminant of
        ``camera.wb_illuminant: projector``."""
        gain = self.cfg.rig.projector.response.gain
        return ProjectorWhite(self.cfg.rig.projector.spds,
                              tuple(float(p) * float(g) for p, g in zip(self.rig.projector.power_w, gain)))

    @functools.cached_property
    def primary_channel_shares(self) -> np.ndarray:
        """``w_ck`` [3, 3] of :func:`synth.io.passes.primary_channel_shares` for this rig's spectra."""
        from synth.render.compile import qe_bands

        return primary_channel_shares(qe_bands(self.spectra), self.spectra.projector_spd, self.spectra.wavelength_nm)

    def pass_split(self) -> dict:
        """The keyword arguments of the projector pass's primary split (``export.primary_split``)."""
        return {"split": self.cfg.export.primary_split, "channel_shares": self.primary_channel_shares}

    def pass_storage(self, camera: int, projector: bool) -> dict[str, Any]:
        """The keyword arguments of :func:`synth.io.passes.write_pass` / ``stored_passes`` for one
        camera's pass: the encoding (``export.pass_encoding``), the projector's primary split, and
        for ``half_noise_matched`` the camera's noise at the dataset's exposure
        (:meth:`pass_noise`)."""
        ex = self.cfg.export
        kw: dict[str, Any] = {"encoding": ex.pass_encoding}
        if projector:
            kw.update(self.pass_split())
        if PASS_ENCODINGS.get_method(ex.pass_encoding, key="export.pass_encoding").needs_noise:
            kw["noise"] = self.pass_noise(camera)
        return kw

    def pass_noise(self, camera: int) -> PassNoise:
        """The temporal noise camera ``camera`` adds to a pass value: mean electrons per stored unit
        at the exposure cap (``camera.sensor.exposure_s``) through the camera's etendue, and its
        dark noise (gains of 1, no vignetting or blur: what the pass would give on axis)."""
        setup = self.camera_setups()[camera]
        return PassNoise(setup.etendue_m2_sr * setup.sensor.exposure_s * PASS_UNIT_PHOTONS, setup.sensor.dark_noise_e,
                         self.cfg.export.pass_noise_fraction)

    @functools.cached_property
    def projector_image(self) -> np.ndarray:
        """What the projector emits per primary, relative to its full white, float32 [H, W, 3]:
        the pattern's drive shown at ``rig.projector.bit_depth``, then the response curve and black
        level (:func:`synth.rig.projector.displayed_emission`; the pattern itself for the linear
        model with a continuous drive).
        The rendered passes carry this light; the per-primary gains and the colour sequence scale
        the passes afterwards."""
        from synth.rig.projector import displayed_emission

        return displayed_emission(self.pattern.rgb, self.cfg.rig.projector)

    def sample_projector_image(self, sample_seed: int) -> np.ndarray:
        """The emitted image the projector pass of one sample renders: :attr:`projector_image`,
        except for the sequence model ``dlp_bitplane``, where each pixel carries the light its
        bit-planes send during this sample's exposure (the fixed ``camera.sensor.exposure_s``,
        from the sample's start phase: :func:`synth.rig.projector.bitplane_emission`)."""
        seq = self.cfg.rig.projector.sequence
        if not seq.renders_bitplanes:
            return self.projector_image
        from synth.camera.pipeline import sequence_start_phase
        from synth.rig.projector import bitplane_emission

        black = self.cfg.rig.projector.response.black_level
        return bitplane_emission(self.bitplane_levels, seq, black, self.cfg.camera.sensors()[0].exposure_s,
                                 sequence_start_phase(sample_seed, seq))

    @functools.cached_property
    def bitplane_levels(self) -> np.ndarray:
        """The DMD level of each pixel and primary (``dlp_bitplane``), from the displayed light."""
        from synth.rig.projector import emission_to_bitplane_level

        b = self.cfg.rig.projector.response.black_level
        return emission_to_bitplane_level((self.projector_image.astype(np.float64) - b) / (1.0 - b),
                                          self.cfg.rig.projector.sequence)

    @functools.cached_property
    def quantisation_phase_error_rad(self) -> float | None:
        """The closed-form RMS phase error the displayed drive's bit depth adds
        (:func:`synth.rig.projector.quantisation_phase_error_rad`; None for a continuous drive)."""
        from synth.rig.projector import quantisation_phase_error_rad

        bits = self.cfg.rig.projector.bit_depth
        if bits is None:
            return None
        p = self.cfg.pattern
        return quantisation_phase_error_rad(bits, self.cfg.rig.projector.response, p.a, p.b, p.precompensate)

    @functools.cached_property
    def quantisation_phase_error_pattern_rad(self) -> float | None:
        """The RMS phase error the bit depth adds on this pattern's own pixels: the three-step phase
        of the emitted image at ``rig.projector.bit_depth`` minus that of the continuous drive
        (the pattern's phases are a finite set, e.g. 16 for the default fringe permutation, so this
        differs from the uniform-error closed form :attr:`quantisation_phase_error_rad`)."""
        from synth.camera.ppn import rgb_to_wrapped_phase
        from synth.rig.projector import drive_to_emission

        if self.cfg.rig.projector.bit_depth is None:
            return None
        cont = drive_to_emission(self.pattern.rgb, self.cfg.rig.projector.response)
        d = (rgb_to_wrapped_phase(self.projector_image.astype(np.float64))
             - rgb_to_wrapped_phase(np.asarray(cont, dtype=np.float64)))
        d = np.angle(np.exp(1j * np.asarray(d, dtype=np.float64)))
        return float(np.sqrt(np.mean(d * d)))

    def camera_setups(self) -> tuple[CameraSetup, CameraSetup]:
        return camera_setups(self.cfg, self.rig)

    @functools.cached_property
    def scene_rig(self) -> SceneRig:
        """The scene sampler's view of this rig and pattern (:class:`synth.scene.config.SceneRig`):
        ``sample_scene(ctx.cfg.scene, seed, ctx.scene_rig)``."""
        return SceneRig.from_rig(self.rig, projector_mean_emission(self.projector_image,
                                                                   self.rig.projector.centre_relative_illumination()),
                                 self.cfg.rig.camera_qe, self.cfg.rig.projector.spds)


def _check_bitplane_exposure(cfg: GenerateConfig) -> None:
    """``dlp_bitplane`` renders the light of one exposure window, so the exposure must be known
    before the render: fixed (no auto exposure) and the same for both cameras (triggered
    together), and long enough to hold a whole bit-plane."""
    from synth.rig.projector import bitplane_exposure

    sensors = cfg.camera.sensors()
    if any(s.auto_exposure for s in sensors):
        raise ConfigError("rig.projector.sequence.model: dlp_bitplane renders one exposure's bit-planes and needs a "
                          "fixed exposure: set camera.sensor.auto_exposure: false (and camera.sensor.exposure_s)")
    if sensors[0].exposure_s != sensors[1].exposure_s:
        raise ConfigError(f"rig.projector.sequence.model: dlp_bitplane needs one exposure for both cameras, got "
                          f"camera.sensor.exposure_s {sensors[0].exposure_s} and {sensors[1].exposure_s} (right)")
    bitplane_exposure(cfg.rig.projector.sequence, sensors[0].exposure_s, 0.0)


def _check_projector_lights_the_views(cfg: GenerateConfig, rig: StereoRig) -> None:
    """A lens offset moves the projected image; refuse one that leaves no part of the left
    camera's view lit anywhere in the working range (``scene.z_range_m``)."""
    p, cam = rig.projector, rig.left
    cx, cy = p.principal_point_px
    for z in cfg.scene.z_range_m:
        # the image's and the view's rectangles on the plane at depth z (rig frame)
        px0, px1 = (p.centre_m[0] + z * (u - cx) / p.fx_px for u in (-0.5, p.width_px - 0.5))
        py0, py1 = (p.centre_m[1] + z * (v - cy) / p.fx_px for v in (-0.5, p.height_px - 0.5))
        vx0, vx1 = (z * (u - cam.cx_px) / cam.fx_px for u in (-0.5, cam.width_px - 0.5))
        vy0, vy1 = (z * (v - cam.cy_px) / cam.fy_px for v in (-0.5, cam.height_px - 0.5))
        if min(px1, vx1) > max(px0, vx0) and min(py1, vy1) > max(py0, vy0):
            return
    raise ConfigError(f"rig.projector.optics.lens_offset: {list(cfg.rig.projector.optics.lens_offset)} moves the "
                      f"projected image out of the left camera's view at every depth of scene.z_range_m "
                      f"{list(cfg.scene.z_range_m)}: nothing would be lit")


_CONTEXTS: dict[str, GenerationContext] = {}


def context_for(cfg: GenerateConfig) -> GenerationContext:
    """:meth:`GenerationContext.build` of a config, built once per process and config (sweeps,
    pool workers and on-the-fly development call it per sample)."""
    key = json.dumps(config_to_dict(cfg), sort_keys=True)  # not written anywhere: a cache key
    ctx = _CONTEXTS.get(key)
    if ctx is None:
        if len(_CONTEXTS) >= 16:
            _CONTEXTS.pop(next(iter(_CONTEXTS)))
        ctx = _CONTEXTS[key] = GenerationContext.build(cfg)
    return ctx


def render_and_develop(ctx: GenerationContext, spec: SceneSpec, seed: int
                       ) -> tuple[RenderedSample, GroundTruthCheck, tuple[CameraImages, CameraImages]]:
    """Render a spec and develop its images; the GT check is returned (``require_passed`` of
    :mod:`synth.render.ground_truth` refuses a failed one)."""
    rendered = render_sample(spec, ctx.rig, ctx.sample_projector_image(seed), ctx.spectra, ctx.cfg.render, seed,
                             lenses=ctx.cfg.camera.lenses())
    check = check_left_disparity(ctx.rig, rendered.gt[0], ctx.cfg.render.gt_tolerance_px, rendered.gt[1])
    t0 = time.perf_counter()
    # develop from exactly what the pass files hold (their encoding), so a sweep reproduces it
    ex = ctx.cfg.export
    proj, amb = [], []
    for i in range(2):
        prim = rendered.projector_primaries[i] if (ex.write_projector_primaries and rendered.projector_primaries) else None
        proj.append(stored_passes(rendered.projector[i], prim, **ctx.pass_storage(i, projector=True)))
        amb.append(stored_passes(rendered.ambient[i], None, **ctx.pass_storage(i, projector=False)))
    illum = resolve_illuminant(ctx.cfg.camera.wb_illuminant, spec.ambient.illuminant, ctx.projector_white)
    images = develop_pair((proj[0].total, proj[1].total), (amb[0].total, amb[1].total), ctx.camera_setups(),
                          ctx.cfg.ppn, illum, seed, (proj[0].primaries, proj[1].primaries),
                          (rendered.gt[0].depth_m, rendered.gt[1].depth_m), (rendered.gt[0].lit, rendered.gt[1].lit))
    rendered.timing_s["camera_pipeline_s"] = time.perf_counter() - t0
    return rendered, check, images

