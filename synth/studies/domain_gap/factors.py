"""Physical factors of the domain-gap study (:data:`FACTORS`, one registry entry per factor).

A factor turns a strength in physical units into the ``synth sweep`` keys (or, for a factor that
acts at render time, the ``synth generate --set`` overrides) that apply it to the study's nominal
camera and projector. The same entries build the target's device shift
(:attr:`~synth.studies.domain_gap.plan.StudyConfig.target_factors`) and the ablation's points.
Every setting is a plain config key, so a factor follows the camera and projector configs as
they grow: a new device key is a new registry entry or a changed ``settings`` function here,
nothing else.

Strength units: the ambient factor is the absolute ambient/projector ratio of the camera's
response (:mod:`synth.scene.lights`), not a multiple of a random one: the ablation's scenes are
rendered at one fixed ratio (:attr:`NominalCamera.ambient_ratio_rendered`, the largest strength)
and scaled down by the sweep, so the ambient pass's render noise shrinks with the strength.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from synth.errors import ConfigError
from synth.registry import Registry


@dataclass(frozen=True)
class NominalCamera:
    """What the factors need to turn a strength into settings: read from the nominal render of
    the ablation's scenes (calib.txt, config.yaml, one meta.json)."""

    fx_px: float
    width_px: int
    height_px: int
    focal_length_mm: float
    f_number: float
    transmittance: float
    focus_distance_m: float
    near_z_m: float
    wb_gains: tuple[float, float, float]
    sensor: dict[str, Any]
    ambient_ratio_rendered: float = 1.0
    ambient_level: float | None = None

    @property
    def ambient_level_in_force(self) -> float:
        """The ambient pass's scale at the point a factor modifies (the ablation's nominal ratio),
        which the noise factor scales with the pixel's area; the config's when not set."""
        return float(self.sensor.get("ambient_level", 1.0)) if self.ambient_level is None else self.ambient_level

    @property
    def corner_radius_px(self) -> float:
        return math.hypot(self.width_px / 2.0, self.height_px / 2.0)


@dataclass(frozen=True)
class Factor:
    """One physical factor.

    ``settings(strength, nominal)``: sweep keys (``needs_render`` False) or ``synth generate
    --set`` overrides (``needs_render`` True) that apply it at that strength; ``{}`` is the
    nominal camera and projector. ``measure(root, nominal)``: an optional measured value of the
    strength from a variant's meta.json files (e.g. the DLP imbalance), in ``measure_unit``."""

    label: str
    unit: str
    needs_render: bool
    settings: Callable[[float, NominalCamera], dict[str, Any]]
    doc: str
    measure: Callable[[Path, NominalCamera], float] | None = None
    measure_unit: str = ""


FACTORS: Registry[Factor] = Registry("study factor")

#: Crosstalk shapes (row = output channel, rows sum to 0), strength s adds s x the shape. Left: green
#: leaks into red and blue most, as the overlapping passbands of a Bayer filter do. Right: another
#: filter set, whose green passband is shifted to the red (red leaks into green most), so the two
#: cameras mix the primaries differently and the phase decoded in the two views differs.
CROSSTALK_LEAK = np.array([[-0.7, 0.6, 0.1], [0.3, -0.6, 0.3], [0.1, 0.6, -0.7]])
CROSSTALK_LEAK_RIGHT = np.array([[-0.5, 0.4, 0.1], [0.6, -0.8, 0.2], [0.1, 0.3, -0.4]])
#: Lateral colour of the study's reference lens, (R, G, B) ppm (synth.rig.lens thinlens defaults);
#: a strength scales it so that blue moves by that many px at the image corner.
CA_PPM_SHAPE = (300.0, 0.0, -350.0)
#: Exposure cap of the unsynchronised DLP points: not a whole number of colour cycles at 1, 2 or
#: 4 cycles per frame (60 Hz: 11.4, 5.7, 2.85 cycles), so capped frames are unbalanced too.
DLP_FREE_CAP_S = 0.0475
#: Illuminants the ISP white-balances (and fits its CCM) for, by strength: 0 is the light that is
#: there (the projector's white dominates at the nominal ambient ratio), the others a mismatch,
#: ordered by correlated colour temperature away from it (D65 6504 K, FL11 4000 K, A 2856 K).
WB_ILLUMINANTS = ("projector", "D65", "FL11", "A")


def _matrix(m: np.ndarray) -> list[list[float]]:
    return [[round(float(v), 12) for v in row] for row in m]


def _ambient(s: float, n: NominalCamera) -> dict[str, Any]:
    if s < 0 or s > n.ambient_ratio_rendered * (1 + 1e-9):
        raise ConfigError(f"study.factors.ambient: ratio {s} outside [0, {n.ambient_ratio_rendered}] (the ratio the "
                          f"ablation's scenes are rendered at: a sweep only scales the ambient pass down)")
    return {"ambient.level": round(s / n.ambient_ratio_rendered * float(n.sensor.get("ambient_level", 1.0)), 12)}


