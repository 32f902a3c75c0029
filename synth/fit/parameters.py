"""The fitted parameters: one registry entry per config key.

An entry (:class:`FitParameter`) says which fit block estimates the key, how ``synth fit
simulate`` draws a "true" value for it (a plausible range for the paper's class of rig), and how a
round trip scores the fitted value against the truth (the error in the target's unit, and the
target of issue 23). Adding a parameter is one :data:`FIT_PARAMETERS` entry plus its estimate in
its block (:mod:`synth.fit.blocks`).

Values are plain data as they go into a config overlay (``truth.yaml`` / ``fitted.yaml``: dotted
key -> value).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from synth.config import GenerateConfig
from synth.registry import Registry

__all__ = ["FIT_PARAMETERS", "FitParameter", "draw_truth", "round_trip_errors"]

Drawn = dict[str, Any]


@dataclass(frozen=True)
class FitParameter:
    """One fitted config key."""

    key: str
    block: str
    unit: str
    doc: str
    #: ``draw(rng, drawn_so_far, base_config) -> value`` for ``synth fit simulate``; None: not drawn
    draw: Callable[[np.random.Generator, Drawn, GenerateConfig], Any] | None = None
    #: ``error(fitted_value, truth_overlay) -> float`` in the unit of ``target``
    error: Callable[[Any, Drawn], float] | None = None
    #: the round-trip target (None: reported without one) and how it reads
    target: float | None = None
    target_text: str = ""
    #: keys written with it into an overlay (e.g. the scalar crosstalk cleared beside the matrix)
    companions: dict[str, Any] = field(default_factory=dict)
    #: whether the base config must satisfy something for the key to apply (None: always)
    applies: Callable[[GenerateConfig], str | None] | None = None
    #: how ``error`` reads: "relative" or "fraction" (shown in %), or "absolute" (in ``unit``)
    error_kind: str = "relative"

    def format_error(self, err: float) -> str:
        return f"{100 * err:.3g} %" if self.error_kind != "absolute" else f"{err:.3g} {self.unit}".strip()


def _rel(key: str) -> Callable[[Any, Drawn], float]:
    return lambda v, truth: abs(float(v) / float(truth[key]) - 1.0)


def _abs(key: str) -> Callable[[Any, Drawn], float]:
    return lambda v, truth: abs(float(v) - float(truth[key]))


def _full_scale(cfg: GenerateConfig) -> float:
    return float(2**cfg.camera.sensor.bit_depth - 1)


def _thin_lens(cfg: GenerateConfig) -> str | None:
    o = cfg.camera.optics
    if not o.thin_lens or o.defocus == "none":
        return "camera.optics has no defocus (model pinhole or defocus none): focus and f-number are invisible"
    return None


def _projector_thin_lens(cfg: GenerateConfig) -> str | None:
    if not cfg.rig.projector.optics.thin_lens:
        return "rig.projector.optics.model is pinhole: the projector has no focus"
    return None


def _response_curve(truth: Drawn, k: int, drive: np.ndarray) -> np.ndarray:
    g = truth["rig.projector.response.gamma"]
    return np.power(drive, float(g[k]))


def _lut_error(rows: Any, truth: Drawn) -> float:
    """RMS (over 256 drive levels and the three primaries) of the fitted curve against the true
    one, as a fraction of full scale."""
    a = np.asarray(rows, dtype=np.float64)
    d = np.linspace(0.0, 1.0, 256)
    err = [np.interp(d, a[:, 0], a[:, 1 + k]) - _response_curve(truth, k, d) for k in range(3)]
    return float(np.sqrt(np.mean(np.square(err))))


def _gamma_error(v: Any, truth: Drawn) -> float:
    t = truth["rig.projector.response.gamma"]
    return float(max(abs(float(a) / float(b) - 1.0) for a, b in zip(v, t)))


def _matrix_error(v: Any, truth: Drawn) -> float:
    return float(np.max(np.abs(np.asarray(v, float) - np.asarray(truth["camera.sensor.crosstalk_matrix"], float))))


def _corner_error(v: Any, truth: Drawn) -> float:
    """Relative error of the relative illumination at the image corner (the cos⁴ part is the same
    in both, so it is that of 1 - loss)."""
    return abs((1.0 - float(v)) / (1.0 - float(truth["camera.optics.vignetting"])) - 1.0)


def _draw_k(rng: np.random.Generator, d: Drawn, cfg: GenerateConfig) -> float:
    # the full well lands at 80-97 % of the ADC range above the black level
    headroom = _full_scale(cfg) - d["camera.sensor.black_level_dn"] - 2.0
    return float(headroom / d["camera.sensor.saturation_e"] * rng.uniform(0.80, 0.97))


def _draw_dark_noise(rng: np.random.Generator, d: Drawn, cfg: GenerateConfig) -> float:
    # EMVA 1288 needs the dark noise above ~0.5 DN (else quantisation hides it): K σ_d >= 0.65 DN
    lo = max(2.5, 0.65 / d["camera.sensor.gain_dn_per_e"])
    return float(rng.uniform(lo, max(lo * 1.5, 14.0)))


def _draw_matrix(rng: np.random.Generator, d: Drawn, cfg: GenerateConfig) -> list[list[float]]:
    """Charge-conserving mixing: off-diagonal leaks 0-5 %, each column summing to 1."""
    m = rng.uniform(0.0, 0.05, size=(3, 3))
    np.fill_diagonal(m, 0.0)
    m[np.diag_indices(3)] = 1.0 - m.sum(axis=0)
    return [[round(float(x), 6) for x in row] for row in m]


def _u(lo: float, hi: float, digits: int = 6) -> Callable[[np.random.Generator, Drawn, GenerateConfig], float]:
    return lambda rng, d, cfg: round(float(rng.uniform(lo, hi)), digits)


def _log_u(lo: float, hi: float) -> Callable[[np.random.Generator, Drawn, GenerateConfig], float]:
    return lambda rng, d, cfg: round(float(math.exp(rng.uniform(math.log(lo), math.log(hi)))), 4)


#: key -> the fitted parameter; registry order is the drawing order (later draws may read earlier ones)
FIT_PARAMETERS: Registry[FitParameter] = Registry("fitted parameter")
for _p in (
    FitParameter("camera.sensor.saturation_e", "sensor", "e-", "saturation capacity (the plateau of an overexposed "
                 "frame over K)", _u(12000.0, 40000.0, 1), _rel("camera.sensor.saturation_e"), None, "(no target)"),
    FitParameter("camera.sensor.black_level_dn", "sensor", "DN", "black level: the dark mean extrapolated to zero "
                 "exposure", lambda rng, d, cfg: round(float(rng.uniform(8.0, 64.0) * _full_scale(cfg) / 4095.0), 3),
                 _abs("camera.sensor.black_level_dn"), 0.5, "±0.5 DN", error_kind="absolute"),
    FitParameter("camera.sensor.gain_dn_per_e", "sensor", "DN/e-", "system gain K: slope of the photon transfer "
                 "(EMVA 1288)", _draw_k, _rel("camera.sensor.gain_dn_per_e"), 0.02, "±2 %"),
    FitParameter("camera.sensor.dark_noise_e", "sensor", "e- rms", "temporal dark noise σ_d (EMVA 1288)",
                 _draw_dark_noise, _rel("camera.sensor.dark_noise_e"), 0.05, "±5 %"),
    FitParameter("camera.sensor.dark_current_e_per_s", "sensor", "e-/s", "dark current: slope of the dark mean "
                 "against exposure", _log_u(1.0, 100.0), _rel("camera.sensor.dark_current_e_per_s"), None,
                 "(no target)"),
    FitParameter("camera.sensor.dsnu_e", "sensor", "e- rms", "dark signal non-uniformity (spatial, from the "
                 "dark stack)", _u(0.5, 4.0), _rel("camera.sensor.dsnu_e"), 0.10, "±10 %"),
    FitParameter("camera.sensor.row_noise_e", "sensor", "e- rms", "row fixed-pattern noise (the row means of the "
                 "dark stack)", _u(0.1, 0.8), _rel("camera.sensor.row_noise_e"), None, "(no target)"),
    FitParameter("camera.sensor.column_noise_e", "sensor", "e- rms", "column fixed-pattern noise (the column means of "
                 "the dark stack)", _u(0.1, 0.8), _rel("camera.sensor.column_noise_e"), None, "(no target)"),
    FitParameter("camera.sensor.prnu_pct", "sensor", "%", "photo-response non-uniformity (spatial, from the "
                 "grey stack, high-passed)", _u(0.3, 1.5), _rel("camera.sensor.prnu_pct"), 0.10, "±10 %"),
    FitParameter("camera.sensor.crosstalk_matrix", "crosstalk", "", "3x3 channel mixing (column sums 1) from "
                 "the single-primary frames and the spectral models", _draw_matrix, _matrix_error, 0.005,
                 "±0.005 per coefficient", companions={"camera.sensor.crosstalk": None}, error_kind="absolute"),
    FitParameter("rig.projector.response.gamma", "response", "", "display gamma per primary (R, G, B)",
                 lambda rng, d, cfg: [round(float(x), 4) for x in rng.uniform(1.8, 2.6, size=3)], _gamma_error, 0.01,
                 "±1 %", companions={"rig.projector.response.model": "gamma"}),
    FitParameter("rig.projector.response.lut", "response", "of full scale", "measured response per primary "
                 "(rows drive, r, g, b; monotone cubic through the levels)", None, _lut_error, 0.005,
                 "RMS ≤ 0.5 % of full scale", error_kind="fraction"),
    FitParameter("rig.projector.response.contrast_ratio", "response", "", "full white over full black",
                 _log_u(300.0, 3000.0), _rel("rig.projector.response.contrast_ratio"), 0.10, "±10 %"),
    FitParameter("camera.optics.vignetting", "vignetting", "", "mechanical vignetting: light lost at the corner "
                 "(on top of cos⁴)", _u(0.02, 0.20), _corner_error, 0.01, "±1 % at the corner"),
    FitParameter("camera.optics.vignetting_onset", "vignetting", "", "radius where mechanical vignetting starts "
                 "(fraction of the corner radius)", _u(0.3, 0.8), _abs("camera.optics.vignetting_onset"), None,
                 "(no target)", error_kind="absolute"),
    FitParameter("camera.optics.blur_sigma_px", "lens", "native px", "Gaussian aberration blur",
                 _u(0.2, 1.2), _rel("camera.optics.blur_sigma_px"), 0.05, "±5 %"),
    FitParameter("camera.optics.focus_distance_m", "lens", "m", "camera focus distance (slanted edges against "
                 "depth)", _u(0.6, 1.0), _rel("camera.optics.focus_distance_m"), 0.02, "±2 %", applies=_thin_lens),
    FitParameter("camera.optics.f_number", "lens", "", "camera f-number (the defocus slope against 1/z)",
                 _u(2.8, 5.6), _rel("camera.optics.f_number"), 0.05, "±5 %", applies=_thin_lens),
    FitParameter("rig.projector.optics.focus_distance_m", "projector_focus", "m", "projector focus distance "
                 "(fringe modulation against depth)", _u(0.6, 1.2), _rel("rig.projector.optics.focus_distance_m"),
                 0.02, "±2 %", applies=_projector_thin_lens),
    FitParameter("rig.projector.optics.f_number", "projector_focus", "", "projector f-number", _u(1.5, 2.8),
                 _rel("rig.projector.optics.f_number"), 0.05, "±5 %", applies=_projector_thin_lens),
):
    FIT_PARAMETERS.add(_p.key, _p)


def draw_truth(cfg: GenerateConfig, seed: int) -> dict[str, Any]:
    """A "true" rig: every registry entry that draws and applies to ``cfg``, drawn from ``seed``,
    as a dotted-key overlay (with the entries' companion keys)."""
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 23]))
    drawn: Drawn = {}
    for p in FIT_PARAMETERS.values():
        if p.draw is None or (p.applies is not None and p.applies(cfg) is not None):
            continue
        drawn[p.key] = p.draw(rng, drawn, cfg)
    out: dict[str, Any] = {}
    for key, value in drawn.items():
        out.update(FIT_PARAMETERS[key].companions)
        out[key] = value
    return out


def round_trip_errors(estimates: dict[str, Any], truth: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """Per registry key: the fitted value's error against the truth and whether it meets the
    target; keys the fit left out are reported as such (with the reason when given).

    ``estimates``: key -> {"value": ..., "fitted": bool, "reason": str} (``fit.json``)."""
    out: dict[str, dict[str, Any]] = {}
    for key, p in FIT_PARAMETERS.items():
        est = estimates.get(key)
        known = key in truth or (key == "rig.projector.response.lut" and "rig.projector.response.gamma" in truth)
        if not known or p.error is None:
            continue
        if est is None or not est.get("fitted", False):
            out[key] = {"fitted": False, "reason": (est or {}).get("reason", "not estimated"),
                        "target": p.target, "target_text": p.target_text}
            continue
        err = float(p.error(est["value"], truth))
        out[key] = {"fitted": True, "error": err, "target": p.target, "target_text": p.target_text,
                    "met": None if p.target is None else bool(err <= p.target)}
    return out
