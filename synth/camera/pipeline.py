"""Linear passes -> camera images: optics, sensor, ISP, rectification and PPN of both cameras.

This is the only function ``synth generate`` and ``synth sweep`` call to turn stored linear
passes into images, so a sweep variant equals, bit for bit, what ``generate`` writes with the
same parameters and seeds. It never calls Mitsuba.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from synth.camera.isp import Illuminant, image_usability, isp_clip_matrix, process_raw
from synth.camera.config import IspConfig
from synth.camera.optics import optical_image, optics_plan, rectify
from synth.camera.pitch import native_factor, native_to_render, render_to_native
from synth.camera.ppn import PpnResult, ppn, ppn_to_u8
from synth.camera.config import PpnConfig
from synth.camera.sensor import OpticalRates, optical_rates, pixel_etendue_m2_sr, simulate_raw
from synth.camera.config import SensorConfig
from synth.rig.geometry import PinholeCamera
from synth.rig.lens import CameraOpticsConfig, working_f_number
from synth.rig.projector import sequence_gains
from synth.rig.config import ProjectorSequenceConfig


@dataclass(frozen=True)
class CameraSetup:
    """One camera as its stages see it: the render-resolution intrinsics (and pixel pitch) of the
    rig, the lens, the sensor, the ISP, the camera's QE table (for the lens's wavelengths), and the
    parts of the projector that act after the render: its per-primary gains and colour sequence
    (:mod:`synth.rig.projector`)."""

    camera: PinholeCamera
    optics: CameraOpticsConfig
    sensor: SensorConfig
    isp: IspConfig
    qe_name: str
    projector_gain: tuple[float, float, float] = (1.0, 1.0, 1.0)
    sequence: ProjectorSequenceConfig | None = None

    @property
    def exposure_quantum_s(self) -> float | None:
        """Anti-flicker quantum of auto exposure (``sensor.auto_exposure_sync``) for a projector
        with a colour sequence; None without one, or with ``free``."""
        seq, sync = self.sequence, self.sensor.auto_exposure_sync
        if not self.sensor.auto_exposure or sync == "free" or seq is None or seq.model == "continuous":
            return None
        return seq.cycle_s if sync == "projector_cycle" else 1.0 / seq.frame_rate_hz

    def primary_gains(self, start_phase: float) -> Callable[[float], np.ndarray] | None:
        """exposure_s -> the gain of each projector primary (device gain x colour-sequence share),
        or None when every gain is 1 at any exposure (no per-primary work at all)."""
        gain = np.asarray(self.projector_gain, dtype=np.float64)
        seq = self.sequence
        if (seq is None or seq.model == "continuous") and np.all(gain == 1.0):
            return None
        if seq is None:
            return lambda exposure_s: gain
        return lambda exposure_s: gain * sequence_gains(seq, exposure_s, start_phase)

    @property
    def native_factor(self) -> int:
        """Native pixels per render pixel along each axis where the mosaic runs at the native
        pitch (``sensor.mosaic_pitch: native``, :mod:`synth.camera.pitch`); 1 otherwise."""
        if self.sensor.mosaic_pitch != "native":
            return 1
        return native_factor(self.camera.pixel_pitch_um, self.camera.native_pixel_pitch_um)

    @property
    def etendue_m2_sr(self) -> float:
        """Of one render pixel: its area (a bin of native pixels, see
        :func:`synth.rig.geometry.build_rig`), the working f-number (the thin lens focused at
        ``focus_distance_m``; the pinhole model is focused at infinity) and the transmittance."""
        o = self.optics
        n = working_f_number(o.f_number, self.camera.focal_length_mm, o.focus_distance_m) if o.thin_lens else o.f_number
        return pixel_etendue_m2_sr(self.camera.pixel_pitch_um, n, o.transmittance)


@dataclass(frozen=True)
class CameraImages:
    raw_u16: np.ndarray  # [H, W] Bayer DN
    rgb_u8: np.ndarray  # [H, W, 3] display-referred
    linear_rgb: np.ndarray  # [H, W, 3] after demosaic/WB/CCM and rectification, 1.0 = raw full scale
    ppn: PpnResult
    ppn_u8: np.ndarray  # [H, W, 3] network-ready encoding
    info: dict[str, Any]


def temporal_noise_rng(sample_seed: int, camera: int) -> np.random.Generator:
    """The temporal-noise stream of one camera of one sample (stream 3 of the sample seed)."""
    return np.random.default_rng(np.random.SeedSequence([int(sample_seed), 3, int(camera)]))


def resolve_illuminant(setting: str, ambient_illuminant: str, projector_white: Illuminant) -> Illuminant:
    """The WB/CCM illuminant: ``"ambient"`` -> the scene's ambient illuminant name,
    ``"projector"`` -> the projector's actual white (its primaries at the powers they emit)."""
    if setting == "ambient":
        return ambient_illuminant
    if setting == "projector":
        return projector_white
    return setting


