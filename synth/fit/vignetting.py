"""The vignetting block: the lens's mechanical vignetting from frames of a uniform light source
filling the view.

The camera stage's relative illumination (:func:`synth.camera.optics.relative_illumination`) is
``cos⁴θ`` (``natural_vignetting``, from the intrinsics: not fitted) times the two-circle
mechanical term (:func:`synth.camera.optics.mechanical_vignetting`) of ``vignetting`` (the light
lost at the corner) and ``vignetting_onset``, at the ideal ray each raw pixel sees (through the
config's distortion). The dark-subtracted flat field of each Bayer plane, divided by the cos⁴
term, is averaged in rings of the relative radius and fitted by ``s_p · mechanical(r)`` with a
scale per plane. Raw pixels whose ray leaves the rendered field (barrel distortion at the
corners) or lies within a few pixels of it are left out; the corner value is the model's.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from scipy import optimize

from synth.camera.optics import mechanical_vignetting, raw_to_ideal_maps
from synth.errors import ConfigError
from synth.fit.blocks import FIT_BLOCKS, BlockResult, Estimate, FitBlock, FitContext, dark_offset, planes_of
from synth.fit.captures import CaptureSet

RINGS = 160
EDGE_MARGIN_PX = 4.0


def _geometry(ctx: FitContext) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(cos⁴ term or ones, relative radius, valid) per raw pixel [H, W], as the camera stage computes them."""
    cam = ctx.camera
    optics = ctx.cfg.camera.optics
    maps = raw_to_ideal_maps(cam, tuple(float(x) for x in optics.distortion), 0.0)
    if maps is None:
        v, u = np.mgrid[0:cam.height_px, 0:cam.width_px].astype(np.float64)
    else:
        u, v = maps[0].astype(np.float64), maps[1].astype(np.float64)
    x = (u - cam.cx_px) / cam.fx_px
    y = (v - cam.cy_px) / cam.fy_px
    r2 = x * x + y * y
    nat = 1.0 / (1.0 + r2) ** 2 if optics.natural_vignetting else np.ones_like(r2)
    corner = math.hypot(0.5 * (cam.width_px - 1) / cam.fx_px, 0.5 * (cam.height_px - 1) / cam.fy_px)
    m = EDGE_MARGIN_PX
    valid = (u >= m) & (u <= cam.width_px - 1 - m) & (v >= m) & (v <= cam.height_px - 1 - m)
    return nat, np.sqrt(r2) / corner, valid


def vignetting_statistics(cs: CaptureSet, ctx: FitContext, results) -> dict[str, Any]:
    caps = cs.of_kind("flat")
    spec = cs.spec
    if (spec.height_px, spec.width_px) != (ctx.camera.height_px, ctx.camera.width_px):
        raise ConfigError(f"vignetting: the captures are {spec.width_px}x{spec.height_px} px, the config's camera "
                          f"{ctx.camera.width_px}x{ctx.camera.height_px}")
    t = cs.exposure(caps[0])
    img = np.mean([cs.frame(c) for c in caps], axis=0) - dark_offset(results, t)
    clip = results["sensor"].statistics.get("saturation")
    top = (clip["plateau_dn"] if clip else spec.full_scale_dn) - 0.5
    if float(np.max(np.mean([cs.frame(c) for c in caps[:1]], axis=0))) >= top:
        raise ConfigError(f"capture {caps[0].name}: the flat field is saturated; lower its exposure")
    nat, rr, valid = _geometry(ctx)
    rings: dict[str, Any] = {}
    edges = np.linspace(0.0, 1.0, RINGS + 1)
    for p, a in planes_of(img, spec.bayer_pattern).items():
        n_p, r_p, ok_p = (planes_of(x, spec.bayer_pattern)[p] for x in (nat, rr, valid.astype(np.float64)))
        ok = (ok_p > 0.5) & (a > 0.02 * np.percentile(a, 99))
        q = (a / n_p)[ok]
        r = r_p[ok]
        idx = np.clip(np.digitize(r, edges) - 1, 0, RINGS - 1)
        cnt = np.bincount(idx, minlength=RINGS)
        s = np.bincount(idx, weights=q, minlength=RINGS)
        ss = np.bincount(idx, weights=q * q, minlength=RINGS)
        rsum = np.bincount(idx, weights=r, minlength=RINGS)
        keep = cnt >= 8
        mean = s[keep] / cnt[keep]
        rings[p] = {"r": (rsum[keep] / cnt[keep]).tolist(), "mean": mean.tolist(),
                    "sem": (np.sqrt(np.maximum(ss[keep] / cnt[keep] - mean**2, 0.0) / cnt[keep])).tolist()}
    return {"rings": rings, "exposure_s": t, "max_radius": float(max(max(v["r"]) for v in rings.values()))}


