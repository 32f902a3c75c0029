"""The domain-gap study (``synth study``): the paper's Table 1 and a factor-by-factor ablation,
with seeds, confidence intervals and a plateau criterion, on synthetic data.

Renders (``synth generate``; the only Mitsuba work, recorded in ``result["renders"]``)::

    source            speckle scenes (source seed), the nominal camera and projector
    target_nominal    unseen scenes (target seed), the nominal camera and projector
    target_render_*   the same unseen scenes re-rendered with a projector setting that needs a
                      render (the uncompensated projector gamma: the target's and the ablation's)

Everything else is a ``synth sweep`` of those linear passes (Mitsuba never runs):

``textured``  the SceneFlow analogue: the source re-developed with the projector off and the
              ambient raised (:attr:`StudyConfig.textured`)
``speckle``   the source as rendered
``target``    the real-like target: the uncompensated-gamma render of the unseen scenes,
              re-developed with defocus, chromatic aberration, a DLP exposure imbalance, a
              rectification residual and another ISP (:attr:`StudyConfig.target_factors`,
              :attr:`StudyConfig.target_extra`)
ablation      one physical factor at a time (:data:`FACTORS`) at several strengths, on the
              nominal render of the unseen scenes (``projector_gamma`` uses the re-renders)

Networks: :data:`TRAIN_RUNS` x :attr:`StudyConfig.seeds` (the seed sets the weights, the batch
order and the augmentation). Each run trains until its in-domain validation EPE plateaus
(:class:`PlateauConfig`, :func:`plateau_reached`) or its step cap is reached; the report
records which.

Statistics: every network figure is the mean over seeds with a two-sided 95 % Student-t
interval, ``mean ± t_{0.975, n-1} s / sqrt(n)`` (:func:`mean_ci`). SGBM has no seed: its figures
are exact (zero width). An ordering of the paper *holds* or *fails* only when the intervals
separate (:func:`evaluate_claim`), otherwise it is *not resolved*. An ablation effect is the
per-seed paired difference EPE(strength) - EPE(zero) of the same network, with its interval.

Output folder::

    renders/<name>/                 generated datasets
    domains/{textured,target}/      sweeps
    ablation/<factor>/s<k>/         sweeps (one per non-nominal strength)
    runs/<run>/seed<k>/             training runs (synth train layout + study_run.json)
    study.json  study.md  table.txt  *.png
"""

from __future__ import annotations

import json
import math
import os
import resource
import shutil
import threading
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

import numpy as np

from synth.errors import ConfigError
from synth.registry import Registry



#: Training runs: name -> (source domain, input, label in the table).
TRAIN_RUNS: dict[str, tuple[str, str, str]] = {
    "textured_rgb": ("textured", "rgb", "textured (SceneFlow)"),
    "textured_ppn": ("textured", "ppn", "textured+PPN (SceneFlow+PPN)"),
    "speckle_ppn": ("speckle", "ppn", "speckle+PPN"),
    "speckle_rgb": ("speckle", "rgb", "speckle (RGB)"),
}
TABLE_RUNS = ("textured_rgb", "textured_ppn", "speckle_ppn")
#: The ablation's two networks: label -> (run, input it is scored on).
ABLATION_NETS = {"RGB-trained": ("speckle_rgb", "rgb"), "PPN-trained": ("speckle_ppn", "ppn")}
INPUTS = ("rgb", "ppn")

Status = Literal["holds", "fails", "not resolved"]


# --------------------------------------------------------------------------------------------
# Statistics
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class MeanCI:
    """Mean of independent repeats with a two-sided Student-t interval ``mean ± half_width``.

    ``half_width`` is ``t_{(1+c)/2, n-1} · s / sqrt(n)`` (s: the sample standard deviation); inf
    for a single repeat of a random quantity, 0 for an exact one (:meth:`exact`)."""

    mean: float
    half_width: float
    n: int
    values: tuple[float, ...] = ()
    confidence: float = 0.95

    @property
    def lo(self) -> float:
        return self.mean - self.half_width

    @property
    def hi(self) -> float:
        return self.mean + self.half_width

    @classmethod
    def exact(cls, value: float) -> "MeanCI":
        return cls(float(value), 0.0, 1, (float(value),))

    def as_dict(self) -> dict[str, Any]:
        return {"mean": self.mean, "half_width": self.half_width, "lo": self.lo, "hi": self.hi, "n": self.n,
                "values": list(self.values), "confidence": self.confidence}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "MeanCI":
        return cls(float(d["mean"]), float(d["half_width"]), int(d["n"]), tuple(d.get("values", ())),
                   float(d.get("confidence", 0.95)))

    def text(self, digits: int = 2) -> str:
        if self.half_width == 0.0:
            return f"{self.mean:.{digits}f}"
        return f"{self.mean:.{digits}f} ± {self.half_width:.{digits}f}"


def mean_ci(values: Iterable[float], confidence: float = 0.95) -> MeanCI:
    """Mean ± ``t_{(1+confidence)/2, n-1} · s / sqrt(n)`` over repeats (seeds).

    >>> c = mean_ci([1.0, 2.0, 3.0])   # s = 1, t_{0.975, 2} = 4.3027
    >>> round(c.mean, 3), round(c.half_width, 3)
    (2.0, 2.484)
    """
    from scipy import stats

    v = np.asarray(list(values), dtype=np.float64)
    if v.size == 0:
        raise ConfigError("mean_ci: no values")
    if not 0.0 < confidence < 1.0:
        raise ConfigError(f"mean_ci: confidence must lie in (0, 1), got {confidence}")
    m = float(v.mean())
    if v.size == 1 or not np.all(np.isfinite(v)):
        return MeanCI(m, math.inf, int(v.size), tuple(map(float, v)), confidence)
    s = float(v.std(ddof=1))
    t = float(stats.t.ppf(0.5 + confidence / 2.0, v.size - 1))
    return MeanCI(m, t * s / math.sqrt(v.size), int(v.size), tuple(map(float, v)), confidence)


def compare(a: MeanCI, b: MeanCI) -> Literal["lower", "higher", "overlap"]:
    """``lower`` when a's interval lies wholly below b's, ``higher`` when wholly above."""
    if a.hi < b.lo:
        return "lower"
    if a.lo > b.hi:
        return "higher"
    return "overlap"


@dataclass(frozen=True)
class Claim:
    """One ordering of the paper (§4.3) on target EPE, lower is better.

    ``kind``: ``less`` (a beats b), ``best`` (a beats every other table row) or ``worst`` (a is
    worse than every other table row); ``a``, ``b`` are (run, target input)."""

    text: str
    kind: Literal["less", "best", "worst"]
    a: tuple[str, str]
    b: tuple[str, str] | None = None


#: The paper's orderings of its Table 1 (the five the study checks).
CLAIMS: tuple[Claim, ...] = (
    Claim("Speckle+PPN on target PPN is the best of the six", "best", ("speckle_ppn", "ppn")),
    Claim("SceneFlow+PPN beats SceneFlow (each on its own input)", "less", ("textured_ppn", "ppn"), ("textured_rgb", "rgb")),
    Claim("SceneFlow+PPN does better on target PPN than on target RGB", "less", ("textured_ppn", "ppn"), ("textured_ppn", "rgb")),
    Claim("Speckle+PPN on target RGB beats SceneFlow on target RGB", "less", ("speckle_ppn", "rgb"), ("textured_rgb", "rgb")),
    Claim("SceneFlow (RGB) fails worst on target PPN", "worst", ("textured_rgb", "ppn")),
)


def evaluate_claim(claim: Claim, cis: dict[tuple[str, str], MeanCI]) -> dict[str, Any]:
    """``holds`` when the intervals separate in the claimed direction, ``fails`` when they
    separate the other way, else ``not resolved``.

    For ``best``: holds when a's interval lies below every other row's, fails when some row's
    lies below a's. ``worst`` mirrors it."""
    a = cis[claim.a]
    if claim.kind == "less":
        assert claim.b is not None
        others = {claim.b: cis[claim.b]}
        rel = compare(a, cis[claim.b])
        status: Status = "holds" if rel == "lower" else "fails" if rel == "higher" else "not resolved"
    else:
        others = {k: v for k, v in cis.items() if k != claim.a}
        want, against = ("lower", "higher") if claim.kind == "best" else ("higher", "lower")
        rels = [compare(a, v) for v in others.values()]
        status = "holds" if all(r == want for r in rels) else "fails" if any(r == against for r in rels) else "not resolved"
    if claim.kind == "less":
        rival = claim.b
    else:  # the closest competitor: the best other row for "best", the worst other for "worst"
        pick = min if claim.kind == "best" else max
        rival = pick(others, key=lambda k: others[k].mean)
    return {"claim": claim.text, "kind": claim.kind, "status": status, "a": "/".join(claim.a), "a_epe": a.as_dict(),
            "b": "/".join(rival), "b_epe": cis[rival].as_dict()}


# --------------------------------------------------------------------------------------------
# Plateau criterion
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class PlateauConfig:
    """When a run stops: the in-domain validation EPE is measured every ``val_every_steps``;
    the run has plateaued when the best EPE of the last ``window_evals`` validations improves
    on the best before them by less than ``min_rel_improvement`` (relative), once at least
    ``min_steps`` steps are done. ``max_steps`` caps the run (and sets the one-cycle schedule's
    length, so the learning rate anneals to ~0 at the cap)."""

    val_every_steps: int = 100
    window_evals: int = 3
    min_rel_improvement: float = 0.02
    min_steps: int = 300
    max_steps: int = 1200

    def __post_init__(self) -> None:
        for name in ("val_every_steps", "window_evals", "max_steps"):
            if getattr(self, name) < 1:
                raise ConfigError(f"study.plateau.{name}: must be >= 1, got {getattr(self, name)}")
        if not 0.0 <= self.min_rel_improvement < 1.0:
            raise ConfigError(f"study.plateau.min_rel_improvement: must lie in [0, 1), got {self.min_rel_improvement}")
        if self.max_steps % self.val_every_steps:
            raise ConfigError(f"study.plateau.max_steps: must be a multiple of val_every_steps "
                              f"({self.val_every_steps}), got {self.max_steps}")


