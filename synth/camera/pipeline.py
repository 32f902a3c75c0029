"""Linear passes -> camera images: sensor, ISP and PPN of both cameras.

This is the only function ``synth generate`` and ``synth sweep`` call to turn stored linear
passes into images, so a sweep variant equals, bit for bit, what ``generate`` writes with the
same parameters and seeds. It never calls Mitsuba.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from synth.camera.isp import IspConfig, process_raw
from synth.camera.ppn import PpnConfig, PpnResult, ppn, ppn_to_u8
from synth.camera.sensor import SensorConfig, simulate_raw


@dataclass(frozen=True)
class CameraImages:
    raw_u16: np.ndarray  # [H, W] Bayer DN
    rgb_u8: np.ndarray  # [H, W, 3] display-referred
    linear_rgb: np.ndarray  # [H, W, 3] after demosaic/WB/CCM, 1.0 = raw full scale
    ppn: PpnResult
    ppn_u8: np.ndarray  # [H, W, 3] network-ready encoding
    info: dict[str, Any]


def temporal_noise_rng(sample_seed: int, camera: int) -> np.random.Generator:
    """The temporal-noise stream of one camera of one sample (stream 3 of the sample seed)."""
    return np.random.default_rng(np.random.SeedSequence([int(sample_seed), 3, int(camera)]))


def resolve_illuminant(setting: str, ambient_illuminant: str) -> str:
    """The WB/CCM illuminant: ``"ambient"`` -> the scene's ambient illuminant name."""
    return ambient_illuminant if setting == "ambient" else setting


def develop_camera(
    proj: np.ndarray,
    amb: np.ndarray,
    sensor: SensorConfig,
    isp: IspConfig,
    ppn_cfg: PpnConfig,
    illuminant: str,
    rng: np.random.Generator,
) -> CameraImages:
    """One camera: linear passes (QE-weighted photon radiance, [H, W, 3]) -> raw -> RGB -> PPN.

    PPN runs on the ISP's linear output (before the tone curve), which is where the three-step
    model I = a + b cos(φ + shift) holds.
    """
    raw, s_info = simulate_raw(proj, amb, sensor, rng)
    rgb_u8, linear, i_info = process_raw(raw, sensor, isp, illuminant)
    p = ppn(linear, ppn_cfg)
    p_u8 = ppn_to_u8(p, ppn_cfg.encoding, ppn_cfg.modulation_full_scale)
    info = {
        "sensor": s_info,
        "isp": i_info,
        "ppn": {**p.info(), "encoding": ppn_cfg.encoding, "input": "isp linear output (before tone curve)",
                "config": ppn_cfg.model_dump(mode="json")},
        "illuminant_for_wb_ccm": illuminant,
    }
    return CameraImages(raw, rgb_u8, linear, p, p_u8, info)


def develop_pair(
    proj: tuple[np.ndarray, np.ndarray],
    amb: tuple[np.ndarray, np.ndarray],
    sensors: tuple[SensorConfig, SensorConfig],
    isps: tuple[IspConfig, IspConfig],
    ppn_cfg: PpnConfig,
    illuminant: str,
    sample_seed: int,
) -> tuple[CameraImages, CameraImages]:
    """Both cameras, in two threads: numpy's random generators, OpenCV and most numpy kernels
    release the GIL, and each camera has its own generator, so the result does not depend on
    the threading (same arrays as a sequential run)."""
    from concurrent.futures import ThreadPoolExecutor

    def one(i: int) -> CameraImages:
        return develop_camera(proj[i], amb[i], sensors[i], isps[i], ppn_cfg, illuminant, temporal_noise_rng(sample_seed, i))

    with ThreadPoolExecutor(max_workers=2) as pool:
        return tuple(pool.map(one, range(2)))  # type: ignore[return-value]