def sequence_start_phase(sample_seed: int, seq: ProjectorSequenceConfig | None) -> float:
    """Where in the projector's frame the exposure of a sample starts (fraction of a frame): the
    configured ``start_phase``, else uniform from the sample seed (stream 11). The two cameras
    are triggered together, so they share it."""
    if seq is not None and seq.start_phase is not None:
        return float(seq.start_phase)
    return float(np.random.default_rng(np.random.SeedSequence([int(sample_seed), 11])).random())


def _at_native_pitch(rate: np.ndarray, lens: Callable[[np.ndarray], np.ndarray] | None, factor: int,
                     method: str) -> np.ndarray:
    """The optical image formed at the render pitch, then brought to the native pitch."""
    return render_to_native(rate if lens is None else lens(rate), factor, method)


def _to_render_pitch(rgb: np.ndarray, factor: int, then: Callable[[np.ndarray], np.ndarray] | None) -> np.ndarray:
    out = native_to_render(rgb, factor)
    return out if then is None else then(out)


def sensor_lens(setup: CameraSetup, depth_m: np.ndarray | None) -> tuple[Any, Callable[[np.ndarray], np.ndarray] | None, int]:
    """(the optics plan, the lens from the render's electron rate to the sensor's pixels, the
    native factor b): the optical image at the render pitch, then, at ``b > 1`` (the
    native-pitch mosaic), split into b x b native pixels per render pixel, with the native
    pixel's etendue (1/b² of the bin's). What the exposure is metered on and what the sensor
    integrates are the same image (a render-pitch metering mask is resampled to it by
    :func:`synth.camera.sensor.metering_region`)."""
    plan = optics_plan(setup.camera, setup.optics, setup.qe_name)
    lens = functools.partial(optical_image, plan=plan, depth_m=depth_m) if plan.forms_image else None
    b = setup.native_factor
    if b > 1:  # the native-pitch sensor: the optical image split into b x b native pixels per bin
        lens = functools.partial(_at_native_pitch, lens=lens, factor=b, method=setup.sensor.native_upsample)
    return plan, lens, b