def plateau_reached(steps: Sequence[int], epes: Sequence[float], cfg: PlateauConfig) -> bool:
    """Whether the validation curve ``(steps, epes)`` has plateaued under ``cfg``.

    >>> cfg = PlateauConfig(window_evals=2, min_rel_improvement=0.05, min_steps=0)
    >>> plateau_reached([1, 2, 3, 4], [4.0, 3.0, 2.99, 2.98], cfg)   # (3.0 - 2.98) / 3.0 < 5 %
    True
    >>> plateau_reached([1, 2, 3, 4], [4.0, 3.0, 2.5, 2.4], cfg)
    False
    """
    if len(epes) <= cfg.window_evals or not steps or steps[-1] < cfg.min_steps:
        return False
    before = min(epes[: -cfg.window_evals])
    now = min(epes)
    if not math.isfinite(before) or before <= 0:
        return False
    return (before - now) / before < cfg.min_rel_improvement


# --------------------------------------------------------------------------------------------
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


# --------------------------------------------------------------------------------------------
# Configuration
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class StudyConfig:
    """The study's settings (presets: :data:`STUDY_MODES`).

    Attributes
    ----------
    generate_config
        ``synth generate`` YAML of every render (relative paths: to ``render_configs/``); it
        defines the nominal camera and projector.
    generate_overrides
        Extra ``--set KEY=VALUE`` for every render.
    num_source, num_target, source_seed, target_seed
        Samples and dataset seeds (different seeds: unseen target scenes).
    seeds
        Training seeds of every run (weights, batch order, augmentation); at least 2 for an
        interval, 3 for the study's claims.
    textured
        Sweep settings of the textured source domain (the SceneFlow analogue).
    target_factors, target_extra
        The real-like target: factor -> strength (:data:`FACTORS`) plus extra sweep keys; a
        render factor (``projector_gamma``) selects the target's render.
    factors
        Ablation: factor -> strengths, the first being the zero (the factor absent).
    train
        :class:`~synth.train.loop.TrainConfig` fields shared by every run (crop_hw, batch, lr,
        model, ...); ``steps``, ``val_every`` and ``seed`` come from ``plateau`` and ``seeds``.
    plateau
        The stopping rule (:class:`PlateauConfig`).
    masks
        Masks of training and scoring.
    workers
        Processes of ``synth generate``, sweeps, training (one torch thread each) and scoring.
    """

    generate_config: str = "study_quick.yaml"
    generate_overrides: tuple[str, ...] = ()
    num_source: int = 60
    num_target: int = 16
    source_seed: int = 100
    target_seed: int = 200
    seeds: tuple[int, ...] = (0, 1, 2, 3, 4)
    textured: dict[str, Any] = field(default_factory=lambda: {"projector.gain": 0.0, "ambient.level": 10.0})
    target_factors: dict[str, float] = field(default_factory=lambda: {
        "projector_gamma": 2.2, "defocus": 1.0, "chromatic_aberration": 0.6, "dlp_imbalance": 2.0,
        "rectification": 0.6, "isp_rendering": 2.0})
    target_extra: dict[str, Any] = field(default_factory=lambda: {"camera.wb_illuminant": "ambient"})
    factors: dict[str, tuple[float, ...]] = field(default_factory=lambda: {
        "ambient": (0.0, 1.0, 4.0, 16.0),
        "crosstalk": (0.0, 0.1, 0.2, 0.4),
        "white_balance": (0.0, 0.2, 0.5, 1.0),
        "isp_rendering": (0.0, 1.0, 2.0),
        "defocus": (0.0, 0.5, 1.0, 1.8),
        "chromatic_aberration": (0.0, 0.3, 0.6, 1.2),
        "projector_gamma": (1.0, 1.6, 2.2),
        "dlp_imbalance": (0.0, 1.0, 2.0, 4.0),
        "rectification": (0.0, 0.3, 0.6, 1.2),
        "noise": (0.0, 1.0, 4.0, 12.0, 48.0),
    })
    train: dict[str, Any] = field(default_factory=lambda: {"crop_hw": (64, 128), "batch": 4, "lr": 1e-3})
    plateau: PlateauConfig = field(default_factory=PlateauConfig)
    runs: tuple[str, ...] = tuple(TRAIN_RUNS)
    masks: str = "nocc+lit"
    workers: int = 2

    def __post_init__(self) -> None:
        if isinstance(self.plateau, dict):
            object.__setattr__(self, "plateau", PlateauConfig(**self.plateau))
        object.__setattr__(self, "factors", {k: tuple(float(x) for x in v) for k, v in self.factors.items()})
        for r in self.runs:
            if r not in TRAIN_RUNS:
                raise ConfigError(f"study.runs: unknown run {r!r} (choose from {', '.join(TRAIN_RUNS)})")
        missing = [r for r in (*TABLE_RUNS, *(run for run, _ in ABLATION_NETS.values())) if r not in self.runs]
        if missing:
            raise ConfigError(f"study.runs: the table and the ablation need {sorted(set(missing))}")
        if self.num_source < 5 or self.num_target < 1:
            raise ConfigError(f"study: num_source must be >= 5 (train, val and test), num_target >= 1; got "
                              f"{self.num_source}, {self.num_target}")
        if self.source_seed == self.target_seed:
            raise ConfigError("study: target_seed must differ from source_seed (unseen scenes)")
        if len(self.seeds) < 2 or len(set(self.seeds)) != len(self.seeds):
            raise ConfigError(f"study.seeds: need at least 2 distinct seeds for an interval, got {list(self.seeds)}")
        if self.workers < 1:
            raise ConfigError(f"study.workers: must be >= 1, got {self.workers}")
        for name, strengths in {**self.factors, **{k: (v,) for k, v in self.target_factors.items()}}.items():
            FACTORS.get_method(name, key="study.factors")
            if not strengths:
                raise ConfigError(f"study.factors.{name}: give at least the zero strength")
        for name, strengths in self.factors.items():
            if len(strengths) < 2:
                raise ConfigError(f"study.factors.{name}: need the zero and at least one strength, got {list(strengths)}")
        forbidden = {"steps", "val_every", "seed", "dataset", "input", "masks"} & set(self.train)
        if forbidden:
            raise ConfigError(f"study.train: {sorted(forbidden)} are set by the study (plateau, seeds, runs)")


#: Presets of ``synth study --mode``. quick: this 2-core CPU machine, <= 30 min; full: a GPU node.
STUDY_MODES: dict[str, StudyConfig] = {
    "quick": StudyConfig(),
    "full": StudyConfig(
        generate_config="study_full.yaml", num_source=2000, num_target=200, seeds=(0, 1, 2, 3, 4),
        # strengths in px scale with the 6x larger image (960x600 instead of 160x100)
        target_factors={"projector_gamma": 2.2, "defocus": 6.0, "chromatic_aberration": 3.6, "dlp_imbalance": 2.0,
                        "rectification": 3.6, "isp_rendering": 2.0},
        factors={
            "ambient": (0.0, 1.0, 4.0, 16.0), "crosstalk": (0.0, 0.1, 0.2, 0.4),
            "white_balance": (0.0, 0.2, 0.5, 1.0), "isp_rendering": (0.0, 1.0, 2.0),
            "defocus": (0.0, 3.0, 6.0, 11.0), "chromatic_aberration": (0.0, 1.8, 3.6, 7.2),
            "projector_gamma": (1.0, 1.6, 2.2), "dlp_imbalance": (0.0, 1.0, 2.0, 4.0),
            "rectification": (0.0, 1.8, 3.6, 7.2), "noise": (0.0, 1.0, 2.0, 4.0)},
        train={"crop_hw": (256, 512), "batch": 8, "lr": 2e-4, "model_kwargs": {"channels": 64, "agg_channels": 64}},
        plateau=PlateauConfig(val_every_steps=2000, window_evals=3, min_rel_improvement=0.01, min_steps=10000,
                              max_steps=60000),
    ),
}


def study_config(mode: str, **overrides: Any) -> StudyConfig:
    """A preset of :data:`STUDY_MODES` with field overrides (``train``, ``factors`` and
    ``plateau`` fields are merged into the preset's, not replaced)."""
    if mode not in STUDY_MODES:
        raise ConfigError(f"--mode: {mode!r} is not one of {', '.join(STUDY_MODES)}")
    base = STUDY_MODES[mode]
    if "train" in overrides:
        overrides["train"] = {**base.train, **overrides["train"]}
    if "plateau" in overrides and isinstance(overrides["plateau"], dict):
        overrides["plateau"] = replace(base.plateau, **overrides["plateau"])
    return replace(base, **overrides)


# --------------------------------------------------------------------------------------------
# Datasets: renders and sweeps
# --------------------------------------------------------------------------------------------


def _resolve_config(path: str) -> Path:
    from synth.data import data_dir, preset_path

    p = Path(path)
    if not p.is_file():
        p = preset_path(path) or p
    if not p.is_file():
        raise ConfigError(f"study.generate_config: no file {path!r} (nor a preset in {data_dir('render_configs')})")
    return p


def _num_samples(root: Path) -> int:
    m = root / "manifest.json"
    return int(json.loads(m.read_text(encoding="utf-8")).get("num_samples", 0)) if m.is_file() else 0