def _model(params: np.ndarray, rs: list[np.ndarray]) -> list[np.ndarray]:
    loss, onset = params[0], params[1]
    return [params[2 + i] * mechanical_vignetting(r, float(loss), float(onset)) for i, r in enumerate(rs)]


def vignetting_fit(st: dict[str, Any], ctx: FitContext, results) -> BlockResult:
    planes = list(st["rings"])
    rs = [np.asarray(st["rings"][p]["r"]) for p in planes]
    ys = [np.asarray(st["rings"][p]["mean"]) for p in planes]
    es = [np.maximum(np.asarray(st["rings"][p]["sem"]), 1e-9 * max(1.0, float(np.max(y)))) for p, y in zip(planes, ys)]
    if st["max_radius"] < 0.8:
        raise ConfigError(f"vignetting: the flat field reaches only {st['max_radius']:.2f} of the corner radius; it "
                          f"must fill the view")

    def resid(x: np.ndarray) -> np.ndarray:
        return np.concatenate([(m - y) / e for m, y, e in zip(_model(x, rs), ys, es)])

    x0 = np.array([0.05, 0.5] + [float(np.max(y)) for y in ys])
    lo = np.array([0.0, 0.0] + [0.0] * len(ys))
    hi = np.array([0.95, 0.98] + [np.inf] * len(ys))
    best = None
    for onset0 in (0.3, 0.5, 0.7):
        x0[1] = onset0
        r = optimize.least_squares(resid, x0, bounds=(lo, hi), x_scale="jac", diff_step=1e-4)
        if best is None or r.cost < best.cost:
            best = r
    x = best.x
    dof = max(1, best.fun.size - x.size)
    chi2 = float(2 * best.cost / dof)
    try:
        cov = np.linalg.inv(best.jac.T @ best.jac) * max(chi2, 1.0)
        sig = np.sqrt(np.maximum(np.diag(cov), 0.0))
    except np.linalg.LinAlgError:
        sig = np.full(x.size, np.nan)
    rel = np.concatenate([(m - y) / y for m, y in zip(_model(x, rs), ys)])
    resid_rms = float(np.sqrt(np.mean(rel**2)))
    loss, onset = float(x[0]), float(x[1])
    est = [Estimate("camera.optics.vignetting", loss, float(sig[0]), resid_rms, "",
                    overlay={"camera.optics.vignetting": round(loss, 6)},
                    note="light lost at the corner by mechanical vignetting (the cos⁴ of the intrinsics on top); "
                         "residual: RMS relative over the rings"),
           Estimate("camera.optics.vignetting_onset", onset, float(sig[1]), resid_rms, "",
                    overlay={"camera.optics.vignetting_onset": round(onset, 6)})]
    if loss < 1e-3:
        est[1] = Estimate("camera.optics.vignetting_onset", onset, None, resid_rms, "", fitted=False,
                          reason="no mechanical vignetting measured: the onset has no effect")
    model = {"loss": loss, "onset": onset, "scales": x[2:].tolist(), "chi2_per_dof": chi2}
    return BlockResult("vignetting", est, st, model)


def vignetting_compare(a: dict[str, Any], b: dict[str, Any]) -> dict[str, Any]:
    out = []
    for p in a["rings"]:
        ra, ya = np.asarray(a["rings"][p]["r"]), np.asarray(a["rings"][p]["mean"])
        rb, yb = np.asarray(b["rings"][p]["r"]), np.asarray(b["rings"][p]["mean"])
        ya, yb = ya / ya[:5].mean(), yb / yb[:5].mean()
        out.append(np.interp(ra, rb, yb) - ya)
    d = np.concatenate(out)
    return {"profile_rms": float(np.sqrt(np.mean(d**2))), "profile_max_abs": float(np.max(np.abs(d)))}


FIT_BLOCKS.add("vignetting", FitBlock(
    "vignetting", ("flat",), ("sensor",), vignetting_statistics, vignetting_fit, vignetting_compare,
    keys=("camera.optics.vignetting", "camera.optics.vignetting_onset"),
    doc="mechanical vignetting (on top of cos⁴) from a uniform flat field"))
