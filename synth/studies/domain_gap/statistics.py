"""Statistics of the domain-gap study: means with Student-t intervals over seeds, the paper's
orderings (holds / fails / not resolved), the plateau rule, the ablation verdicts."""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from synth.errors import ConfigError
from synth.studies.domain_gap.plan import ABLATION_NETS

Status = Literal["holds", "fails", "not resolved"]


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