def develop_camera(
    proj: np.ndarray,
    amb: np.ndarray,
    setup: CameraSetup,
    ppn_cfg: PpnConfig,
    illuminant: Illuminant,
    rng: np.random.Generator,
    primaries: np.ndarray | None = None,
    start_phase: float = 0.0,
    depth_m: np.ndarray | None = None,
    meter_mask: np.ndarray | None = None,
    led_scale: float | None = None,
    formed: OpticalRates | None = None,
) -> CameraImages:
    """One camera: linear passes (QE-weighted photon radiance, [H, W, 3], the ideal rectified
    image; ``primaries``: the projector pass split by primary, [3, H, W, 3]) -> optical image on
    the raw sensor (with the projector's per-primary gains for this exposure) -> raw -> ISP linear
    RGB -> rectified -> PPN. ``depth_m``: the GT z-depth [H, W] (the defocus of ``defocus: depth``);
    ``meter_mask``: the auto exposure's metering region (the GT lit mask [H, W]; None: the frame);
    ``led_scale``: the projector's LED current (None: chosen for this camera alone, see
    :func:`synth.camera.sensor.simulate_raw`; :func:`develop_pair` chooses it for both);
    ``formed``: :func:`camera_optical_rates` of these passes when the caller has them (None:
    formed here).

    PPN runs on the rectified linear output of the ISP (before the tone curve), which is where
    the three-step model I = a + b cos(φ + shift) holds, in the geometry the GT describes; with
    ``ppn.source: image_u8`` on the 8-bit output image, its tone curve inverted.
    """
    plan, lens, b = sensor_lens(setup, depth_m)
    gains = setup.primary_gains(start_phase)
    raw, s_info = simulate_raw(proj, amb, setup.sensor, rng, setup.etendue_m2_sr / b**2, lens, primaries, gains,
                               setup.exposure_quantum_s, meter_mask, led_scale, isp_clip_matrix(setup.isp, illuminant),
                               formed)
    s_info["colour_cycle"] = colour_cycle_record(setup, s_info["exposure_s_used"])
    s_info["mosaic"] = {"pitch": setup.sensor.mosaic_pitch, "native_factor": b,
                        "pixel_pitch_um": setup.camera.pixel_pitch_um / b, "raw_shape": list(raw.shape),
                        "native_upsample": setup.sensor.native_upsample if b > 1 else None}
    if gains is not None:
        s_info["projector_sequence"] = {"start_phase": start_phase, "model": setup.sequence.model if setup.sequence else None,
                                        "device_gain": list(setup.projector_gain)}
    resample = None if plan.rect_maps is None else functools.partial(rectify, plan=plan)
    if b > 1:  # the user's area-downsampling of the native camera's output, then the rectification
        resample = functools.partial(_to_render_pitch, factor=b, then=resample)
    rgb_u8, linear, i_info = process_raw(raw, setup.sensor, setup.isp, illuminant, resample)
    i_info["usability"] = image_usability(rgb_u8, meter_mask)
    if ppn_cfg.source == "image_u8":  # decode what the camera delivers, as a real capture
        p = ppn(rgb_u8, ppn_cfg.model_copy(update={"inverse_tone": setup.isp.tone, "gamma": setup.isp.gamma}))
        ppn_input = f"camera 8-bit image (im*.png), the ISP's {setup.isp.tone} tone curve inverted, rectified"
    else:
        p = ppn(linear, ppn_cfg)
        ppn_input = "isp linear output (before tone curve), rectified"
    p_u8 = ppn_to_u8(p, ppn_cfg.encoding, ppn_cfg.modulation_full_scale)
    lit = None if meter_mask is None or not np.any(meter_mask) or np.shape(meter_mask) != p.mask.shape else meter_mask
    info = {
        "optics": plan.info(),
        "sensor": s_info,
        "isp": i_info,
        "ppn": {**p.info(), "valid_fraction_lit": None if lit is None else float(p.mask[lit].mean()),
                "encoding": ppn_cfg.encoding, "input": ppn_input,
                "config": ppn_cfg.model_dump(mode="json")},
        "illuminant_for_wb_ccm": str(illuminant),
    }
    return CameraImages(raw, rgb_u8, linear, p, p_u8, info)


def colour_cycle_record(setup: CameraSetup, exposure_s: float) -> dict[str, Any] | None:
    """How the exposure relates to the projector's colour cycle (None without a time-multiplexed
    sequence): its length in cycles, and ``below_one_cycle`` (an exposure shorter than one colour
    cycle sees the primaries unbalanced: allowed free-running, flagged here and by ``synth stats``)."""
    seq = setup.sequence
    if seq is None or seq.model == "continuous":
        return None
    cycles = exposure_s / seq.cycle_s
    return {"cycle_s": seq.cycle_s, "cycles": cycles, "below_one_cycle": bool(cycles < 1.0 - 1e-9),
            "sync": setup.sensor.auto_exposure_sync if setup.sensor.auto_exposure else "fixed exposure"}


