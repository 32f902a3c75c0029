"""Statistics of the domain-gap study, on per-image scores of replicated networks.

A network arm is trained ``R`` times (replicates: each its own seed *and* its own random subset of
the training split) and every replicate is scored on the same ``J`` evaluation images, so an
arm's scores form an ``R x J`` matrix ``E[r, j]`` (EPE, D1, bad-2, ... of replicate r on image j).
Two sources of randomness enter every figure: the training (replicates) and the scenes (images).

Crossed bootstrap
    :func:`crossed_bootstrap` resamples the replicates of each arm (independently: arms are
    trained independently) and the images (jointly: every arm is scored on the same scenes), with
    replacement, and recomputes the grand-mean difference of two arms: the "pigeonhole"
    bootstrap of a crossed design (Owen 2007), which carries both sources of variance (it is
    slightly conservative: the residual term enters twice). A paired comparison of one arm with
    itself under a factor (the ablation) resamples the replicates and images of the *difference*
    matrix ``E_s - E_0``.
One-sided tests
    Each of the paper's orderings is a directional claim (A better than B), tested one-sided in
    the paper's direction: ``p = (1 + #{Δ* >= 0}) / (B + 1)`` for ``H1: Δ = mean(A) - mean(B) < 0``
    (the percentile-bootstrap test), and the reverse one-sided test for "the other way". A "best"
    claim (A beats every other row) is an intersection-union test: its p-value is the largest of
    A's one-sided p-values against each rival (Berger 1982). The five orderings form one family,
    corrected by :func:`holm` (Holm 1979); an ordering *holds* when its Holm-adjusted p is below
    α, *fails* when the reverse test's is, and is *not resolved* otherwise.
Variance components
    :func:`variance_components`: the two-way random-effects ANOVA (method of moments) of an
    arm's matrix, ``E = μ + a_r + b_j + e_rj``: σ²_seed (between replicates), σ²_scene (between
    images) and the residual; :func:`interaction_variance`: σ² of the scene x arm interaction of
    two arms (how differently the two arms rank the same scenes), the term that does not cancel
    in a paired-by-scene comparison.
Minimum detectable effect
    ``MDE = (z_{1-α'} + z_{power}) · SE`` (one-sided, α' = α / m, the first and strictest Holm
    step of a family of m), with SE the bootstrap standard error of Δ; :func:`design_size` gives
    the replicates (at the images used) or images (at the replicates used) at which the observed
    effect would be resolved with that power, from the variance components.

References
----------
Owen, A. B. (2007). The pigeonhole bootstrap. The Annals of Applied Statistics 1(2), 386-411.
Holm, S. (1979). A simple sequentially rejective multiple test procedure. Scandinavian Journal of
Statistics 6(2), 65-70.
Berger, R. L. (1982). Multiparameter hypothesis testing and acceptance sampling. Technometrics
24(4), 295-300.
Searle, S. R., Casella, G., McCulloch, C. E. (1992). Variance Components, ch. 4 (ANOVA estimators).
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from synth.errors import ConfigError

Status = Literal["holds", "fails", "not resolved"]


@dataclass(frozen=True)
class StatsSettings:
    """``alpha``: family-wise level of the orderings' tests (and 1 - the confidence of intervals);
    ``power``: the power at which the MDE is quoted; ``draws``: bootstrap draws; ``seed``: base
    seed of the bootstrap streams (each comparison draws from its own stream, named by it)."""

    alpha: float = 0.05
    power: float = 0.8
    draws: int = 4000
    seed: int = 0

    def __post_init__(self) -> None:
        if not 0.0 < self.alpha < 0.5 or not 0.5 <= self.power < 1.0 or self.draws < 100:
            raise ConfigError(f"study.tests: need 0 < alpha < 0.5, 0.5 <= power < 1, draws >= 100; got {self}")

    def rng(self, name: str) -> np.random.Generator:
        """The bootstrap stream of the comparison ``name``: the same draws whatever else was computed."""
        return np.random.default_rng(np.random.SeedSequence([int(self.seed), zlib.crc32(name.encode("utf-8"))]))


def as_matrix(values: Any, what: str = "scores") -> np.ndarray:
    """float64 [R, J] from nested sequences; every entry finite, at least one row and column."""
    e = np.asarray(values, dtype=np.float64)
    if e.ndim != 2 or e.shape[0] < 1 or e.shape[1] < 1:
        raise ConfigError(f"study: {what}: expected a replicates x images matrix, got shape {e.shape}")
    if not np.all(np.isfinite(e)):
        raise ConfigError(f"study: {what}: non-finite per-image scores")
    return e


def _weights(rng: np.random.Generator, n: int, draws: int) -> np.ndarray:
    """Multinomial resampling counts, [draws, n] (each row: how often each unit is drawn)."""
    return rng.multinomial(n, np.full(n, 1.0 / n), size=draws).astype(np.float64)


def _resampled_means(e: np.ndarray, wr: np.ndarray, wj: np.ndarray) -> np.ndarray:
    """Grand means of ``e`` [R, J] under row weights [B, R] and column weights [B, J]."""
    return np.einsum("br,rj,bj->b", wr, e, wj) / (e.shape[0] * e.shape[1])


def crossed_bootstrap(a: Any, b: Any | None, rng: np.random.Generator, draws: int) -> np.ndarray:
    """Bootstrap draws of ``mean(A) - mean(B)`` (or of ``mean(A)`` when ``b`` is None): A's and
    B's replicates resampled independently, the images jointly (both matrices' columns are the
    same images, in the same order). [draws] float64."""
    ea = as_matrix(a)
    wj = _weights(rng, ea.shape[1], draws)
    out = _resampled_means(ea, _weights(rng, ea.shape[0], draws), wj)
    if b is not None:
        eb = as_matrix(b)
        if eb.shape[1] != ea.shape[1]:
            raise ConfigError(f"study: compared arms were scored on different images ({ea.shape[1]} vs {eb.shape[1]})")
        out = out - _resampled_means(eb, _weights(rng, eb.shape[0], draws), wj)
    return out


def p_less(draws: np.ndarray) -> float:
    """One-sided bootstrap p-value of ``H1: Δ < 0`` from draws of Δ.

    >>> p_less(np.array([-3.0, -2.0, -1.0, 0.5]))   # (1 + 1) / (4 + 1)
    0.4
    """
    return float((1 + np.count_nonzero(draws >= 0.0)) / (draws.size + 1))


def holm(pvalues: Sequence[float]) -> list[float]:
    """Holm's step-down adjusted p-values (family-wise error control at any α).

    >>> holm([0.01, 0.04, 0.03])   # sorted 0.01 x3, 0.03 x2, 0.04 x1, made monotone
    [0.03, 0.06, 0.06]
    """
    p = np.asarray(pvalues, dtype=np.float64)
    m = p.size
    order = np.argsort(p, kind="stable")
    adj = np.empty(m)
    running = 0.0
    for k, i in enumerate(order):
        running = max(running, min(1.0, (m - k) * p[i]))
        adj[i] = running
    return [round(float(x), 12) for x in adj]


def variance_components(values: Any) -> dict[str, float]:
    """Two-way random-effects ANOVA estimators (no replication within a cell) of ``E[r, j]``:
    ``seed`` = (MS_rep - MS_res) / J, ``scene`` = (MS_scene - MS_res) / R, ``residual`` = MS_res
    (negative estimates clipped to 0), in the scores' units squared.

    >>> e = [[1.0, 2.0, 3.0], [2.0, 3.0, 4.0]]   # additive: rows differ by 1, no residual
    >>> vc = variance_components(e)
    >>> vc["seed"], vc["scene"], vc["residual"]
    (0.5, 1.0, 0.0)
    """
    e = as_matrix(values)
    r, j = e.shape
    grand = e.mean()
    rows, cols = e.mean(1), e.mean(0)
    ms_rep = j * float(np.sum((rows - grand) ** 2)) / (r - 1) if r > 1 else 0.0
    ms_scene = r * float(np.sum((cols - grand) ** 2)) / (j - 1) if j > 1 else 0.0
    resid = e - rows[:, None] - cols[None, :] + grand
    dof = (r - 1) * (j - 1)
    ms_res = float(np.sum(resid ** 2)) / dof if dof > 0 else 0.0
    return {"seed": max(0.0, (ms_rep - ms_res) / j), "scene": max(0.0, (ms_scene - ms_res) / r),
            "residual": ms_res, "replicates": r, "images": j}


def interaction_variance(a: Any, b: Any) -> float:
    """σ² of the scene x arm interaction of two arms: the variance over images of the difference
    of their per-image means, less what the residual noise of each contributes (σ²_res / R)."""
    ea, eb = as_matrix(a), as_matrix(b)
    if ea.shape[1] < 2:
        return 0.0
    d = ea.mean(0) - eb.mean(0)
    noise = variance_components(ea)["residual"] / ea.shape[0] + variance_components(eb)["residual"] / eb.shape[0]
    return max(0.0, float(np.var(d, ddof=1)) - noise)


def z_quantile(q: float) -> float:
    from scipy import stats

    return float(stats.norm.ppf(q))


def mde(se: float, alpha: float, power: float) -> float:
    """Minimum detectable effect of a one-sided level-``alpha`` test with ``power``:
    ``(z_{1-alpha} + z_{power}) · se``.

    >>> round(mde(1.0, 0.05, 0.8), 4)   # 1.6449 + 0.8416
    2.4865
    """
    return (z_quantile(1.0 - alpha) + z_quantile(power)) * se


def comparison_variance(vc_a: dict[str, float], vc_b: dict[str, float] | None, sxa: float, reps: float, images: float) -> float:
    """Variance of the difference of two arms' grand means at ``reps`` replicates each and
    ``images`` shared images (the scene main effect cancels, the interaction does not); with
    ``vc_b`` None, of one paired difference matrix whose components are ``vc_a``."""
    if vc_b is None:
        return vc_a["seed"] / reps + vc_a["scene"] / images + vc_a["residual"] / (reps * images)
    return ((vc_a["seed"] + vc_b["seed"]) / reps + sxa / images
            + (vc_a["residual"] + vc_b["residual"]) / (reps * images))


def design_size(effect: float, vc_a: dict[str, float], vc_b: dict[str, float] | None, sxa: float, reps: int,
                images: int, alpha: float, power: float, cap: int = 100000) -> dict[str, int | None]:
    """Replicates (at ``images``) and images (at ``reps``) at which ``|effect|`` reaches the MDE
    (:func:`comparison_variance`); None where no number up to ``cap`` does (the other source of
    variance alone is too large)."""
    need = (abs(effect) / (z_quantile(1.0 - alpha) + z_quantile(power))) ** 2
    out: dict[str, int | None] = {}
    for key, vary in (("replicates", "reps"), ("images", "images")):
        n_ok = None
        lo = 2
        if comparison_variance(vc_a, vc_b, sxa, cap if vary == "reps" else reps, cap if vary == "images" else images) <= need:
            hi = cap
            while lo < hi:  # the variance falls monotonically in n: bisect
                mid = (lo + hi) // 2
                v = comparison_variance(vc_a, vc_b, sxa, mid if vary == "reps" else reps, mid if vary == "images" else images)
                lo, hi = (lo, mid) if v <= need else (mid + 1, hi)
            n_ok = lo
        out[key] = n_ok
    return out


def summarise(draws: np.ndarray, estimate: float, alpha: float) -> dict[str, float]:
    """Point estimate, bootstrap SE and the two-sided ``1 - alpha`` percentile interval."""
    lo, hi = np.percentile(draws, [100 * alpha / 2, 100 * (1 - alpha / 2)])
    return {"estimate": float(estimate), "se": float(np.std(draws, ddof=1)), "lo": float(lo), "hi": float(hi)}


def compare_arms(a: Any, b: Any, name: str, t: StatsSettings, family: int = 1, paired: bool = False) -> dict[str, Any]:
    """A vs B on the same images: Δ = mean(A) - mean(B) with its crossed-bootstrap interval and
    SE, one-sided p-values both ways, the variance components, the MDE at α / ``family`` and the
    design size that would resolve the observed Δ. ``paired``: A's and B's replicates are the
    same networks (one run scored on two inputs), so the difference matrix is resampled."""
    ea, eb = as_matrix(a, name), as_matrix(b, name)
    level = t.alpha / family
    if paired:
        if ea.shape != eb.shape:
            raise ConfigError(f"study: {name}: paired scores of different shapes {ea.shape}, {eb.shape}")
        d = ea - eb
        draws = crossed_bootstrap(d, None, t.rng(name), t.draws)
        vcd = variance_components(d)
        comps: dict[str, Any] = {"difference": vcd}
        design = design_size(float(d.mean()), vcd, None, 0.0, d.shape[0], d.shape[1], level, t.power)
    else:
        draws = crossed_bootstrap(ea, eb, t.rng(name), t.draws)
        vca, vcb = variance_components(ea), variance_components(eb)
        sxa = interaction_variance(ea, eb)
        comps = {"a": vca, "b": vcb, "scene_x_arm": sxa}
        design = design_size(float(ea.mean() - eb.mean()), vca, vcb, sxa, ea.shape[0], ea.shape[1], level, t.power)
    s = summarise(draws, float(ea.mean() - eb.mean()), t.alpha)
    return {**s, "paired": paired, "p_less": p_less(draws), "p_greater": p_less(-draws),
            "mde": mde(s["se"], level, t.power), "components": comps, "design": design}


def paired_effect(base: Any, changed: Any, name: str, t: StatsSettings) -> dict[str, Any]:
    """The same networks on the same images without and with a factor: Δ = mean(changed - base)
    with the crossed bootstrap of the difference matrix, ``p_harm`` (one-sided, H1: Δ > 0),
    ``p_help`` and the MDE at α."""
    d = as_matrix(changed, name) - as_matrix(base, name)
    draws = crossed_bootstrap(d, None, t.rng(name), t.draws)
    s = summarise(draws, float(d.mean()), t.alpha)
    return {**s, "p_harm": p_less(-draws), "p_help": p_less(draws), "mde": mde(s["se"], t.alpha, t.power),
            "components": variance_components(d)}


def grand_mean_ci(values: Any, name: str, t: StatsSettings) -> dict[str, float]:
    """The grand mean of one arm with its crossed-bootstrap interval (replicates and images)."""
    e = as_matrix(values, name)
    return summarise(crossed_bootstrap(e, None, t.rng(name), t.draws), float(e.mean()), t.alpha)


def ci_text(d: dict[str, float], digits: int = 2) -> str:
    """``estimate [lo, hi]``, or the bare estimate for an exact figure (lo == hi)."""
    if d["lo"] == d["hi"]:
        return f"{d['estimate']:.{digits}f}"
    return f"{d['estimate']:.{digits}f} [{d['lo']:.{digits}f}, {d['hi']:.{digits}f}]"


def fmt_p(p: float) -> str:
    return f"{p:.4f}" if p >= 1e-4 else f"{p:.1e}"


def finite(x: float) -> bool:
    return isinstance(x, (int, float)) and math.isfinite(x)