def generate(cfg: StudyConfig, out: Path, num: int, seed: int, overrides: dict[str, Any], progress: bool) -> dict[str, Any]:
    """Generate (or finish, when ``out`` holds a partial dataset) ``num`` samples of the study's
    config with ``overrides``; returns its record (``rendered_now``: samples Mitsuba rendered in
    this call)."""
    from synth.config import load_config
    from synth.dataset.executors import ExecutorOptions
    from synth.dataset.generate import generate_dataset
    from synth.pipeline import GenerationContext

    before = _num_samples(out)
    t0 = time.perf_counter()
    if before < num:
        sets = [*cfg.generate_overrides, *(f"{k}={json.dumps(v)}" for k, v in overrides.items()), f"seed={seed}"]
        ctx = GenerationContext.build(load_config(_resolve_config(cfg.generate_config), sets))
        summary = generate_dataset(ctx, out, num, resume=out.exists(), progress=progress,
                                   options=ExecutorOptions(workers=cfg.workers))
        if not summary.ok:
            raise ConfigError(f"study: generating {out} failed: {summary.failure_text('study')}")
    return {"dataset": str(out), "seed": seed, "overrides": overrides, "num_samples": _num_samples(out),
            "rendered_now": _num_samples(out) - before, "seconds": round(time.perf_counter() - t0, 2)}


def sweep(source: Path, out: Path, settings: dict[str, Any], workers: int = 1, progress: bool = False) -> dict[str, Any]:
    """``synth sweep`` of ``source`` with ``settings`` (every key held at one value) into
    ``out``: one variant, ``out/v000``. Returns its record."""
    from synth.dataset.sweep import SWEEP_JSON, SweepAxis, make_plan, sweep_dataset

    axes = [SweepAxis(k, (v,)) for k, v in settings.items()] + [SweepAxis("export.write_raw", (False,))]
    t0 = time.perf_counter()
    sweep_dataset(source, out, make_plan(axes), resume=(out / SWEEP_JSON).is_file(), workers=workers, progress=progress)
    record = json.loads((out / SWEEP_JSON).read_text(encoding="utf-8"))
    root = out / record["variants"][0]["name"]
    return {"dataset": str(root), "source": str(source), "settings": settings, "num_samples": _num_samples(root),
            "seconds": round(time.perf_counter() - t0, 2)}


def _sweep_job(job: tuple[str, str, dict[str, Any]]) -> dict[str, Any]:
    source, out, settings = job
    return sweep(Path(source), Path(out), settings, workers=1, progress=False)


def all_folders(root: Path) -> list[Path]:
    from synth.train.samples import SPLIT_NAMES, read_split

    return sorted(f for s in SPLIT_NAMES for f in read_split(root, s))


def read_nominal(root: Path, near_z_m: float) -> NominalCamera:
    """The nominal camera of a rendered dataset (first sample's calib and meta, the config)."""
    import yaml

    from synth.io import read_calib

    folder = sorted((root / "samples").iterdir())[0]
    calib = read_calib(folder / "calib.txt")
    conf = yaml.safe_load((root / "config.yaml").read_text(encoding="utf-8"))
    meta = json.loads((folder / "meta.json").read_text(encoding="utf-8"))
    cam = meta["cameras"][0]
    optics = cam["optics"]["config"]
    return NominalCamera(
        fx_px=float(calib["K0"][0, 0]), width_px=int(calib["width"]), height_px=int(calib["height"]),
        focal_length_mm=float(conf["rig"]["camera"]["focal_length_mm"]), f_number=float(optics["f_number"]),
        transmittance=float(optics["transmittance"]), focus_distance_m=float(optics["focus_distance_m"]),
        near_z_m=near_z_m, wb_gains=tuple(float(g) for g in cam["isp"]["white_balance"]["gains"]),
        sensor=dict(conf["camera"]["sensor"]))


def merge_settings(parts: Iterable[tuple[str, dict[str, Any]]]) -> dict[str, Any]:
    """Union of several factors' settings; a key set twice to different values is an error."""
    out: dict[str, Any] = {}
    origin: dict[str, str] = {}
    for name, d in parts:
        for k, v in d.items():
            if k in out and out[k] != v:
                raise ConfigError(f"study.target_factors: {name} sets {k}={v!r}, {origin[k]} set {out[k]!r}")
            out[k], origin[k] = v, name
    return out


# --------------------------------------------------------------------------------------------
# Process pools (one torch thread per process)
# --------------------------------------------------------------------------------------------


def _init_worker() -> None:
    import torch

    torch.set_num_threads(1)


def pool_map(fn: Callable[[Any], Any], items: Sequence[Any], workers: int) -> list[Any]:
    """``[fn(x) for x in items]`` on ``workers`` spawned processes (in this process for 1)."""
    if workers <= 1 or len(items) <= 1:
        return [fn(x) for x in items]
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(max_workers=min(workers, len(items)), mp_context=mp.get_context("spawn"),
                             initializer=_init_worker) as ex:
        return list(ex.map(fn, items))


# --------------------------------------------------------------------------------------------
# Training to a plateau
# --------------------------------------------------------------------------------------------

RUN_RECORD = "study_run.json"
RUN_MODEL = "model_study.pth"
RUN_BEST = "model_study.json"


def train_to_plateau(tc: Any, out: Path, plateau: PlateauConfig, device: str = "cpu") -> dict[str, Any]:
    """Train ``tc`` (a TrainConfig with ``steps = plateau.max_steps`` and ``val_every =
    plateau.val_every_steps``) in chunks of ``val_every`` steps (``synth train``'s resume, the
    same run as one call) until :func:`plateau_reached` or the cap. Writes ``RUN_MODEL`` (the
    checkpoint of the best in-domain validation EPE: the val split selects the model, the test
    split and the target score it) and ``RUN_RECORD``; returns the record. Resumes an
    interrupted run."""
    from synth.train.loop import CHECKPOINT, LOG, read_log, train

    out = Path(out)
    if (out / RUN_RECORD).is_file() and (out / RUN_MODEL).is_file():
        return json.loads((out / RUN_RECORD).read_text(encoding="utf-8"))
    t0 = time.perf_counter()

    def curve() -> tuple[list[int], list[float]]:
        vals = [r for r in read_log(out / LOG) if "val" in r]
        return [int(r["step"]) for r in vals], [float(r["val"]["epe"]) for r in vals]

    def keep_best() -> None:
        # the checkpoint after a chunk is at its last validation step: keep it when that is the best
        best = steps[int(np.argmin(epes))]
        if best == steps[-1]:
            tmp = out / (RUN_MODEL + ".tmp")
            shutil.copyfile(out / CHECKPOINT, tmp)
            os.replace(tmp, out / RUN_MODEL)
            (out / RUN_BEST).write_text(json.dumps({"step": best}) + "\n", encoding="utf-8")

    steps, epes = curve()
    while not (steps and (steps[-1] >= plateau.max_steps or plateau_reached(steps, epes, plateau))):
        done = steps[-1] if steps else 0
        train(tc, out, resume=(out / CHECKPOINT).is_file(), progress=False, device=device,
              stop_after=done + plateau.val_every_steps)
        steps, epes = curve()
        keep_best()
    selected = json.loads((out / RUN_BEST).read_text(encoding="utf-8"))["step"]
    if selected != steps[int(np.argmin(epes))]:
        raise ConfigError(f"study: {out}: the kept model (step {selected}) is not the best validation; delete "
                          f"{RUN_MODEL} and {RUN_BEST} and rerun this run")
    plateaued = plateau_reached(steps, epes, plateau)
    train_lines = [r for r in read_log(out / LOG) if "loss" in r]
    record = {
        "stop_step": steps[-1], "plateaued": bool(plateaued),
        "stop_reason": "plateau" if plateaued else "step cap",
        "selected_step": selected, "selected_val_epe": min(epes),
        "val_steps": steps, "val_epe": epes, "best_val_epe": min(epes), "final_val_epe": epes[-1],
        "train_seconds": float(train_lines[-1]["seconds"]) if train_lines else 0.0,
        "wall_seconds": round(time.perf_counter() - t0, 2), "seed": tc.seed,
    }
    (out / RUN_RECORD).write_text(json.dumps(record, indent=2) + "\n", encoding="utf-8")
    return record


def _train_job(job: tuple[dict[str, Any], str, dict[str, Any], str]) -> dict[str, Any]:
    from synth.train.loop import TrainConfig

    tc, out, plateau, device = job
    return train_to_plateau(TrainConfig.from_dict(tc), Path(out), PlateauConfig(**plateau), device)


# --------------------------------------------------------------------------------------------
# Scoring
# --------------------------------------------------------------------------------------------

_MODELS: dict[str, Any] = {}


def score_folders(method: str, model_path: str | None, input_mode: str, folders: Sequence[Path], masks: str) -> dict[str, float]:
    """:class:`~synth.train.metrics.MetricAccumulator` result of ``sgbm`` or a trained network
    on ``folders``' stored ``input_mode`` pairs."""
    from synth.train.metrics import MetricAccumulator
    from synth.train.samples import load_ground_truth, parse_masks

    if not folders:
        raise ConfigError("study: nothing to score (no samples)")
    if method == "sgbm":
        from synth.train.evaluate import sgbm_predictor

        predict = sgbm_predictor(input_mode, fill=True)
    else:
        from synth.train.loop import load_model, network_predictor

        assert model_path is not None
        if model_path not in _MODELS:
            _MODELS[model_path] = load_model(model_path)[0]
        predict = network_predictor(_MODELS[model_path], input_mode)
    acc = MetricAccumulator()
    for f in folders:
        gt = load_ground_truth(f, 0, parse_masks(masks))
        acc.add(predict(f), gt.disparity_px, gt.valid)
    return acc.result()


