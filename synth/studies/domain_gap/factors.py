"""Physical factors of the domain-gap study's ablation (:data:`FACTORS`, one registry entry per
factor): a strength -> the sweep keys or render overrides that apply it."""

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


# Physical factors of the ablation
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class NominalCamera:
    """What the factors need to turn a strength into settings: read from the nominal render of
    the target scenes (calib.txt, config.yaml, one meta.json)."""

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

    @property
    def corner_radius_px(self) -> float:
        return math.hypot(self.width_px / 2.0, self.height_px / 2.0)


@dataclass(frozen=True)
class Factor:
    """One physical factor of the ablation.

    ``settings(strength, nominal)``: sweep keys (``needs_render`` False) or ``synth generate
    --set`` overrides (``needs_render`` True) that apply it at that strength; ``{}`` is the
    nominal camera and projector (no sweep, no render). ``measure(root)``: an optional measured
    value of the strength from the variant's meta.json (e.g. the DLP imbalance)."""

    label: str
    unit: str
    needs_render: bool
    settings: Callable[[float, NominalCamera], dict[str, Any]]
    doc: str
    measure: Callable[[Path], float] | None = None
    measure_unit: str = ""


FACTORS: Registry[Factor] = Registry("study factor")

#: Shape of the asymmetric crosstalk (row = output channel, rows sum to 0): green leaks into red
#: and blue most, as the overlapping passbands of a Bayer filter do; strength s adds s x this.
CROSSTALK_LEAK = np.array([[-0.7, 0.6, 0.1], [0.3, -0.6, 0.3], [0.1, 0.6, -0.7]])
#: Lateral colour of the study's reference lens, (R, G, B) ppm (synth.rig.lens thinlens defaults);
#: a strength scales it so that blue moves by that many px at the image corner.
CA_PPM_SHAPE = (300.0, 0.0, -350.0)
#: Exposure cap of the unsynchronised DLP points: not a whole number of colour cycles at 1, 2 or
#: 4 cycles per frame (60 Hz: 11.4, 5.7, 2.85 cycles), so capped frames are unbalanced too.
DLP_FREE_CAP_S = 0.0475


def _ambient(s: float, n: NominalCamera) -> dict[str, Any]:
    level = float(n.sensor.get("ambient_level", 1.0))
    return {} if s == 1.0 else {"ambient.level": s * level}


def _crosstalk(s: float, n: NominalCamera) -> dict[str, Any]:
    if s == 0.0:
        return {}
    m = np.eye(3) + s * CROSSTALK_LEAK
    return {"sensor.crosstalk_matrix": [[round(float(v), 12) for v in row] for row in m]}


def _white_balance(s: float, n: NominalCamera) -> dict[str, Any]:
    if s == 0.0:
        return {}
    r, g, b = n.wb_gains
    return {"isp.white_balance": "fixed", "isp.wb_gains": [r * (1.0 + s), g, b / (1.0 + s)]}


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


def _measure_dlp(root: Path) -> float:
    """RMS over samples and primaries of (per-primary gain - 1) of the left camera, %."""
    dev = []
    for f in sorted((root / "samples").iterdir()):
        m = json.loads((f / "meta.json").read_text(encoding="utf-8"))
        g = m["cameras"][0]["sensor"].get("projector_primary_gains")
        if g is not None:
            dev.extend(np.asarray(g, dtype=float) - 1.0)
    return float(100.0 * np.sqrt(np.mean(np.square(dev)))) if dev else 0.0


def _rectification(s: float, n: NominalCamera) -> dict[str, Any]:
    if s == 0.0:
        return {}
    pitch = math.degrees(math.atan(s / n.fx_px))  # vertical shift of the rectified image ≈ f·tan(angle)
    return {"optics_right.rectification_error.rotation_deg": [round(pitch, 9), 0.0, 0.0]}


def _measure_rectification(root: Path) -> float:
    """Mean RMS residual vertical disparity over the samples (meta.json), px."""
    v = [json.loads((f / "meta.json").read_text(encoding="utf-8"))["rectification_vertical_disparity_px"]["rms_px"]
         for f in sorted((root / "samples").iterdir())]
    return float(np.mean(v))


def _noise(s: float, n: NominalCamera) -> dict[str, Any]:
    if s == 1.0:
        return {}
    if s == 0.0:
        return {"sensor.noise": False}
    # A pixel of 1/s² the area (a smaller bin of the same native pixels): 1/s² the light, the
    # full well, the dark current and the gain's inverse, 1/s the read noise and DSNU. The
    # exposure is then unchanged and the shot noise relative to the signal grows by s.
    sen, a = n.sensor, 1.0 / (s * s)
    return {"sensor.saturation_e": sen["saturation_e"] * a, "sensor.gain_dn_per_e": sen["gain_dn_per_e"] / a,
            "sensor.dark_noise_e": sen["dark_noise_e"] / s, "sensor.dsnu_e": sen["dsnu_e"] / s,
            "sensor.dark_current_e_per_s": sen["dark_current_e_per_s"] * a,
            "sensor.projector_gain": float(sen.get("projector_gain", 1.0)) * a,
            "sensor.ambient_level": float(sen.get("ambient_level", 1.0)) * a}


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
    "ambient level", "x nominal", False, _ambient,
    "sensor.ambient_level (the ambient pass's scale); 1 = as rendered, 0 = no ambient light"))
FACTORS.add("crosstalk", Factor(
    "channel crosstalk (asymmetric)", "s", False, _crosstalk,
    "sensor.crosstalk_matrix = I + s·L, L: green leaks 0.6 s into red and blue, red and blue 0.3 s into "
    "green, 0.1 s red<->blue (rows sum to 1)"))
FACTORS.add("white_balance", Factor(
    "white-balance error (ISP)", "relative gain error", False, _white_balance,
    "isp.white_balance fixed at the nominal gains x (1+s, 1, 1/(1+s)) (R, G, B): a wrong WB"))
FACTORS.add("isp_rendering", Factor(
    "ISP rendering", "steps", False, _isp_rendering,
    "0: nominal (bilinear demosaic, linear tone); 1: edge-aware demosaic; 2: + sRGB tone curve (the RGB "
    "images only: PPN decodes the ISP's linear output)"))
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
    "0: noise off; s: a pixel of 1/s² the area (light, full well, gain, dark current scaled; read noise "
    "and DSNU by 1/s), same exposure: the noise relative to the signal grows by s"))
