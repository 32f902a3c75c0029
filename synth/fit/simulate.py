"""``synth fit simulate``: the capture protocol rendered through the whole pipeline.

The scenes are the protocol's: a white matte plane (:func:`synth.scene.analytic.plane_scene`) for
the photon transfer, the response curves and the fringes, a slanted-edge card
(:func:`synth.scene.analytic.slanted_edge_scene`) at each depth, the same plane under a uniform
ambient light for the flat field, and nothing for the capped-lens darks. Every frame goes
through what ``synth generate`` runs: a Mitsuba render of the projector (its response curve and
black level in the emitted image, its lens in the render), then the camera's optics, sensor and ISP
(:mod:`synth.camera`); the frames are written as a real camera gives them (16-bit PNG of the raw
Bayer mosaic, and an 8-bit PNG through the ISP for looking at).

Rendering is linear in light, which the protocol exploits (as :mod:`synth.studies.graycode`
does): a uniform display of drive ``d`` emits ``e_k(d)`` of each primary (the response curve and
black level, :func:`synth.rig.projector.drive_to_emission`), so a plane under any uniform display
is ``Σ_k e_k(d)·P_k`` with ``P_k`` one render of the plane under each primary at full emission
(the per-primary split of the projector pass), and the lens (:func:`synth.camera.optics.
optical_image`, linear in the light) runs once per ``P_k``. The fringes are rendered frame by
frame (the projector's defocus acts on them). The edge and fringe frames are rendered over a
central window of the image (the fitter reads the middle of it), the rest of those frames is black.

The same code re-simulates a capture set with the fitted parameters for the closure
(:mod:`synth.fit.closure`): exposures, depths and displays are then taken from ``captures.yaml``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from synth.camera.isp import process_raw
from synth.camera.optics import optical_image, optics_plan
from synth.camera.sensor import crosstalk_matrix, passes_to_electrons, simulate_raw
from synth.config import GenerateConfig, config_from_dict, config_to_dict, merge_into, nest
from synth.fit.captures import Capture, CapturesFile
from synth.fit.protocol import ProtocolSettings, captures_template, fringe_drive, fringe_name
from synth.rig.projector import drive_to_emission

__all__ = ["SimulatedFrame", "apply_overlay", "simulate_protocol", "window_px"]

#: the rendered window of edge and fringe frames: a square of this fraction of the image width
WINDOW_FRACTION = 0.25
#: ambient radiance of the flat field's uniform light (W m^-2 sr^-1 nm^-1 at 560 nm)
FLAT_RADIANCE = 2e-4
#: samples per pixel of the slanted-edge renders (multi-jittered: an unbiased pixel integral at the edge)
EDGE_SPP = 64
FLAT_SPP = 64


def apply_overlay(cfg: GenerateConfig, overlay: dict[str, Any]) -> GenerateConfig:
    """``cfg`` with a dotted-key overlay merged in (as ``--set-file`` does)."""
    data = config_to_dict(cfg)
    for key, value in overlay.items():
        merge_into(data, nest(key.split("."), value))
    return config_from_dict(data, "")


def window_px(width_px: int, height_px: int) -> tuple[int, int, int, int]:
    """(x0, y0, w, h) of the rendered window of edge and fringe frames (centred, even size)."""
    n = max(16, 2 * int(round(WINDOW_FRACTION * width_px / 2)))
    n = min(n, 2 * (min(width_px, height_px) // 2))
    return (width_px - n) // 2, (height_px - n) // 2, n, n


@dataclass
class SimulatedFrame:
    """One simulated frame: its capture entry (with the settings used), the raw mosaic and, for
    the first frame of each setting, the ISP's 8-bit image."""

    capture: Capture
    raw: np.ndarray  # uint16 [H, W]
    rgb: np.ndarray | None  # uint8 [H, W, 3]


def _seed(seed: int, *keys: int) -> int:
    return int(np.random.SeedSequence([int(seed), 23, *keys]).generate_state(1, dtype=np.uint32)[0])


def _paste(window: np.ndarray, shape: tuple[int, int], win: tuple[int, int, int, int]) -> np.ndarray:
    x0, y0, w, h = win
    out = np.zeros((*window.shape[:-3], *shape, 3), np.float32)
    out[..., y0:y0 + h, x0:x0 + w, :] = window
    return out