def _score_job(job: tuple[str, str | None, str, str, str, str]) -> dict[str, float]:
    from synth.train.samples import read_split

    method, model_path, input_mode, root, split, masks = job
    folders = all_folders(Path(root)) if split == "all" else read_split(root, split)
    t0 = time.perf_counter()
    m = score_folders(method, model_path, input_mode, folders, masks)
    return {**m, "seconds": time.perf_counter() - t0}


# --------------------------------------------------------------------------------------------
# Load and timings
# --------------------------------------------------------------------------------------------


class LoadMonitor:
    """Samples the 1-minute load average every ``period_s`` in a thread (other users of the
    CPU show up as load beyond what the study itself uses)."""

    def __init__(self, period_s: float = 5.0) -> None:
        self.samples: list[float] = []
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, args=(period_s,), daemon=True)

    def _run(self, period_s: float) -> None:
        while not self._stop.is_set():
            self.samples.append(os.getloadavg()[0])
            self._stop.wait(period_s)

    def __enter__(self) -> "LoadMonitor":
        self._t.start()
        return self

    def __exit__(self, *exc: Any) -> None:
        self._stop.set()
        self._t.join()


def _cpu_seconds() -> float:
    """CPU time of this process and its finished children (pools, generate workers)."""
    s, c = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return s.ru_utime + s.ru_stime + c.ru_utime + c.ru_stime


# --------------------------------------------------------------------------------------------
# The study
# --------------------------------------------------------------------------------------------


def _ci_of(rows: Sequence[dict[str, float]], key: str) -> MeanCI:
    return mean_ci(r[key] for r in rows)


def run_study(cfg: StudyConfig, out_dir: str | Path, *, progress: bool = True,
              log: Callable[[str], None] = print) -> dict[str, Any]:
    """Run the whole study into ``out_dir`` (each stage skips the work whose output is complete,
    so an interrupted study resumes). Returns the result written to ``out_dir/study.json`` and
    writes the report ``study.md`` with its PNG plots."""
    import platform

    import torch

    from synth.train.loop import TrainConfig

    out = Path(out_dir).resolve()
    out.mkdir(parents=True, exist_ok=True)
    timings: dict[str, float] = {}
    cpu: dict[str, float] = {}
    t_all, c_all = time.perf_counter(), _cpu_seconds()
    load_start = os.getloadavg()

    def stage(name: str) -> Callable[[], None]:
        t0, c0 = time.perf_counter(), _cpu_seconds()
        log(f"[study] {name} ...")

        def done() -> None:
            timings[name] = round(time.perf_counter() - t0, 1)
            cpu[name] = round(_cpu_seconds() - c0, 1)

        return done

    monitor = LoadMonitor()
    monitor.__enter__()
    try:
        # ---- renders ---------------------------------------------------------------------
        done = stage("render")
        renders: list[dict[str, Any]] = []
        render_roots: dict[str, Path] = {}

        def render(name: str, num: int, seed: int, overrides: dict[str, Any]) -> Path:
            key = json.dumps([seed, overrides], sort_keys=True)
            if key not in render_roots:
                rec = generate(cfg, out / "renders" / name, num, seed, overrides, progress)
                renders.append({"name": name, **rec})
                render_roots[key] = Path(rec["dataset"])
            return render_roots[key]

        source = render("source", cfg.num_source, cfg.source_seed, {})
        tnominal = render("target_nominal", cfg.num_target, cfg.target_seed, {})
        nominal = read_nominal(tnominal, near_z_m=_near_z(tnominal))
        render_points: dict[tuple[str, float], Path] = {}
        for name, strengths in cfg.factors.items():
            f = FACTORS.get_method(name, key="study.factors")
            if f.needs_render:
                for s in strengths:
                    over = f.settings(s, nominal)
                    render_points[(name, s)] = render(f"target_{name}_{s:g}", cfg.num_target, cfg.target_seed, over) if over else tnominal
        target_render_over = merge_settings((n, FACTORS.get_method(n).settings(s, nominal))
                                            for n, s in cfg.target_factors.items() if FACTORS.get_method(n).needs_render)
        ttarget = render("target_render", cfg.num_target, cfg.target_seed, target_render_over) if target_render_over else tnominal
        done()

        # ---- sweeps ----------------------------------------------------------------------
        done = stage("sweeps")
        target_settings = merge_settings([*((n, FACTORS.get_method(n).settings(s, nominal)) for n, s in cfg.target_factors.items()
                                            if not FACTORS.get_method(n).needs_render), ("target_extra", cfg.target_extra)])
        jobs = [(str(source), str(out / "domains" / "textured"), dict(cfg.textured)),
                (str(ttarget), str(out / "domains" / "target"), target_settings)]
        points: list[dict[str, Any]] = []
        for name, strengths in cfg.factors.items():
            f = FACTORS.get_method(name)
            for k, s in enumerate(strengths):
                p = {"factor": name, "strength": s, "index": k}
                if f.needs_render:
                    p |= {"dataset": str(render_points[(name, s)]), "how": "render" if render_points[(name, s)] != tnominal else "nominal",
                          "settings": f.settings(s, nominal)}
                else:
                    st = f.settings(s, nominal)
                    p |= {"settings": st, "how": "sweep" if st else "nominal"}
                    if st:
                        p["dataset"] = str(out / "ablation" / name / f"s{k}" / "v000")
                        jobs.append((str(tnominal), str(out / "ablation" / name / f"s{k}"), st))
                    else:
                        p["dataset"] = str(tnominal)
                points.append(p)
        sweeps = pool_map(_sweep_job, jobs, cfg.workers)
        domains = {"speckle": source, "textured": Path(sweeps[0]["dataset"]), "target": Path(sweeps[1]["dataset"])}
        for p in points:
            f = FACTORS.get_method(p["factor"])
            if f.measure is not None:
                p["measured"] = f.measure(Path(p["dataset"]))
        target_measured = {f"{FACTORS[n].measure_unit} ({n})": FACTORS[n].measure(domains["target"])
                           for n in cfg.target_factors if FACTORS[n].measure is not None}
        done()

        # ---- training --------------------------------------------------------------------
        done = stage("training")
        device = "cuda" if torch.cuda.is_available() else "cpu"
        train_jobs, job_keys = [], []
        for name in cfg.runs:
            dom, inp, _ = TRAIN_RUNS[name]
            for seed in cfg.seeds:
                tc = TrainConfig(dataset=(str(domains[dom]),), input=inp, masks=cfg.masks, steps=cfg.plateau.max_steps,
                                 val_every=cfg.plateau.val_every_steps, ckpt_every=cfg.plateau.val_every_steps,
                                 seed=seed, **cfg.train)
                train_jobs.append((tc.to_dict(), str(out / "runs" / name / f"seed{seed}"), asdict(cfg.plateau), device))
                job_keys.append((name, seed))
        train_workers = 1 if device == "cuda" else cfg.workers
        records = pool_map(_train_job, train_jobs, train_workers)
        training: dict[str, dict[str, Any]] = {}
        for (name, seed), rec in zip(job_keys, records):
            training.setdefault(name, {})[str(seed)] = rec
        model_path = {(n, s): str(out / "runs" / n / f"seed{s}" / RUN_MODEL) for n, s in job_keys}
        done()

        # ---- scoring ---------------------------------------------------------------------
        done = stage("scoring")
        tasks: list[tuple[str, str | None, str, str, str, str]] = []
        index: dict[tuple, int] = {}

        def task(key: tuple, method: str, mpath: str | None, inp: str, root: Path, split: str) -> None:
            if key not in index:
                index[key] = len(tasks)
                tasks.append((method, mpath, inp, str(root), split, cfg.masks))

        for name in cfg.runs:
            dom, inp, _ = TRAIN_RUNS[name]
            for seed in cfg.seeds:
                task(("src", name, seed), "net", model_path[(name, seed)], inp, domains[dom], "test")
                if name in TABLE_RUNS:
                    for ti in INPUTS:
                        task(("tgt", name, seed, ti), "net", model_path[(name, seed)], ti, domains["target"], "all")
        for dom in ("speckle", "textured"):
            for ti in INPUTS:
                task(("sgbm_src", dom, ti), "sgbm", None, ti, domains[dom], "test")
        for ti in INPUTS:
            task(("sgbm_tgt", ti), "sgbm", None, ti, domains["target"], "all")
        for p in points:
            root = Path(p["dataset"])
            for label, (name, ti) in ABLATION_NETS.items():
                for seed in cfg.seeds:
                    task(("abl", str(root), name, seed, ti), "net", model_path[(name, seed)], ti, root, "all")
            for ti in INPUTS:
                task(("abl_sgbm", str(root), ti), "sgbm", None, ti, root, "all")
        scores = pool_map(_score_job, tasks, 1 if device == "cuda" else cfg.workers)
        metrics = [{k: v for k, v in s.items() if k != "seconds"} for s in scores]
        S = lambda key: metrics[index[key]]  # noqa: E731
        done()

        # ---- tables ----------------------------------------------------------------------
        done = stage("report")
        source_rows = {}
        for name in cfg.runs:
            dom, inp, label = TRAIN_RUNS[name]
            per = [S(("src", name, s)) for s in cfg.seeds]
            sg = S(("sgbm_src", dom, inp))
            epe = _ci_of(per, "epe")
            source_rows[name] = {"domain": dom, "input": inp, "label": label, "epe": epe.as_dict(),
                                 "d1": _ci_of(per, "d1").as_dict(), "sgbm_epe": sg["epe"], "sgbm_d1": sg["d1"],
                                 "beats_sgbm": bool(epe.hi < sg["epe"]), "per_seed": per}
        rows = []
        cis: dict[tuple[str, str], MeanCI] = {}
        for name in TABLE_RUNS:
            for ti in INPUTS:
                per = [S(("tgt", name, s, ti)) for s in cfg.seeds]
                cis[(name, ti)] = _ci_of(per, "epe")
                rows.append({"method": cfg.train.get("model", "small"), "run": name, "train_label": TRAIN_RUNS[name][2],
                             "eval_input": ti, "epe": cis[(name, ti)].as_dict(), "d1": _ci_of(per, "d1").as_dict(),
                             "bad1": _ci_of(per, "bad1").as_dict(), "per_seed": per})
        for ti in INPUTS:
            m = S(("sgbm_tgt", ti))
            rows.append({"method": "sgbm", "run": "sgbm", "train_label": f"(no training, {ti.upper()} input)",
                         "eval_input": ti, "epe": MeanCI.exact(m["epe"]).as_dict(), "d1": MeanCI.exact(m["d1"]).as_dict(),
                         "bad1": MeanCI.exact(m["bad1"]).as_dict(), "per_seed": [m]})
        orderings = [evaluate_claim(c, cis) for c in CLAIMS]
        degradation = {}
        for name in TABLE_RUNS:
            own = TRAIN_RUNS[name][1]
            ratios = [S(("tgt", name, s, own))["epe"] / S(("src", name, s))["epe"] for s in cfg.seeds]
            degradation[name] = {"input": own, "ratio": mean_ci(ratios).as_dict()}
        for ti in INPUTS:
            degradation[f"sgbm_{ti}"] = {"input": ti, "ratio": MeanCI.exact(
                S(("sgbm_tgt", ti))["epe"] / S(("sgbm_src", "speckle", ti))["epe"]).as_dict()}
        ablation = _ablation_results(cfg, points, S)
        timings["total"] = round(time.perf_counter() - t_all, 1)
        cpu["total"] = round(_cpu_seconds() - c_all, 1)
    finally:
        monitor.__exit__(None, None, None)
    load = {"cores": os.cpu_count(), "loadavg_at_start": list(load_start), "loadavg_at_end": list(os.getloadavg()),
            "loadavg_1min_mean": float(np.mean(monitor.samples)) if monitor.samples else float("nan"),
            "loadavg_1min_max": float(np.max(monitor.samples)) if monitor.samples else float("nan"),
            "study_cpu_seconds": cpu["total"],
            "study_cores_used_mean": cpu["total"] / max(timings["total"], 1e-9)}
    load["other_load_estimate"] = max(0.0, load["loadavg_1min_mean"] - load["study_cores_used_mean"])
    result = {
        "config": _plain(asdict(cfg)),
        "nominal_camera": _plain(asdict(nominal)),
        "domains": {k: str(v) for k, v in domains.items()},
        "target_settings": {"render": target_render_over, "sweep": target_settings},
        "target_measured": target_measured,
        "num_target_samples": len(all_folders(domains["target"])),
        "renders": renders,
        "sweeps": sweeps,
        "training": training,
        "source": source_rows,
        "rows": rows,
        "orderings": orderings,
        "degradation": degradation,
        "ablation": ablation,
        "timings_s": timings,
        "cpu_s": cpu,
        "load": load,
        "device": device,
        "host": {"platform": platform.platform(), "python": platform.python_version(), "torch": torch.__version__},
        "score_seconds": float(sum(s["seconds"] for s in scores)),
        "score_images": int(sum(s["n_images"] for s in scores)),
    }
    result["full_mode_estimate"] = full_mode_estimate(result, STUDY_MODES["full"])
    (out / "study.json").write_text(json.dumps(result, indent=2, default=str) + "\n", encoding="utf-8")
    (out / "table.txt").write_text(format_table(result) + "\n", encoding="utf-8")
    write_report(result, out)
    return result