def _crosstalk(s: float, n: NominalCamera) -> dict[str, Any]:
    if s == 0.0:
        return {}
    return {"sensor.crosstalk_matrix": _matrix(np.eye(3) + s * CROSSTALK_LEAK),
            "sensor_right.crosstalk_matrix": _matrix(np.eye(3) + s * CROSSTALK_LEAK_RIGHT)}


def _white_balance(s: float, n: NominalCamera) -> dict[str, Any]:
    k = int(round(s))
    if k != s or not 0 <= k < len(WB_ILLUMINANTS):
        raise ConfigError(f"study.factors.white_balance: strength must be 0..{len(WB_ILLUMINANTS) - 1} "
                          f"({', '.join(WB_ILLUMINANTS)}), got {s}")
    return {} if k == 0 else {"camera.wb_illuminant": WB_ILLUMINANTS[k], "isp.white_balance": "illuminant"}


def _meta_files(root: Path) -> list[dict[str, Any]]:
    return [json.loads((f / "meta.json").read_text(encoding="utf-8")) for f in sorted((root / "samples").iterdir())]


def _measure_wb(root: Path, n: NominalCamera) -> float:
    """Largest relative WB gain error of the left camera against the nominal gains, %."""
    g0 = np.asarray(n.wb_gains, dtype=float)
    errs = [np.max(np.abs(np.asarray(m["cameras"][0]["isp"]["white_balance"]["gains"], dtype=float) / g0 - 1.0))
            for m in _meta_files(root)]
    return float(100.0 * np.mean(errs))


def defocus_f_number(coc_px: float, n: NominalCamera) -> float:
    """The f-number whose circle of confusion at the near end of the working range is ``coc_px``:
    ``c = 2 (f / 2N) fx |1/z - 1/S|`` (:func:`synth.rig.lens.circle_of_confusion_px`)."""
    return n.focal_length_mm * 1e-3 * n.fx_px * abs(1.0 / n.near_z_m - 1.0 / n.focus_distance_m) / coc_px


def _defocus(s: float, n: NominalCamera) -> dict[str, Any]:
    if s == 0.0:
        return {}
    big_n = defocus_f_number(s, n)
    # the transmittance falls with N² so that the etendue (π/4N²·T) and hence the exposure and
    # the noise stay those of the nominal lens: only the blur changes
    t = n.transmittance * (big_n / n.f_number) ** 2
    if not 0.0 < t <= 1.0:
        raise ConfigError(f"study.factors.defocus: strength {s} px needs f/{big_n:.2f}, beyond the light-neutral range")
    return {"optics.defocus": "depth", "optics.f_number": round(big_n, 6), "optics.transmittance": round(t, 9)}


def _chromatic(s: float, n: NominalCamera) -> dict[str, Any]:
    if s == 0.0:
        return {}
    k = s / (abs(CA_PPM_SHAPE[2]) * 1e-6 * n.corner_radius_px)
    return {"optics.lateral_ca_ppm": [round(k * v, 6) for v in CA_PPM_SHAPE]}


def _gamma(s: float, n: NominalCamera) -> dict[str, Any]:
    if s == 1.0:
        return {}
    return {"pattern.precompensate": False, "rig.projector.response.model": "gamma", "rig.projector.response.gamma": s}


def _dlp(s: float, n: NominalCamera) -> dict[str, Any]:
    if s == 0.0:
        return {}
    cpf = 4.0 / s
    if abs(cpf - round(cpf)) > 1e-9 or round(cpf) < 1:
        raise ConfigError(f"study.factors.dlp_imbalance: strength {s} must be 4/k for a whole k >= 1 (1, 2, 4)")
    return {"sensor.auto_exposure_sync": "free", "sensor.exposure_s": DLP_FREE_CAP_S,
            "projector.sequence.cycles_per_frame": int(round(cpf))}


def _measure_dlp(root: Path, n: NominalCamera) -> float:
    """RMS over samples and primaries of (per-primary gain - 1) of the left camera, %."""
    dev = []
    for m in _meta_files(root):
        g = m["cameras"][0]["sensor"].get("projector_primary_gains")
        if g is not None:
            dev.extend(np.asarray(g, dtype=float) - 1.0)
    return float(100.0 * np.sqrt(np.mean(np.square(dev)))) if dev else 0.0


def _rectification(s: float, n: NominalCamera) -> dict[str, Any]:
    if s == 0.0:
        return {}
    pitch = math.degrees(math.atan(s / n.fx_px))  # vertical shift of the rectified image ≈ f·tan(angle)
    return {"optics_right.rectification_error.rotation_deg": [round(pitch, 9), 0.0, 0.0]}


def _measure_rectification(root: Path, n: NominalCamera) -> float:
    """Mean RMS residual vertical disparity over the samples (meta.json), px."""
    return float(np.mean([m["rectification_vertical_disparity_px"]["rms_px"] for m in _meta_files(root)]))