class _Renderer:
    """Renders the protocol's scenes for one config (the left camera only)."""

    def __init__(self, cfg: GenerateConfig, seed: int) -> None:
        from synth.pipeline import GenerationContext

        self.cfg = cfg
        self.seed = seed
        self.ctx = GenerationContext.build(cfg)
        cam = self.ctx.rig.left
        self.shape = (cam.height_px, cam.width_px)
        self.full = (0, 0, cam.width_px, cam.height_px)
        self.win = window_px(cam.width_px, cam.height_px)
        self.render_s = 0.0
        self.renders = 0
        p = cfg.pattern
        self.white = np.ones((p.height_px, p.width_px, 3), np.float32)
        # a fronto-parallel plane under a pixel-constant slide: the grid sampler with the box
        # pre-filter integrates each pixel exactly in space, so 2 x 2 samples do what 4 x 4 do (the
        # bands' spectral quadrature is corrected in uniform(); a fringe's is the same at every depth)
        self.plane_render = cfg.render.model_copy(update={"projector_sampler": "grid", "projector_spp": 4,
                                                          "projector_filter": "box", "projector_max_depth": 2})

    def _projector(self, spec, image: np.ndarray, crop, render_cfg, key: tuple[int, ...]):
        from synth.render.passes import render_projector_crop

        t0 = time.perf_counter()
        total, split = render_projector_crop(spec, self.ctx.rig, image, self.ctx.spectra, render_cfg,
                                             _seed(self.seed, *key), crop, 0, self.cfg.camera.lenses(), True)
        self.render_s += time.perf_counter() - t0
        self.renders += 1
        return total, split

    def uniform(self, z: float) -> np.ndarray:
        """The plane at z under each primary at full emission, [3, H, W, 3]. The 2 x 2 grid is
        exact in space but evaluates every pixel's bands at the same few wavelengths, which biases
        the channel shares of a primary by up to 26 % of the small ones (measured at 4 spp; 10 % at
        the default 16); a 16 x 16 grid over a central window (shares within 1e-4 of the closed
        form) rescales each primary's channels to the exact band integrals."""
        from synth.scene.analytic import plane_scene

        spec = plane_scene(z, self.ctx.rig.baseline_m, ambient_radiance_w_m2_sr_nm=0.0)
        _, split = self._projector(spec, self.white, self.full, self.plane_render, (1, int(z * 1000)))
        x0, y0, w, h = self.win
        n = max(8, w // 3)
        crop = (x0 + (w - n) // 2, y0 + (h - n) // 2, n, n)
        fine = self.plane_render.model_copy(update={"projector_spp": 256})
        _, exact = self._projector(spec, self.white, crop, fine, (5, int(z * 1000)))
        cx, cy = crop[0], crop[1]
        coarse = split[:, cy:cy + n, cx:cx + n].mean(axis=(1, 2), dtype=np.float64)
        factor = exact.mean(axis=(1, 2), dtype=np.float64) / np.maximum(coarse, 1e-30)
        return (split * factor[:, None, None, :].astype(np.float32)).astype(np.float32)

    def edge(self, z: float, angle_deg: float) -> np.ndarray:
        from synth.scene.analytic import slanted_edge_scene

        cam = self.ctx.rig.left
        rc = self.cfg.render.model_copy(update={"projector_sampler": "multijitter", "projector_spp": EDGE_SPP})
        # the edge through the left camera's optical axis
        spec = slanted_edge_scene(z, angle_deg, (cam.centre_m[0], cam.centre_m[1]))
        _, split = self._projector(spec, self.white, self.win, rc, (2, int(z * 1000)))
        return _paste(split, self.shape, self.win)

    def fringe(self, z: float, image: np.ndarray, step: int) -> np.ndarray:
        from synth.scene.analytic import plane_scene

        total, _ = self._projector(plane_scene(z, self.ctx.rig.baseline_m, ambient_radiance_w_m2_sr_nm=0.0),
                                   image, self.win, self.plane_render, (3, int(z * 1000), step))
        return _paste(total, self.shape, self.win)

    def flat(self, z: float) -> np.ndarray:
        from synth.render.passes import render_sample
        from synth.scene.analytic import plane_scene

        t0 = time.perf_counter()
        rc = self.cfg.render.model_copy(update={"ambient_spp": FLAT_SPP})
        spec = plane_scene(z, self.ctx.rig.baseline_m, width_m=12.0 * z, height_m=8.0 * z,
                           ambient_radiance_w_m2_sr_nm=FLAT_RADIANCE)
        r = render_sample(spec, self.ctx.rig, self.white, self.ctx.spectra, rc, _seed(self.seed, 4),
                          passes=("ambient",), lenses=self.cfg.camera.lenses())
        self.render_s += time.perf_counter() - t0
        self.renders += 1
        return r.ambient[0]


class _Camera:
    """The left camera's stages for fixed-exposure frames: the lens once per linear pass (it is
    linear in the light), the sensor and the ISP per frame."""

    def __init__(self, ctx, seed: int) -> None:
        setup = ctx.camera_setups()[0]
        self.ctx = ctx
        self.setup = setup
        self.seed = seed
        self.plan = optics_plan(setup.camera, setup.optics, setup.qe_name)
        self.sensor = setup.sensor.model_copy(update={"auto_exposure": False})
        self.per_second = self.sensor.model_copy(update={"exposure_s": 1.0})
        self.etendue = setup.etendue_m2_sr
        self.illuminant = ctx.projector_white
        self.crosstalk = crosstalk_matrix(self.sensor)
        self.optics_s = 0.0
        self.sensor_s = 0.0

    def optical(self, light: np.ndarray, z: float) -> np.ndarray:
        """Mean electron rate (e-/s) of the raw sensor for a linear pass [H, W, 3] at depth z."""
        t0 = time.perf_counter()
        rate = passes_to_electrons(light, None, self.per_second, self.etendue)
        if self.plan.forms_image:
            depth = np.full(rate.shape[:2], float(z), np.float32)
            rate = optical_image(rate, self.plan, depth)
        self.optics_s += time.perf_counter() - t0
        return rate

    def primary_gains(self, exposure_s: float, index: int) -> np.ndarray:
        from synth.camera.pipeline import sequence_start_phase

        fn = self.setup.primary_gains(sequence_start_phase(_seed(self.seed, 9, index), self.setup.sequence))
        return np.ones(3) if fn is None else np.asarray(fn(exposure_s), dtype=np.float64)

    def frame(self, image_rate: np.ndarray, exposure_s: float, index: int, rgb: bool = True
              ) -> tuple[np.ndarray, np.ndarray | None]:
        """Raw DN (and the ISP's 8-bit image) of one frame of the optical image ``image_rate``."""
        t0 = time.perf_counter()
        cfg = self.sensor.model_copy(update={"exposure_s": float(exposure_s)})
        rng = np.random.default_rng(np.random.SeedSequence([int(self.seed), 23, 1, int(index)]))
        zeros = np.zeros((1, 1, 3), np.float32) if image_rate.ndim == 3 else None
        raw, _ = simulate_raw(np.broadcast_to(zeros, image_rate.shape), None, cfg, rng, self.etendue,
                              optics=lambda _rate: image_rate)
        out_rgb = None
        if rgb:
            out_rgb, _, _ = process_raw(raw, cfg, self.setup.isp, self.illuminant)
        self.sensor_s += time.perf_counter() - t0
        return raw, out_rgb


class _Optical:
    """The optical images (e-/s on the raw sensor) of the protocol's scenes, rendered on first use."""

    def __init__(self, r: _Renderer, camera: _Camera, say: Callable[[str], None]) -> None:
        self.r, self.camera, self.say = r, camera, say
        self._uniform: dict[float, list[np.ndarray]] = {}
        self._edge: dict[tuple[float, float], list[np.ndarray]] = {}
        self._flat: dict[float, np.ndarray] = {}
        self._fringe: dict[tuple, np.ndarray] = {}

    def uniform(self, z: float) -> list[np.ndarray]:
        if z not in self._uniform:
            self.say(f"render: plane at {z:g} m (one render per primary)")
            split = self.r.uniform(z)
            self._uniform[z] = [self.camera.optical(split[k], z) for k in range(3)]
        return self._uniform[z]

    def edge(self, z: float, angle_deg: float) -> list[np.ndarray]:
        key = (z, angle_deg)
        if key not in self._edge:
            self.say(f"render: slanted edge at {z:g} m")
            split = self.r.edge(z, angle_deg)
            self._edge[key] = [self.camera.optical(split[k], z) for k in range(3)]
        return self._edge[key]

    def flat(self, z: float) -> np.ndarray:
        if z not in self._flat:
            self.say("render: the flat field (uniform light, projector off)")
            self._flat[z] = self.camera.optical(self.r.flat(z), z)
        return self._flat[z]

    def fringe(self, c: Capture, response) -> np.ndarray:
        key = (c.z_m, c.step, c.steps, c.period_px, c.fringe_mean, c.fringe_amplitude)
        if key not in self._fringe:
            self.say(f"render: fringe step {c.step} at {c.z_m:g} m")
            p = self.r.cfg.pattern
            drive = fringe_drive(p.width_px, p.height_px, c.period_px, c.step, c.steps, c.fringe_mean,
                                 c.fringe_amplitude)
            image = np.ascontiguousarray(drive_to_emission(np.repeat(drive[..., None], 3, axis=2), response), np.float32)
            self._fringe[key] = self.camera.optical(self.r.fringe(c.z_m, image, c.step), c.z_m)
        return self._fringe[key]


def _preview(c: Capture) -> bool:
    """Whether a frame gets an 8-bit ISP image too: the first of each setting (the ISP costs
    twice the sensor; the fit never reads it)."""
    if c.kind == "fringe":
        return c.step == 0
    if c.kind == "response":
        return c.primary in ("W", "K") and c.frame == 0 or (c.level or 0) in (128, 255)
    if c.kind == "ptc":
        return c.frame == 0
    return c.frame == 0


def _percentile_rate(rate: np.ndarray, m: np.ndarray, q: float, win: tuple[int, int, int, int]) -> np.ndarray:
    """Per channel, the q-th percentile of the crosstalked rate over the middle of ``win``."""
    x0, y0, w, h = win
    r = rate[y0 + h // 4:y0 + 3 * h // 4, x0 + w // 4:x0 + 3 * w // 4].reshape(-1, 3) @ m.T
    return np.percentile(r, q, axis=0)


def _cycles(rate: float, fraction: float, sat_e: float, cycle_s: float | None) -> float:
    """The longest whole-cycle exposure (at least one cycle) that keeps ``rate`` (e-/s) at or
    below ``fraction`` of the full well; without a colour cycle, exactly that fraction."""
    t = fraction * sat_e / max(rate, 1e-30)
    if cycle_s is None:
        return t
    return max(1, math.floor(t / cycle_s + 1e-9)) * cycle_s


def _cycles_up(rate: float, fraction: float, sat_e: float, cycle_s: float | None) -> float:
    """The shortest whole-cycle exposure that brings ``rate`` to at least ``fraction`` of the full well."""
    t = fraction * sat_e / max(rate, 1e-30)
    return t if cycle_s is None else max(1, math.ceil(t / cycle_s)) * cycle_s


@dataclass
class SimulationInfo:
    """What a simulation cost and chose."""

    renders: int = 0
    render_s: float = 0.0
    optics_s: float = 0.0
    sensor_s: float = 0.0
    total_s: float = 0.0
    reference_depth_m: float = 1.0
    notes: list[str] = field(default_factory=list)


def _choose_settings(caps: list[Capture], opt: _Optical, cfg: GenerateConfig, cycle: float | None,
                     info: SimulationInfo) -> list[Capture]:
    """Exposures and displays as a careful user picks them (the rules of docs/fit_protocol.md):
    projector-lit exposures in whole colour cycles; the reference plane moved back until full
    white stays below 85 % of full scale in one cycle; overexposure 1.6x the full well on the
    dimmest pixel; the edge's light side at 40-80 % with a grey display; the brightest fringe
    whose peak stays below 80 % at the nearest depth, the same at every depth."""
    camera = opt.camera
    sat, m = camera.sensor.saturation_e, camera.crosstalk
    full, win = opt.r.full, opt.r.win
    response = cfg.rig.projector.response

    def emission(drive) -> np.ndarray:
        return np.asarray(drive_to_emission(np.asarray(drive, np.float64)[None, :], response), np.float64)[0]

    lit = [c for c in caps if c.kind in ("ptc", "prnu", "saturation", "response")]
    z_ref = next((c.z_m for c in lit if c.z_m is not None), 1.0)
    t_ref, t_sat = 0.01, 0.01
    if lit:
        for _ in range(4):
            top = float(_percentile_rate(sum(opt.uniform(z_ref)), m, 99.5, full).max())
            if cycle is None or 0.85 * sat / top >= cycle:
                break
            # too bright in one colour cycle: move the plane back (the light falls as 1/z²)
            z_ref = math.ceil(20.0 * z_ref * math.sqrt(top * cycle / (0.85 * sat)) * 1.02) / 20.0
        else:
            info.notes.append(f"full white saturates in one colour cycle even at {z_ref} m")
        t_ref = _cycles(top, 0.85, sat, cycle)
        low = float(_percentile_rate(sum(opt.uniform(z_ref)), m, 0.5, full).min())
        t_sat = _cycles_up(low, 1.6, sat, cycle)
    info.reference_depth_m = z_ref
    flat_t = None
    if any(c.kind == "flat" for c in caps):
        flat_t = 0.75 * sat / float(_percentile_rate(opt.flat(z_ref), m, 99.5, full).max())

    def white_rate(z: float, angle: float) -> float:
        return float(_percentile_rate(sum(opt.edge(z, angle)), m, 99.5, win).max())

    edge_set: dict[float, tuple[float, tuple[float, float, float], str]] = {}
    for c in caps:
        if c.kind != "edge" or c.z_m in edge_set:
            continue
        top = white_rate(c.z_m, c.edge_angle_deg or 5.0)
        best = None
        for code in range(255, 0, -1):
            rate = top * float(emission((code / 255.0,) * 3).max())
            t = _cycles(rate, 0.8, sat, cycle)
            if 0.4 <= rate * t / sat <= 0.8:
                best = (t, (code / 255.0,) * 3, f"grey_{code:03d}.png")
                break
        edge_set[c.z_m] = best or (_cycles(top, 0.8, sat, cycle), (1.0, 1.0, 1.0), "white.png")
    fringes = [c for c in caps if c.kind == "fringe"]
    level = None
    if fringes:
        offered = sorted(set(ProtocolSettings.model_fields["fringe_levels"].default)
                         | {(c.fringe_mean, c.fringe_amplitude) for c in fringes}, reverse=True)
        z_near = min(c.z_m for c in fringes)
        near = white_rate(z_near, 5.0)
        for a, b in offered:
            if cycle is None or near * float(emission((min(1.0, a + b),) * 3).max()) * cycle <= 0.8 * sat:
                level = (a, b)
                break
        if level is None:
            level = offered[-1]
            info.notes.append("the dimmest fringe saturates at the nearest depth in one colour cycle")
    out = []
    for c in caps:
        upd: dict[str, Any] = {}
        if c.kind == "dark":
            upd["exposure_s"] = c.exposure_s if (c.group == "current" and c.exposure_s) else t_ref
        elif c.kind in ("ptc", "prnu", "response"):
            upd.update(exposure_s=t_ref, z_m=z_ref)
        elif c.kind == "saturation":
            upd.update(exposure_s=t_sat, z_m=z_ref)
        elif c.kind == "flat":
            upd.update(exposure_s=flat_t, z_m=z_ref)
        elif c.kind == "edge":
            t, d, disp = edge_set[c.z_m]
            upd.update(exposure_s=t, drive=d, display=disp)
        elif c.kind == "fringe":
            a, b = level
            rate = white_rate(c.z_m, 5.0) * float(emission((min(1.0, a + b),) * 3).max())
            upd.update(exposure_s=_cycles(rate, 0.8, sat, cycle), fringe_mean=a, fringe_amplitude=b,
                       display=fringe_name(a, c.step))
        out.append(c.model_copy(update=upd))
    return out


def simulate_protocol(cfg: GenerateConfig, captures: CapturesFile, seed: int, choose_settings: bool,
                      rgb: bool = True, kinds: tuple[str, ...] | None = None,
                      progress: Callable[[str], None] | None = None
                      ) -> tuple[CapturesFile, Iterator[SimulatedFrame], SimulationInfo]:
    """Render and develop every capture of ``captures`` with ``cfg`` (the left camera).

    ``choose_settings``: pick exposures, the reference depth, the edge illumination and the fringe
    level as a careful user would (:func:`_choose_settings`, for ``synth fit simulate``); otherwise
    every capture's settings are used as given (the closure). ``kinds``: only these kinds of
    capture. Returns the captures with their settings, a generator of the frames (every render is
    done before it is returned) and the cost."""
    from synth.errors import InputFileError

    t_start = time.perf_counter()
    info = SimulationInfo()
    say = progress or (lambda s: None)
    caps = [c for c in captures.captures if kinds is None or c.kind in kinds]
    r = _Renderer(cfg, seed)
    camera = _Camera(r.ctx, seed)
    opt = _Optical(r, camera, say)
    response = cfg.rig.projector.response
    if choose_settings:
        caps = _choose_settings(caps, opt, cfg, captures.colour_cycle_s, info)
    for c in caps:
        if c.exposure_s is None:
            raise InputFileError(f"capture {c.name}: no exposure_s given (fill it in in captures.yaml)")
        lit = c.kind in ("ptc", "prnu", "saturation", "edge") or (c.kind == "response" and c.primary != "O")
        if lit and c.drive is None:
            raise InputFileError(f"capture {c.name}: no drive given (the uniform display's R, G, B drive, 0..1)")
        if lit and c.z_m is None:
            raise InputFileError(f"capture {c.name}: no z_m given (the distance of the plane or card, m)")

    def emission(drive) -> np.ndarray:
        return np.asarray(drive_to_emission(np.asarray(drive, np.float64)[None, :], response), np.float64)[0]

    # every render first (the generator then only develops)
    for c in caps:
        if c.kind in ("ptc", "prnu", "saturation") or (c.kind == "response" and c.primary != "O"):
            opt.uniform(c.z_m)
        elif c.kind == "flat":
            opt.flat(c.z_m or 1.0)
        elif c.kind == "edge":
            opt.edge(c.z_m, c.edge_angle_deg or 5.0)
    for c in sorted((c for c in caps if c.kind == "fringe"), key=lambda c: (c.step, c.z_m)):
        opt.fringe(c, response)
    info.renders, info.render_s = r.renders, r.render_s

    def frames() -> Iterator[SimulatedFrame]:
        zero = np.zeros((*r.shape, 3), np.float32)
        for i, c in enumerate(caps):
            t = float(c.exposure_s)
            if c.kind == "dark" or (c.kind == "response" and c.primary == "O"):
                image = zero  # capped lens; projector off in the dark room
            elif c.kind in ("ptc", "prnu", "saturation", "response", "edge"):
                o = opt.uniform(c.z_m) if c.kind != "edge" else opt.edge(c.z_m, c.edge_angle_deg or 5.0)
                g = camera.primary_gains(t, i) * emission(c.drive)
                image = (g[0] * o[0] + g[1] * o[1] + g[2] * o[2]).astype(np.float32)
            elif c.kind == "flat":
                image = opt.flat(c.z_m or 1.0)
            else:  # fringe: rendered whole, so the colour sequence must deliver every primary in full
                if not np.allclose(camera.primary_gains(t, i), 1.0, atol=1e-9):
                    raise InputFileError(f"capture {c.name}: exposure {t} s is not a whole number of colour cycles "
                                         f"({captures.colour_cycle_s} s); fringes need whole cycles")
                image = opt.fringe(c, response)
            raw, rgb_img = camera.frame(image, t, i, rgb and _preview(c))
            yield SimulatedFrame(c, raw, rgb_img)
        info.optics_s, info.sensor_s = camera.optics_s, camera.sensor_s
        info.total_s = time.perf_counter() - t_start

    out = captures.model_copy(update={"captures": caps})
    return out, frames(), info


def protocol_for_simulation(cfg: GenerateConfig, settings: ProtocolSettings) -> CapturesFile:
    """The protocol's captures template for the config's camera (the render resolution)."""
    from synth.rig.geometry import build_rig

    rig = build_rig(cfg.rig, cfg.pattern.width_px, cfg.pattern.height_px)
    return captures_template(cfg, settings, rig.left.width_px, rig.left.height_px)