def rewrite_report(out_dir: str | Path) -> dict[str, Any]:
    """Re-derive the verdicts and orderings of a finished study from the per-seed statistics in
    ``out_dir/study.json`` (pure functions of them: nothing is rendered, trained or scored again;
    the recorded timings stay those of the run) and rewrite ``study.json``, ``table.txt`` and
    ``study.md`` with its plots. For a study whose decision rules changed after it ran."""
    from synth.errors import InputFileError

    out = Path(out_dir).resolve()
    path = out / "study.json"
    try:
        result = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(f"{path}: no study.json (run `synth study --out {out_dir}` first)") from None
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise InputFileError(f"{path}: not a study result ({e})") from None
    try:
        for a in result["ablation"].values():
            a["verdict"] = factor_verdict(a["points"])
        cis = {(r["run"], r["eval_input"]): MeanCI.from_dict(r["epe"]) for r in result["rows"] if r["run"] != "sgbm"}
        result["orderings"] = [evaluate_claim(c, cis) for c in CLAIMS]
    except (KeyError, TypeError) as e:
        raise InputFileError(f"{path}: not a complete study result (missing {e})") from None
    path.write_text(json.dumps(result, indent=2, default=str) + "\n", encoding="utf-8")
    (out / "table.txt").write_text(format_table(result) + "\n", encoding="utf-8")
    write_report(result, out)
    return result


def _near_z(root: Path) -> float:
    import yaml

    conf = yaml.safe_load((root / "config.yaml").read_text(encoding="utf-8"))
    return float(conf["scene"]["z_range_m"][0])