def _noise(s: float, n: NominalCamera) -> dict[str, Any]:
    if s == 1.0:
        return {}
    if s < 1.0:
        raise ConfigError(f"study.factors.noise: strength must be >= 1 (1 = the nominal sensor), got {s}")
    # A pixel of 1/s² the area (a smaller bin of the same native pixels): 1/s² the light, the
    # full well, the dark current and the gain's inverse, 1/s the read noise and DSNU. The
    # exposure is then unchanged and the shot noise relative to the signal grows by s.
    sen, a = n.sensor, 1.0 / (s * s)
    return {"sensor.saturation_e": sen["saturation_e"] * a, "sensor.gain_dn_per_e": sen["gain_dn_per_e"] / a,
            "sensor.dark_noise_e": sen["dark_noise_e"] / s, "sensor.dsnu_e": sen["dsnu_e"] / s,
            "sensor.dark_current_e_per_s": sen["dark_current_e_per_s"] * a,
            "sensor.projector_gain": float(sen.get("projector_gain", 1.0)) * a,
            "sensor.ambient_level": n.ambient_level_in_force * a}


#: The ISP-rendering steps of :func:`_isp_rendering`: strength k applies the first k.
ISP_STEPS: tuple[tuple[str, dict[str, Any]], ...] = (
    ("edge-aware demosaic", {"isp.demosaic": "ea"}),
    ("sRGB tone curve", {"isp.tone": "srgb"}),
)


def _isp_rendering(s: float, n: NominalCamera) -> dict[str, Any]:
    k = int(round(s))
    if k != s or not 0 <= k <= len(ISP_STEPS):
        raise ConfigError(f"study.factors.isp_rendering: strength must be 0..{len(ISP_STEPS)}, got {s}")
    out: dict[str, Any] = {}
    for _, d in ISP_STEPS[:k]:
        out.update(d)
    return out


FACTORS.add("ambient", Factor(
    "ambient light", "ambient/projector ratio", False, _ambient,
    "the absolute ambient/projector ratio of the camera's response on a white surface at the reference point "
    "(synth.scene.lights): the scenes rendered at the largest ratio, the ambient pass scaled by ratio / rendered"))
FACTORS.add("crosstalk", Factor(
    "channel crosstalk, per camera", "s", False, _crosstalk,
    "left camera sensor.crosstalk_matrix = I + s·L (green leaks 0.6 s into red and blue), right camera "
    "sensor_right.crosstalk_matrix = I + s·L' (a red-shifted green filter: red leaks 0.6 s into green); rows sum to 1"))
FACTORS.add("white_balance", Factor(
    "white balance for the wrong illuminant", "illuminant index", False, _white_balance,
    "camera.wb_illuminant: the illuminant the ISP's white balance and CCM are computed for; 0 the projector's "
    f"white (the light there is), 1..{len(WB_ILLUMINANTS) - 1} {', '.join(WB_ILLUMINANTS[1:])} (an illuminant mismatch)",
    _measure_wb, "WB gain error %"))
FACTORS.add("isp_rendering", Factor(
    "ISP rendering", "steps", False, _isp_rendering,
    "0: nominal (bilinear demosaic, linear tone); 1: edge-aware demosaic; 2: + sRGB tone curve (PPN inverts the "
    "ISP's tone curve when it decodes the 8-bit image)"))
FACTORS.add("defocus", Factor(
    "camera defocus", "CoC px at the near end", False, _defocus,
    "optics.defocus depth at the f-number whose circle of confusion at z_near is s px; the transmittance "
    "is lowered with N² so that the light (and the noise) stays nominal"))
FACTORS.add("chromatic_aberration", Factor(
    "lateral chromatic aberration", "px (blue) at the corner", False, _chromatic,
    "optics.lateral_ca_ppm = k x (300, 0, -350) ppm with k such that blue moves s px at the image corner"))
FACTORS.add("projector_gamma", Factor(
    "projector gamma, uncompensated", "gamma", True, _gamma,
    "re-render: pattern.precompensate false with rig.projector.response gamma s (1 = the nominal, "
    "precompensated projector: linear light)"))
FACTORS.add("dlp_imbalance", Factor(
    "DLP exposure imbalance", "colour-cycle length x device", False, _dlp,
    "0: auto exposure synchronised to whole colour cycles; s > 0: unsynchronised (auto_exposure_sync free, "
    f"cap {DLP_FREE_CAP_S * 1e3:g} ms) with 4/s colour cycles per 60 Hz frame (the cycle s x as long)",
    _measure_dlp, "RMS primary-gain error %"))
FACTORS.add("rectification", Factor(
    "rectification residual", "vertical px", False, _rectification,
    "optics_right.rectification_error: a pitch error of the right camera's calibration that shifts its "
    "rectified image vertically by s px", _measure_rectification, "measured RMS vertical px"))
FACTORS.add("noise", Factor(
    "sensor noise", "x nominal shot noise", False, _noise,
    "s: a pixel of 1/s² the area (light, full well, gain, dark current scaled; read noise and DSNU by 1/s), same "
    "exposure: the noise relative to the signal grows by s (the quick mode's nominal already has a native IMX249 "
    "pixel's noise: 2 is a pixel of half its pitch)"))
