"""The projector response block: each primary's curve (gamma and LUT) and the black level
(contrast ratio), from the plane under each primary alone at many drive levels, full white and full
black, all at one exposure.

In the model of :mod:`synth.rig.projector` primary k at drive p emits ``b + (1 - b) f_k(p)`` of its
full white (``b = 1 / contrast_ratio``, the same for every primary), and the other primaries at
drive 0 emit ``b``. The camera sees a primary through a fixed direction of its channels, so with
``Y`` the channel means (R, G, B) of a frame's central region:

* ``Y_k(p) - Y_black = g_k (1 - b) f_k(p) v_k``: the curve is the projection of the
  black-subtracted frame on the full-drive one, ``f_k(p) = <Y_k(p) - Y_K, u_k> / <Y_k(1) - Y_K, u_k>``
  with ``u_k`` the unit direction of ``Y_k(1) - Y_K`` (exact at 0 and 1);
* ``Y_black - Y_0 = b (Y_white - Y_0)`` with ``Y_0`` the frame of no projector light (a
  projector-off frame when given, else the sensor's dark level): ``contrast_ratio = 1 / b``.

``f_k`` is fitted by a power law ``p^γ_k`` (least squares on the levels strictly between 0 and 1)
and tabulated as a LUT (a monotone cubic through the levels, :class:`scipy.interpolate.
PchipInterpolator`, at 256 drive levels); ``fitted.yaml`` takes the gamma model when its residual
is within the noise of the levels, else the LUT.

References
----------
S. Zhang, "Comparative study on passive and active projector nonlinear gamma calibration",
Applied Optics 54(13), 2015 (grey-level sweeps of the projector response).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy import interpolate, optimize

from synth.errors import ConfigError
from synth.fit.blocks import (FIT_BLOCKS, BlockResult, Estimate, FitBlock, FitContext, channel_means, dark_offset,
                              not_fitted, plane_roi)
from synth.fit.captures import CaptureSet

MIN_LEVELS = 16
LUT_ROWS = 256


def _mean_frames(cs: CaptureSet, caps, roi) -> tuple[np.ndarray, np.ndarray]:
    """(R, G, B) means over the frames and their standard errors."""
    vals = np.array([channel_means(cs.frame(c), cs.spec.bayer_pattern, roi) for c in caps])
    pix = roi[0].stop - roi[0].start, roi[1].stop - roi[1].start
    n = pix[0] * pix[1] / 4.0  # sites of one colour (G: twice, which only helps)
    sd = np.array([np.std(cs.frame(c)[roi]) for c in caps]).mean()
    return vals.mean(axis=0), np.full(3, sd / np.sqrt(n * len(caps)))


def response_statistics(cs: CaptureSet, ctx: FitContext, results) -> dict[str, Any]:
    spec = cs.spec
    roi = plane_roi((spec.height_px, spec.width_px), 0.5, 0.5)
    caps = cs.of_kind("response")
    top = results["sensor"].statistics.get("saturation") if "sensor" in results else None
    clip = (top["plateau_dn"] - 0.5) if top else spec.full_scale_dn - 0.5
    t0 = cs.exposure(caps[0])
    for c in caps:
        if abs(cs.exposure(c) - t0) > 1e-9 * t0:
            raise ConfigError(f"capture {c.name}: the response frames must share one exposure ({t0} s), got "
                              f"{cs.exposure(c)} s")
        f = cs.frame(c)[roi]
        sat = float(np.mean(f >= clip))
        if sat > 0:
            raise ConfigError(f"capture {c.name}: saturated ({100 * sat:.2f} % of the central region at the "
                              f"plateau): lower the reference exposure or move the plane back")
    black = [c for c in caps if c.primary == "K"]
    white = [c for c in caps if c.primary == "W"]
    off = [c for c in caps if c.primary == "O"]
    if not black:
        raise ConfigError("response: needs the full-black frames (primary K, display black.png): none given")
    y_k, s_k = _mean_frames(cs, black, roi)
    curves: dict[str, Any] = {}
    for p in "RGB":
        mine = [c for c in caps if c.primary == p]
        by_level: dict[int, list] = {}
        for c in mine:
            lv = c.level if c.level is not None else int(round(255 * max(c.drive or (0, 0, 0))))
            by_level.setdefault(lv, []).append(c)
        if not by_level:
            raise ConfigError(f"the response curves and the crosstalk need the three single-primary frames: missing "
                              f"primary {p} (no response capture with primary {p})")
        if len(by_level) < MIN_LEVELS or 255 not in by_level:
            missing = "its full drive (level 255)" if by_level and 255 not in by_level else f"{MIN_LEVELS} drive levels"
            raise ConfigError(f"response needs every primary alone at >= {MIN_LEVELS} drive levels including full "
                              f"drive: primary {p} has {len(by_level)} levels, missing {missing}")
        levels = sorted(by_level)
        ys = np.array([_mean_frames(cs, by_level[lv], roi)[0] for lv in levels]) - y_k
        curves[p] = {"levels": levels, "drive": [lv / 255.0 for lv in levels], "y": ys.tolist(),
                     "sigma": float(s_k.mean())}
    out: dict[str, Any] = {"curves": curves, "black": y_k.tolist(), "exposure_s": t0}
    if white:
        y_w, _ = _mean_frames(cs, white, roi)
        out["white"] = y_w.tolist()
        if off:
            y_0, _ = _mean_frames(cs, off, roi)
            out["zero"] = y_0.tolist()
            out["zero_from"] = "projector-off frames"
        elif "sensor" in results:
            out["zero"] = [dark_offset(results, t0)] * 3
            out["zero_from"] = "the sensor's dark level (no projector-off frame: the room must be dark)"
    return out


def _projected(curve: dict[str, Any]) -> np.ndarray:
    y = np.asarray(curve["y"], dtype=np.float64)
    u = y[-1] / np.linalg.norm(y[-1])
    return (y @ u) / float(y[-1] @ u)


def response_lut_rows(drive: np.ndarray, curves: list[np.ndarray]) -> list[list[float]]:
    """256 rows (drive, r, g, b) of the monotone cubic through the measured levels of each primary."""
    d = np.linspace(0.0, 1.0, LUT_ROWS)
    cols = []
    for f in curves:
        f = np.clip(np.maximum.accumulate(np.clip(f, 0.0, 1.0)), 0.0, 1.0)
        f[0], f[-1] = 0.0, 1.0
        cols.append(np.clip(interpolate.PchipInterpolator(drive, f)(d), 0.0, 1.0))
    rows = np.column_stack([d, *cols])
    rows = np.maximum.accumulate(rows, axis=0)
    rows[0, 1:], rows[-1, 1:] = 0.0, 1.0
    return [[round(float(x), 7) for x in r] for r in rows]


def response_fit(st: dict[str, Any], ctx: FitContext, results) -> BlockResult:
    est: list[Estimate] = []
    gammas, g_sig, g_res, curves, noise = [], [], [], [], []
    drive = None
    for p in "RGB":
        c = st["curves"][p]
        d = np.asarray(c["drive"], dtype=np.float64)
        f = _projected(c)
        full = float(np.linalg.norm(np.asarray(c["y"][-1])))
        sigma = c["sigma"] / max(full, 1e-12)
        inner = (d > 0) & (d < 1)

        def cost(g: float, f=f, d=d, inner=inner) -> float:
            return float(np.sum((f[inner] - d[inner] ** g) ** 2))

        r = optimize.minimize_scalar(cost, bounds=(0.2, 5.0), method="bounded", options={"xatol": 1e-7})
        g = float(r.x)
        res = f[inner] - d[inner] ** g
        jac = np.log(np.maximum(d[inner], 1e-12)) * d[inner] ** g
        s2 = max(float(np.sum(res**2)) / max(1, int(inner.sum()) - 1), sigma**2)
        gammas.append(g)
        g_sig.append(float(np.sqrt(s2 / np.sum(jac**2))))
        g_res.append(float(np.sqrt(np.mean(res**2))))
        noise.append(sigma)
        curves.append(f)
        drive = d if drive is None else drive
        if not np.array_equal(d, drive):
            raise ConfigError("response: every primary must be measured at the same drive levels")
    # the gamma model fits when its residual is within the noise of the levels (or 0.1 % of full scale)
    gamma_fits = all(r <= max(3.0 * s, 1e-3) for r, s in zip(g_res, noise))
    rows = response_lut_rows(drive, curves)
    lut_resid = float(np.sqrt(np.mean([(np.interp(drive, np.asarray(rows)[:, 0], np.asarray(rows)[:, 1 + k])
                                       - curves[k]) ** 2 for k in range(3)])))
    est.append(Estimate("rig.projector.response.gamma", [round(g, 6) for g in gammas], g_sig, g_res, "",
                        overlay={"rig.projector.response.model": "gamma",
                                 "rig.projector.response.gamma": [round(g, 6) for g in gammas]} if gamma_fits else {},
                        note="power law per primary (R, G, B); residual: RMS of the curve, fraction of full scale"
                        + ("" if gamma_fits else "; not used: the curve is not a power law within the noise, "
                           "fitted.yaml takes the LUT")))
    est.append(Estimate("rig.projector.response.lut", rows, float(np.mean(noise)), lut_resid, "of full scale",
                        overlay={} if gamma_fits else {"rig.projector.response.model": "lut",
                                                       "rig.projector.response.lut": rows},
                        note="monotone cubic through the levels, 256 rows (drive, r, g, b)"
                        + ("; not used: the gamma model fits within the noise" if gamma_fits else "")))
    if "white" in st and "zero" in st:
        w = np.asarray(st["white"]) - np.asarray(st["zero"])
        k = np.asarray(st["black"]) - np.asarray(st["zero"])
        b = float(k @ w / (w @ w))
        sigma = float(np.mean([st["curves"][p]["sigma"] for p in "RGB"]) / np.linalg.norm(w))
        resid = float(np.linalg.norm(k - b * w) / np.linalg.norm(w))
        if b <= 0:
            est.append(not_fitted("rig.projector.response.contrast_ratio", "the black frames are no brighter than "
                                  f"{st.get('zero_from', 'the zero level')}: the black level is below the noise"))
        else:
            cr = 1.0 / b
            est.append(Estimate("rig.projector.response.contrast_ratio", cr, cr * sigma / b, resid, "",
                                overlay={"rig.projector.response.contrast_ratio": cr},
                                note=f"full white over full black, zero from {st['zero_from']}"))
    else:
        est.append(not_fitted("rig.projector.response.contrast_ratio",
                              "needs full-white frames (primary W) and the sensor's dark level or projector-off frames"))
    model = {"drive": drive.tolist(), "measured": [f.tolist() for f in curves], "gamma": gammas,
             "gamma_fits": gamma_fits}
    return BlockResult("response", est, st, model)


def response_compare(a: dict[str, Any], b: dict[str, Any]) -> dict[str, Any]:
    out = {}
    for p in "RGB":
        fa, fb = _projected(a["curves"][p]), _projected(b["curves"][p])
        if fa.shape == fb.shape:
            out[f"curve_{p}_rms"] = float(np.sqrt(np.mean((fa - fb) ** 2)))
    for name, st in (("input", a), ("closure", b)):
        if "white" in st and "zero" in st:
            w = np.asarray(st["white"]) - np.asarray(st["zero"])
            k = np.asarray(st["black"]) - np.asarray(st["zero"])
            out[f"contrast_ratio_{name}"] = float((w @ w) / (k @ w)) if k @ w > 0 else None
    return out


FIT_BLOCKS.add("response", FitBlock(
    "response", ("response",), ("sensor",), response_statistics, response_fit, response_compare,
    keys=("rig.projector.response.gamma", "rig.projector.response.lut", "rig.projector.response.contrast_ratio"),
    doc="projector response per primary (gamma and LUT) and black level (contrast ratio)"))