def _plain(x: Any) -> Any:
    if isinstance(x, dict):
        return {str(k): _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    return x


def _ablation_results(cfg: StudyConfig, points: list[dict[str, Any]], S: Callable[[tuple], dict[str, float]]) -> dict[str, Any]:
    """Per factor: EPE of each ablation network (mean ± CI over seeds) and SGBM per strength,
    the paired change against the zero strength, and the verdict (:func:`factor_verdict`)."""
    out: dict[str, Any] = {}
    for name, strengths in cfg.factors.items():
        f = FACTORS.get_method(name)
        pts = [p for p in points if p["factor"] == name]
        zero_root = pts[0]["dataset"]
        for p in pts:
            root = p["dataset"]
            for label, (run, ti) in ABLATION_NETS.items():
                per = [S(("abl", root, run, s, ti))["epe"] for s in cfg.seeds]
                zero = [S(("abl", zero_root, run, s, ti))["epe"] for s in cfg.seeds]
                p[label] = {"epe": mean_ci(per).as_dict(),
                            "d1": mean_ci(S(("abl", root, run, s, ti))["d1"] for s in cfg.seeds).as_dict(),
                            "delta": mean_ci(a - b for a, b in zip(per, zero)).as_dict()}
            for ti in INPUTS:
                p[f"SGBM {ti.upper()}"] = S(("abl_sgbm", root, ti))["epe"]
        out[name] = {"label": f.label, "unit": f.unit, "doc": f.doc, "measure_unit": f.measure_unit,
                     "points": pts, "verdict": factor_verdict(pts)}
    return out


#: An ablation change counts as "none" when its whole interval lies within ± this fraction of the
#: network's EPE at zero strength (an equivalence margin; a wide interval around 0 is "unresolved").
NO_EFFECT_MARGIN = 0.10


def effect(deltas: Sequence[MeanCI], margin_px: float) -> Literal["raises", "lowers", "none", "unresolved"]:
    """``none`` if every strength's paired change lies within ``± margin_px`` (an equivalence
    test: a change resolved from 0 but inside the margin, e.g. 0.02 ± 0.01 px on a 2 px EPE, is
    no change that matters); else ``raises`` if some change is resolved above 0; else ``lowers``
    if some is resolved below 0; else ``unresolved`` (the seeds disagree too much to tell)."""
    if all(-margin_px <= d.lo and d.hi <= margin_px for d in deltas):
        return "none"
    if any(d.lo > 0 for d in deltas):
        return "raises"
    if any(d.hi < 0 for d in deltas):
        return "lowers"
    return "unresolved"


def factor_verdict(points: Sequence[dict[str, Any]], margin: float = NO_EFFECT_MARGIN) -> dict[str, Any]:
    """Whether PPN neutralises a factor, from the paired changes (EPE at a strength minus EPE at
    zero, per seed, with intervals) of the RGB- and PPN-trained networks over the non-zero
    strengths (:func:`effect`, margin ``margin`` x the network's EPE at zero):

    ``neutralised``     the RGB-trained net's EPE rises (resolved); the PPN-trained net's does not
                        change (within the margin) or falls
    ``reduced``         both rise, the PPN net's rise at the strongest level is resolved smaller
    ``not neutralised`` both rise, not resolved apart (or the PPN net's more)
    ``PPN only``        only the PPN-trained net's EPE rises
    ``harmless``        neither rises: both within the margin, or falling
    ``not resolved``    any other case (an interval too wide to tell)
    """
    d = {lab: [MeanCI.from_dict(p[lab]["delta"]) for p in points[1:]] for lab in ABLATION_NETS}
    m = {lab: margin * MeanCI.from_dict(points[0][lab]["epe"]).mean for lab in ABLATION_NETS}
    e_rgb, e_ppn = effect(d["RGB-trained"], m["RGB-trained"]), effect(d["PPN-trained"], m["PPN-trained"])
    last_rgb, last_ppn = d["RGB-trained"][-1], d["PPN-trained"][-1]
    calm = ("none", "lowers")
    if e_rgb == "raises" and e_ppn in calm:
        verdict = "neutralised"
    elif e_rgb == "raises" and e_ppn == "raises":
        verdict = "reduced" if compare(last_ppn, last_rgb) == "lower" else "not neutralised"
    elif e_ppn == "raises" and e_rgb in calm:
        verdict = "PPN only"
    elif e_rgb in calm and e_ppn in calm:
        verdict = "harmless"
    else:
        verdict = "not resolved"
    return {"verdict": verdict, "rgb_effect": e_rgb, "ppn_effect": e_ppn, "margin_px": m,
            "strongest_delta_rgb": last_rgb.as_dict(), "strongest_delta_ppn": last_ppn.as_dict()}


# --------------------------------------------------------------------------------------------
# Full-mode runtime estimate
# --------------------------------------------------------------------------------------------


def full_mode_estimate(result: dict[str, Any], full: StudyConfig) -> dict[str, Any]:
    """Runtime of ``full`` on this machine's CPU, extrapolated from the per-unit costs this run
    measured (an estimate: renders and development scale with pixels x spp, training steps with
    crop area x batch x model width², scoring with pixels). Not a GPU figure."""
    import yaml

    cfg = result["config"]
    quick_yaml = yaml.safe_load(_resolve_config(cfg["generate_config"]).read_text(encoding="utf-8"))
    full_yaml = yaml.safe_load(_resolve_config(full.generate_config).read_text(encoding="utf-8"))
    q_scale, f_scale = quick_yaml["rig"]["resolution_scale"], full_yaml["rig"]["resolution_scale"]
    px_ratio = (f_scale / q_scale) ** 2
    spp = lambda y: y.get("render", {}).get("projector_spp", 16) + y.get("render", {}).get("ambient_spp", 4)  # noqa: E731
    spp_ratio = spp(full_yaml) / spp(quick_yaml)
    rendered = sum(r["rendered_now"] for r in result["renders"])
    render_s = [r["seconds"] / r["rendered_now"] for r in result["renders"] if r["rendered_now"]]
    per_render = float(np.mean(render_s)) * cfg["workers"] if render_s else float("nan")  # CPU-seconds of one sample
    sweep_units = sum(s["num_samples"] for s in result["sweeps"])
    per_develop = result["timings_s"]["sweeps"] * cfg["workers"] / max(sweep_units, 1)
    steps = [r["stop_step"] for run in result["training"].values() for r in run.values()]
    tsec = [r["train_seconds"] for run in result["training"].values() for r in run.values()]
    per_step = float(np.sum(tsec) / np.sum(steps))
    qt, ft = cfg["train"], asdict(full)["train"]
    width = lambda t: t.get("model_kwargs", {}).get("channels", 32)  # noqa: E731
    step_ratio = (ft["crop_hw"][0] * ft["crop_hw"][1] * ft["batch"] / (qt["crop_hw"][0] * qt["crop_hw"][1] * qt["batch"])
                  * (width(ft) / width(qt)) ** 2)
    per_image = result["score_seconds"] / max(result["score_images"], 1)
    n_gamma = len([s for s in full.factors.get("projector_gamma", ()) if s != 1.0])
    n_render = full.num_source + full.num_target * (2 + n_gamma)
    n_points = sum(len(v) for v in full.factors.values())
    n_runs = len(full.runs) * len(full.seeds)
    n_images = (n_runs * full.num_source * 0.2 + len(full.seeds) * 6 * full.num_target
                + n_points * full.num_target * (2 * len(full.seeds) + 2))
    parts = {
        "render_cpu_h": n_render * per_render * px_ratio * spp_ratio / 3600,
        "sweeps_cpu_h": (full.num_source + full.num_target * (1 + n_points)) * per_develop * px_ratio / 3600,
        "training_cpu_h_at_cap": n_runs * full.plateau.max_steps * per_step * step_ratio / 3600,
        "scoring_cpu_h": n_images * per_image * px_ratio / 3600,
    }
    return {
        "command": "synth study --mode full --out DIR",
        "units": {"renders": n_render, "ablation_points": n_points, "runs": n_runs,
                  "steps_cap_per_run": full.plateau.max_steps, "scored_images": int(n_images)},
        "measured_here": {"render_cpu_s_per_sample": per_render, "develop_cpu_s_per_sample": per_develop,
                          "train_s_per_step": per_step, "score_s_per_image": per_image,
                          "samples_rendered": rendered},
        "ratios": {"pixels": px_ratio, "spp": spp_ratio, "train_step": step_ratio},
        "cpu_hours": parts,
        "note": ("estimate, linear extrapolation of this run's measured per-unit CPU costs; the GPU speed-up of "
                 "training and scoring was not measured (no GPU lent); rendering stays on the CPU (Mitsuba LLVM) "
                 "unless a CUDA variant is configured"),
    }


# --------------------------------------------------------------------------------------------
# Text table, plots, report
# --------------------------------------------------------------------------------------------


def _ci(d: dict[str, Any], digits: int = 2) -> str:
    return MeanCI.from_dict(d).text(digits)


def format_table(result: dict[str, Any]) -> str:
    """Table 1 layout (target scenes): one row per (training domain, target input), SGBM below,
    then the in-domain scores, the degradation ratios and the orderings."""
    n = len(result["config"]["seeds"])
    head = f"{'method':<7}{'trained on':<30}{'validated on':<14}{'EPE px':>16}{'D1 %':>16}"
    lines = [f"target: {result['num_target_samples']} unseen scenes; mean ± 95 % CI over {n} seeds", head, "-" * len(head)]
    for r in result["rows"]:
        lines.append(f"{r['method']:<7}{r['train_label']:<30}{'target ' + r['eval_input'].upper():<14}"
                     f"{_ci(r['epe']):>16}{_ci(r['d1'], 1):>16}")
    lines += ["", "in-domain (source test split):"]
    for name, s in result["source"].items():
        lines.append(f"  {name:<14} EPE {_ci(s['epe']):>14} px   SGBM {s['sgbm_epe']:.2f} px   "
                     f"{'beats SGBM' if s['beats_sgbm'] else 'does NOT beat SGBM'}")
    lines += ["", "cross-domain degradation (target EPE / in-domain EPE, own input):"]
    for k, v in result["degradation"].items():
        lines.append(f"  {k:<14} {_ci(v['ratio'])}x")
    lines += ["", "paper's orderings (target EPE; CIs must separate):"]
    for o in result["orderings"]:
        lines.append(f"  {o['status'].upper():<13} {o['claim']}: {o['a']} {_ci(o['a_epe'])} vs {o['b']} {_ci(o['b_epe'])} px")
    return "\n".join(lines)


_COLOURS_BGR = [(180, 119, 31), (14, 127, 255), (44, 160, 44), (40, 39, 214), (189, 103, 148), (75, 86, 140)]


def _axes(img: np.ndarray, box: tuple[int, int, int, int], y0: float, y1: float, xlabel: str, ylabel: str,
          title: str) -> Callable[[float], int]:
    import cv2

    l, t, r, b = box
    h = img.shape[0]
    font = cv2.FONT_HERSHEY_SIMPLEX
    py = lambda v: int(round(b - (v - y0) / (y1 - y0) * (b - t)))  # noqa: E731
    cv2.rectangle(img, (l, t), (r, b), (0, 0, 0), 1)
    for v in np.linspace(y0, y1, 6):
        cv2.line(img, (l - 5, py(v)), (l, py(v)), (0, 0, 0), 1)
        cv2.line(img, (l + 1, py(v)), (r - 1, py(v)), (230, 230, 230), 1)
        cv2.putText(img, f"{v:.2f}", (8, py(v) + 4), font, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(img, xlabel, (l + 10, h - 12), font, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(img, ylabel, (8, t - 10), font, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(img, title, (l + 80, 22), font, 0.55, (0, 0, 0), 1, cv2.LINE_AA)
    return py


def _legend(img: np.ndarray, names: Sequence[str], right: int, top: int) -> None:
    import cv2

    if not names:
        return
    font = cv2.FONT_HERSHEY_SIMPLEX
    lw = 48 + 8 * max(len(n) for n in names)
    cv2.rectangle(img, (right - lw - 6, top + 4), (right - 4, top + 10 + 18 * len(names)), (255, 255, 255), -1)
    cv2.rectangle(img, (right - lw - 6, top + 4), (right - 4, top + 10 + 18 * len(names)), (160, 160, 160), 1)
    for i, name in enumerate(names):
        c = _COLOURS_BGR[i % len(_COLOURS_BGR)]
        ly, lx = top + 20 + 18 * i, right - lw
        cv2.line(img, (lx, ly - 4), (lx + 25, ly - 4), c, 2)
        cv2.putText(img, name, (lx + 32, ly), font, 0.42, (0, 0, 0), 1, cv2.LINE_AA)


def errorbar_plot_png(path: str | Path, x_labels: Sequence[str], series: dict[str, tuple[Sequence[float], Sequence[float]]],
                      xlabel: str, ylabel: str, title: str, size_wh: tuple[int, int] = (760, 480)) -> Path:
    """Markers with error bars (mean ± half width) at evenly spaced categories ``x_labels``,
    joined by lines; each series slightly offset so that bars do not hide each other. A half
    width of 0 draws no bar. Drawn with OpenCV (no matplotlib)."""
    import cv2

    w, h = size_wh
    img = np.full((h, w, 3), 255, np.uint8)
    l, t, r, b = 70, 40, w - 20, h - 55
    tops = [m + (e if math.isfinite(e) else 0.0) for ms, es in series.values() for m, e in zip(ms, es) if math.isfinite(m)]
    y1 = max(tops) * 1.1 if tops and max(tops) > 0 else 1.0
    py = _axes(img, (l, t, r, b), 0.0, y1, xlabel, ylabel, title)
    n = max(1, len(x_labels))
    step = (r - l) / n
    px = lambda i: l + step * (i + 0.5)  # noqa: E731
    font = cv2.FONT_HERSHEY_SIMPLEX
    for i, lab in enumerate(x_labels):
        cv2.line(img, (int(px(i)), b), (int(px(i)), b + 5), (0, 0, 0), 1)
        cv2.putText(img, lab, (int(px(i)) - 4 * len(lab), b + 20), font, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
    k = len(series)
    for j, (name, (means, halfs)) in enumerate(series.items()):
        c = _COLOURS_BGR[j % len(_COLOURS_BGR)]
        off = (j - (k - 1) / 2) * min(10.0, step / (2 * k))
        pts = [(int(px(i) + off), py(m), m, e) for i, (m, e) in enumerate(zip(means, halfs)) if math.isfinite(m)]
        for p, q in zip(pts[:-1], pts[1:]):
            cv2.line(img, p[:2], q[:2], c, 1 if "SGBM" in name else 2, cv2.LINE_AA)
        for x, y, m, e in pts:
            if e > 0:
                e = e if math.isfinite(e) else y1
                ya, yb = py(max(0.0, m - e)), py(min(y1, m + e))
                cv2.line(img, (x, ya), (x, yb), c, 1, cv2.LINE_AA)
                cv2.line(img, (x - 4, ya), (x + 4, ya), c, 1)
                cv2.line(img, (x - 4, yb), (x + 4, yb), c, 1)
            cv2.circle(img, (x, y), 4, c, -1, cv2.LINE_AA)
    _legend(img, list(series), r, t)
    path = Path(path)
    if not cv2.imwrite(str(path), img):
        raise ConfigError(f"study: cannot write {path}")
    return path


def line_plot_png(path: str | Path, x: Sequence[float], series: dict[str, Sequence[float]], xlabel: str,
                  ylabel: str, title: str, size_wh: tuple[int, int] = (760, 480)) -> Path:
    """Lines over a numeric x (non-finite y values left out), drawn with OpenCV."""
    import cv2

    w, h = size_wh
    img = np.full((h, w, 3), 255, np.uint8)
    l, t, r, b = 70, 40, w - 20, h - 55
    xs = np.asarray(x, dtype=float)
    ys = np.concatenate([np.asarray(v, dtype=float) for v in series.values()]) if series else np.zeros(1)
    ys = ys[np.isfinite(ys)]
    y1 = float(ys.max()) * 1.1 if ys.size and ys.max() > 0 else 1.0
    py = _axes(img, (l, t, r, b), 0.0, y1, xlabel, ylabel, title)
    x0, x1 = float(xs.min()), float(xs.max()) if xs.max() > xs.min() else float(xs.min()) + 1
    px = lambda v: int(round(l + (v - x0) / (x1 - x0) * (r - l)))  # noqa: E731
    font = cv2.FONT_HERSHEY_SIMPLEX
    for v in np.linspace(x0, x1, 6):
        cv2.line(img, (px(v), b), (px(v), b + 5), (0, 0, 0), 1)
        cv2.putText(img, f"{v:g}", (px(v) - 12, b + 20), font, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
    for j, (name, vals) in enumerate(series.items()):
        c = _COLOURS_BGR[j % len(_COLOURS_BGR)]
        pts = [(px(a), py(v)) for a, v in zip(xs, np.asarray(vals, dtype=float)) if np.isfinite(v)]
        for p, q in zip(pts[:-1], pts[1:]):
            cv2.line(img, p, q, c, 1, cv2.LINE_AA)
    _legend(img, list(series), r, t)
    path = Path(path)
    if not cv2.imwrite(str(path), img):
        raise ConfigError(f"study: cannot write {path}")
    return path


def _fmt_s(x: float) -> str:
    return f"{x:g}"


VERDICT_TEXT = {
    "neutralised": "PPN neutralises it: the RGB-trained network's EPE rises (resolved), the PPN-trained network's "
                   "stays within the margin (or falls)",
    "reduced": "PPN reduces it but does not neutralise it: both rise, the PPN-trained network's rise is resolved smaller",
    "not neutralised": "PPN does not neutralise it: both networks' EPE rise (resolved), and the rises are not resolved apart",
    "PPN only": "it hurts the PPN-trained network only (resolved), the RGB-trained one stays within the margin",
    "harmless": "harmless at these strengths: neither network's EPE rises (both within the margin, or falling)",
    "not resolved": "not resolved: at least one network's change has an interval too wide to call (the seeds disagree)",
}


def _verdict_line(a: dict[str, Any]) -> str:
    v = a["verdict"]
    pts = a["points"]
    return (f"{VERDICT_TEXT[v['verdict']]}. At the strongest level ({_fmt_s(pts[-1]['strength'])} {a['unit']}): "
            f"RGB-trained Δ {_ci(v['strongest_delta_rgb'])} px ({v['rgb_effect']}), PPN-trained Δ "
            f"{_ci(v['strongest_delta_ppn'])} px ({v['ppn_effect']}); margin ±{v['margin_px']['RGB-trained']:.2f} / "
            f"±{v['margin_px']['PPN-trained']:.2f} px")


def write_report(result: dict[str, Any], out: Path) -> Path:
    """``study.md`` and its PNG plots, from ``result`` only."""
    cfg = result["config"]
    n_seeds = len(cfg["seeds"])
    nom = result["nominal_camera"]
    L: list[str] = []
    t = result["timings_s"]
    ld = result["load"]
    L += ["# Domain-gap study", "",
          f"Mode settings: {nom['width_px']}x{nom['height_px']} px (fx {nom['fx_px']:.1f} px), "
          f"{cfg['num_source']} source scenes (seed {cfg['source_seed']}), {cfg['num_target']} unseen target scenes "
          f"(seed {cfg['target_seed']}), {n_seeds} training seeds per row {list(cfg['seeds'])}, masks `{cfg['masks']}`, "
          f"render config `{cfg['generate_config']}`{' + ' + ', '.join(cfg['generate_overrides']) if cfg['generate_overrides'] else ''}. "
          f"All network figures are the mean over seeds ± the 95 % Student-t half width "
          f"(t_0.975,{n_seeds - 1} · s/√{n_seeds}); SGBM has no seed and is exact.", "",
          f"Wall time of this invocation {t['total'] / 60:.1f} min on {ld['cores']} cores ({result['device']}; "
          f"{sum(r['rendered_now'] for r in result['renders'])} samples rendered now, stages already complete are "
          f"skipped on a resumed run): "
          + ", ".join(f"{k} {v:.0f} s" for k, v in t.items() if k != "total") + ". "
          f"1-min load average during the run: mean {ld['loadavg_1min_mean']:.2f}, max {ld['loadavg_1min_max']:.2f} "
          f"(start {ld['loadavg_at_start'][0]:.2f}); the study itself used {ld['study_cores_used_mean']:.2f} cores on "
          f"average, so other work added about {ld['other_load_estimate']:.2f}.", "",
          "The intervals cover the training seeds only: every seed is scored on the same scenes, so the "
          "scene sampling is not in them.", ""]

    # ---- training
    L += ["## Training", "",
          f"Plateau rule: validate on the in-domain val split every {cfg['plateau']['val_every_steps']} steps; stop "
          f"when the best EPE of the last {cfg['plateau']['window_evals']} validations improves on the best before them "
          f"by less than {100 * cfg['plateau']['min_rel_improvement']:g} % (after {cfg['plateau']['min_steps']} steps), "
          f"or at the cap of {cfg['plateau']['max_steps']} steps (the one-cycle schedule's length). "
          f"Training: {json.dumps(cfg['train'])}.", "",
          "The model kept is the checkpoint of the best validation EPE (the val split selects it; the test split "
          "and the target score it).", "",
          "| run | seed | stopped at | reason | kept step | best val EPE px | train s |", "|---|---|---|---|---|---|---|"]
    n_plateau = n_runs = 0
    for name, seeds in result["training"].items():
        for seed, r in seeds.items():
            n_runs += 1
            n_plateau += r["plateaued"]
            L.append(f"| {name} | {seed} | {r['stop_step']} | {r['stop_reason']} | {r['selected_step']} | "
                     f"{r['best_val_epe']:.3f} | {r['train_seconds']:.0f} |")
    curve_png = _training_plot(result, out)
    L += ["", f"{n_plateau} of {n_runs} runs met the plateau rule; the others stopped at the step cap. "
          f"![validation curves]({curve_png.name})", ""]
    L += ["In-domain scores (test split of each run's own source domain, its own input) against SGBM on the same images:", "",
          "| run | domain / input | EPE px | D1 % | SGBM EPE px | SGBM D1 % | beats SGBM (CI) |", "|---|---|---|---|---|---|---|"]
    for name, s in result["source"].items():
        L.append(f"| {name} | {s['domain']} / {s['input'].upper()} | {_ci(s['epe'])} | {_ci(s['d1'], 1)} | {s['sgbm_epe']:.2f} | "
                 f"{s['sgbm_d1']:.1f} | {'yes' if s['beats_sgbm'] else 'no'} |")
    L.append("")

    # ---- table 1
    ts = result["target_settings"]
    L += ["## Table 1 on the real-like target", "",
          f"Target: the {result['num_target_samples']} unseen scenes rendered with `{json.dumps(ts['render'])}` and "
          f"developed with `{json.dumps(ts['sweep'])}`"
          + (" (measured: " + ", ".join(f"{k} {v:.2f}" for k, v in result.get("target_measured", {}).items()) + ")"
             if result.get("target_measured") else "") + ".", "",
          "| method | trained on | validated on | EPE px | D1 % |", "|---|---|---|---|---|"]
    for r in result["rows"]:
        L.append(f"| {r['method']} | {r['train_label']} | target {r['eval_input'].upper()} | {_ci(r['epe'])} | {_ci(r['d1'], 1)} |")
    table_png = _table_plot(result, out)
    L += ["", f"![Table 1]({table_png.name})", "", "Cross-domain degradation (target EPE / in-domain EPE, own input, per seed):", ""]
    for k, v in result["degradation"].items():
        L.append(f"- {k}: {_ci(v['ratio'])}x")
    L += ["", "### The paper's orderings", "",
          "An ordering holds or fails only when the 95 % intervals separate; otherwise it is not resolved.", "",
          "| claim | status | A | EPE A | B | EPE B |", "|---|---|---|---|---|---|"]
    for o in result["orderings"]:
        L.append(f"| {o['claim']} | **{o['status']}** | {o['a']} | {_ci(o['a_epe'])} | {o['b']} | {_ci(o['b_epe'])} |")
    L.append("")

    # ---- ablation
    L += ["## Factor ablation", "",
          "Each factor alone on the unseen scenes, the rest of the camera and projector nominal. Networks: "
          + ", ".join(f"{lab} = {run} scored on {ti.upper()}" for lab, (run, ti) in ABLATION_NETS.items())
          + f". Δ = EPE at the strength − EPE at zero, per seed (paired), mean ± CI. "
          "Everything except the projector gamma is a sweep of the same render; the gamma needs re-renders. "
          f"A change counts as none when its interval lies within ±{100 * NO_EFFECT_MARGIN:g} % of the network's EPE "
          "at zero strength.", "",
          "| factor | strongest | RGB-trained Δ px | PPN-trained Δ px | SGBM RGB Δ | SGBM PPN Δ | verdict |",
          "|---|---|---|---|---|---|---|"]
    for name, a in result["ablation"].items():
        v, p0, p1 = a["verdict"], a["points"][0], a["points"][-1]
        L.append(f"| {a['label']} | {_fmt_s(p1['strength'])} {a['unit']} | {_ci(v['strongest_delta_rgb'])} | "
                 f"{_ci(v['strongest_delta_ppn'])} | {p1['SGBM RGB'] - p0['SGBM RGB']:+.2f} | "
                 f"{p1['SGBM PPN'] - p0['SGBM PPN']:+.2f} | {v['verdict']} |")
    L.append("")
    for name, a in result["ablation"].items():
        pts = a["points"]
        L += [f"### {a['label']} (`{name}`)", "", a["doc"] + ".", ""]
        meas = any("measured" in p for p in pts)
        head = f"| strength ({a['unit']}) |" + (f" {a['measure_unit']} |" if meas else "") + " how |"
        head += "".join(f" {lab} EPE | {lab} Δ |" for lab in ABLATION_NETS) + " SGBM RGB | SGBM PPN |"
        L += [head, "|" + "---|" * (head.count("|") - 1)]
        for p in pts:
            row = f"| {_fmt_s(p['strength'])} |" + (f" {p.get('measured', float('nan')):.2f} |" if meas else "") + f" {p['how']} |"
            row += "".join(f" {_ci(p[lab]['epe'])} | {_ci(p[lab]['delta'])} |" for lab in ABLATION_NETS)
            row += f" {p['SGBM RGB']:.2f} | {p['SGBM PPN']:.2f} |"
            L.append(row)
        png = _ablation_plot(name, a, out)
        L += ["", f"Verdict: {_verdict_line(a)}.", "", f"![{name}]({png.name})", ""]

    # ---- conclusions
    L += ["## Conclusions", ""] + [f"- {c}" for c in conclusions(result)] + [""]

    # ---- full mode
    fm = result["full_mode_estimate"]
    ch = fm["cpu_hours"]
    L += ["## Full mode", "", f"Command: `{fm['command']}` (the `full` preset: render config "
          f"`{STUDY_MODES['full'].generate_config}`, {STUDY_MODES['full'].num_source} source / "
          f"{STUDY_MODES['full'].num_target} target scenes, {len(STUDY_MODES['full'].seeds)} seeds, the built-in model "
          f"at {json.dumps(asdict(STUDY_MODES['full'])['train'])}, cap {STUDY_MODES['full'].plateau.max_steps} steps). "
          f"Units: {json.dumps(fm['units'])}.", "",
          f"Estimated CPU hours on this machine (from this run's measured per-unit costs, ratios {json.dumps({k: round(v, 2) for k, v in fm['ratios'].items()})}): "
          + ", ".join(f"{k} {v:.1f}" for k, v in ch.items()) + f". Note: {fm['note']}.", "",
          "For IGEV / RAFT-Stereo-scale training, export the study's domains (`synth export DIR/renders/source "
          "--layout sceneflow --image ppn`, and the sweeps under `DIR/domains/`) and train with their code as in the "
          "README; score their predictions with `synth eval --pred`.", ""]
    path = out / "study.md"
    path.write_text("\n".join(L), encoding="utf-8")
    return path


def conclusions(result: dict[str, Any]) -> list[str]:
    """Plain-word conclusions, each computed from ``result``."""
    out = []
    src = result["source"]
    beat = [n for n, s in src.items() if s["beats_sgbm"]]
    miss = [n for n, s in src.items() if not s["beats_sgbm"]]
    out.append(f"In-domain, {len(beat)} of {len(src)} networks beat SGBM with separated intervals"
               + (f"; not: {', '.join(miss)}." if miss else "."))
    n_pl = sum(r["plateaued"] for run in result["training"].values() for r in run.values())
    n_all = sum(len(run) for run in result["training"].values())
    out.append(f"{n_pl} of {n_all} training runs reached the plateau rule before the step cap.")
    by = {s: [o["claim"] for o in result["orderings"] if o["status"] == s] for s in ("holds", "fails", "not resolved")}
    if by["holds"]:
        out.append("Agrees with the paper: " + "; ".join(by["holds"]) + ".")
    if by["fails"]:
        out.append("Against the paper (the intervals separate the other way): " + "; ".join(by["fails"]) + ".")
    if by["not resolved"]:
        out.append(f"Not resolved with {len(result['config']['seeds'])} seeds (intervals overlap): "
                   + "; ".join(by["not resolved"]) + ".")
    best = min((r for r in result["rows"]), key=lambda r: r["epe"]["mean"])
    net = min((r for r in result["rows"] if r["method"] != "sgbm"), key=lambda r: r["epe"]["mean"])
    sgbm = min((r for r in result["rows"] if r["method"] == "sgbm"), key=lambda r: r["epe"]["mean"])
    out.append(f"Lowest mean target EPE: {best['method']} {best['train_label']} on target {best['eval_input'].upper()} "
               f"({_ci(best['epe'])} px); best network row {net['train_label']} on target {net['eval_input'].upper()} "
               f"{_ci(net['epe'])} px against SGBM's best {_ci(sgbm['epe'])} px ({sgbm['eval_input'].upper()}): the network "
               + {"lower": "is resolved better", "higher": "is resolved worse", "overlap": "is not resolved apart"}[
                   compare(MeanCI.from_dict(net["epe"]), MeanCI.from_dict(sgbm["epe"]))] + ".")
    deg = {k: MeanCI.from_dict(v["ratio"]) for k, v in result["degradation"].items() if not k.startswith("sgbm")}
    out.append("Degradation target / in-domain EPE: " + ", ".join(f"{k} {v.text()}x" for k, v in deg.items()) + ".")
    groups: dict[str, list[str]] = {}
    for name, a in result["ablation"].items():
        groups.setdefault(a["verdict"]["verdict"], []).append(a["label"])
    for v in ("neutralised", "reduced", "not neutralised", "PPN only", "harmless", "not resolved"):
        if v in groups:
            out.append(f"{VERDICT_TEXT[v][0].upper() + VERDICT_TEXT[v][1:]}: {', '.join(groups[v])}.")
    return out


def _training_plot(result: dict[str, Any], out: Path) -> Path:
    steps = sorted({s for run in result["training"].values() for r in run.values() for s in r["val_steps"]})
    series = {}
    for name, seeds in result["training"].items():
        for seed, r in seeds.items():
            m = dict(zip(r["val_steps"], r["val_epe"]))
            series[f"{name} s{seed}"] = [m.get(s, float("nan")) for s in steps]
    return line_plot_png(out / "training_val_epe.png", steps, series, "step", "val EPE (px)",
                         "in-domain validation EPE per run and seed")


def _table_plot(result: dict[str, Any], out: Path) -> Path:
    rows = result["rows"]
    labels = [f"{r['run'].replace('textured', 'tex').replace('speckle', 'spk')}>{r['eval_input']}" for r in rows]
    series = {"target EPE": ([r["epe"]["mean"] for r in rows], [r["epe"]["half_width"] for r in rows])}
    return errorbar_plot_png(out / "table1_epe.png", labels, series, "trained on > target input", "EPE (px)",
                             "Table 1 on the real-like target (95 % CI over seeds)", size_wh=(900, 480))


def _ablation_plot(name: str, a: dict[str, Any], out: Path) -> Path:
    pts = a["points"]
    labels = [_fmt_s(p["strength"]) for p in pts]
    series: dict[str, tuple[list[float], list[float]]] = {}
    for lab in ABLATION_NETS:
        series[lab] = ([p[lab]["epe"]["mean"] for p in pts], [p[lab]["epe"]["half_width"] for p in pts])
    for ti in INPUTS:
        series[f"SGBM {ti.upper()}"] = ([p[f"SGBM {ti.upper()}"] for p in pts], [0.0] * len(pts))
    return errorbar_plot_png(out / f"ablation_{name}.png", labels, series, f"{a['label']} ({a['unit']})", "EPE (px)",
                             f"EPE vs {a['label']} (95 % CI over seeds)")