def camera_optical_rates(proj: np.ndarray | None, amb: np.ndarray | None, setup: CameraSetup,
                         depth_m: np.ndarray | None = None) -> OpticalRates:
    """The optical images of one camera's two passes on its sensor (mean e-/s per pixel, at the
    native pitch where the mosaic runs there; :func:`synth.camera.sensor.optical_rates` through
    :func:`sensor_lens`): formed once and shared by the LED current and the frame."""
    _, lens, b = sensor_lens(setup, depth_m)
    return optical_rates(proj, amb, setup.sensor, setup.etendue_m2_sr / b**2, lens)


def camera_led_scale(proj: np.ndarray, amb: np.ndarray | None, setup: CameraSetup, meter_mask: np.ndarray | None = None,
                     depth_m: np.ndarray | None = None, illuminant: Illuminant | None = None,
                     formed: OpticalRates | None = None) -> float:
    """The projector LED current this camera's synchronised auto exposure needs
    (:func:`synth.camera.sensor.led_scale_for_rates` on the optical images of the projector and
    ambient light, ``formed`` or :func:`camera_optical_rates`); 1 without auto exposure or an
    anti-flicker quantum. ``illuminant``: the ISP's (for the highlight limit on the delivered
    image, ``auto_exposure_highlight: output``); None: the raw frame's limit only."""
    from synth.camera.sensor import led_scale_for_rates

    q = setup.exposure_quantum_s
    if q is None or proj is None:
        return 1.0
    f = formed if formed is not None else camera_optical_rates(proj, amb, setup, depth_m)
    clip = None if illuminant is None else isp_clip_matrix(setup.isp, illuminant)
    return led_scale_for_rates(f, setup.sensor, q, meter_mask, clip)


def develop_pair(
    proj: tuple[np.ndarray, np.ndarray],
    amb: tuple[np.ndarray, np.ndarray],
    setups: tuple[CameraSetup, CameraSetup],
    ppn_cfg: PpnConfig,
    illuminant: Illuminant,
    sample_seed: int,
    primaries: tuple[np.ndarray | None, np.ndarray | None] = (None, None),
    depths: tuple[np.ndarray | None, np.ndarray | None] = (None, None),
    meter_masks: tuple[np.ndarray | None, np.ndarray | None] = (None, None),
) -> tuple[CameraImages, CameraImages]:
    """Both cameras, in two threads: numpy's random generators, OpenCV and most numpy kernels
    release the GIL, and each camera has its own generator, so the result does not depend on
    the threading (same arrays as a sequential run). Each camera's passes go through its lens
    once (:func:`camera_optical_rates`), for the LED current and the frame. Both exposures start at the same phase of
    the projector's colour sequence (:func:`sequence_start_phase`). One projector lights both
    cameras: its LED current is the lower of the two cameras' needs (:func:`camera_led_scale`),
    so that neither synchronised exposure is shorter than one quantum. ``meter_masks``: the
    cameras' metering regions (the GT lit masks; None: the frame)."""
    from concurrent.futures import ThreadPoolExecutor

    phase = sequence_start_phase(sample_seed, setups[0].sequence)

    with ThreadPoolExecutor(max_workers=2) as pool:
        formed = list(pool.map(lambda i: camera_optical_rates(proj[i], amb[i], setups[i], depths[i]), range(2)))
        led = min(pool.map(lambda i: camera_led_scale(proj[i], amb[i], setups[i], meter_masks[i], depths[i], illuminant,
                                                      formed[i]), range(2)))

        def one(i: int) -> CameraImages:
            return develop_camera(proj[i], amb[i], setups[i], ppn_cfg, illuminant, temporal_noise_rng(sample_seed, i),
                                  primaries[i], phase, depths[i], meter_masks[i], led, formed[i])

        return tuple(pool.map(one, range(2)))  # type: ignore[return-value]
