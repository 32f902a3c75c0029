"""The sensor block: EMVA 1288 from the dark frames, the photon-transfer pairs, a grey stack and
the overexposed frames.

Per Bayer sub-plane, over a centred region (half the frame in each direction):

* photon transfer: for each grey level, ``μ_y = ½(ȳ_A + ȳ_B)`` and the temporal variance
  ``σ²_y = ½ var(y_A − y_B)`` (the fixed patterns cancel in the difference); the same of two
  capped-lens frames gives ``μ_y.dark``, ``σ²_y.dark``. The system gain is the slope of
  ``σ²_y − σ²_y.dark = K (μ_y − μ_y.dark)`` over the levels below 70 % of saturation (a
  weighted fit through the origin, weights ``N / σ⁴`` of the variance estimates);
* dark noise: ``σ_d = √(σ²_y.dark − 1/12 − K² μ_d) / K`` (Sheppard's quantisation term; ``μ_d``
  the dark charge at that exposure), meaningful while ``σ_y.dark`` stays above ~0.5 DN;
* black level and dark current: the dark mean against exposure, ``μ_y.dark(t) = b + K i_d t``
  (with darks at one exposure only, ``b = μ_y.dark`` and the dark current is not fitted);
* saturation: the plateau of the overexposed frames, ``(y_sat − b) / K`` (every pixel of the
  region must sit on it);
* DSNU, row and column noise: the mean of the L dark frames split into row offsets, column
  offsets and a pixel residual (a two-way layout), each variance less its share of the temporal
  noise (the per-pixel variance over the stack, over L), over K;
* PRNU: the spatial variance of the mean of L grey frames, high-passed (the frame minus its 5x5
  box mean, which removes the illumination's slow fall-off and divides a white pattern's variance
  by 1 − 1/25), less the temporal part and less the dark frame's fixed pattern high-passed alike:
  ``PRNU = √(s²_grey − s²_dark) / (μ_grey − μ_dark)``.

References
----------
EMVA Standard 1288, Release 4.0 Linear: Standard for Characterization of Image Sensors and Cameras
(2021), sections 6 (photon transfer), 8 (spatial non-uniformity).
W. F. Sheppard, "On the calculation of the most probable values of frequency-constants ...",
Proc. London Math. Soc. (1898) (the 1/12 DN² of quantisation).
"""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np

from synth.errors import ConfigError
from synth.fit.blocks import FIT_BLOCKS, BlockResult, Estimate, FitBlock, FitContext, not_fitted, plane_roi, planes_of
from synth.fit.captures import CaptureSet

PLANES = ("R", "G1", "G2", "B")
HIGHPASS_PX = 5
#: photon-transfer points up to this fraction of the saturation plateau (above the dark) fit K
PTC_LINEAR_FRACTION = 0.7


def _planes(cs: CaptureSet, caps, roi) -> dict[str, np.ndarray]:
    """Stacked sub-planes of several frames: plane -> float64 [L, h, w]."""
    out: dict[str, list[np.ndarray]] = {p: [] for p in PLANES}
    for c in caps:
        for p, a in planes_of(cs.frame(c), cs.spec.bayer_pattern, roi).items():
            out[p].append(a)
    return {p: np.stack(v) for p, v in out.items()}


def _highpass_var(img: np.ndarray) -> float:
    """Variance of ``img - box5(img)`` over the interior, divided by ``1 - 1/25`` (a white
    pattern's variance is kept)."""
    k = HIGHPASS_PX
    hp = img - cv2.blur(img, (k, k), borderType=cv2.BORDER_REFLECT)
    m = k // 2
    return float(np.var(hp[m:-m, m:-m]) / (1.0 - 1.0 / (k * k)))


def _spatial(stack: np.ndarray) -> tuple[float, float, float]:
    """(mean, high-passed spatial variance of the stack mean, temporal variance of one frame)."""
    mean_img = stack.mean(axis=0)
    temporal = float(stack.var(axis=0, ddof=1).mean()) if stack.shape[0] > 1 else 0.0
    return float(mean_img.mean()), _highpass_var(mean_img), temporal


def _row_column_split(stack: np.ndarray) -> dict[str, float]:
    """The mean of L dark frames [L, nr, nc] as a two-way layout: row offsets, column offsets and a
    pixel residual (DN² each, the temporal part of the mean removed from the pixel term):
    ``E[Σ R²] = s²_pix (nr − 1)(nc − 1)`` for the residual R of the row and column means, and the row
    means' variance is ``s²_row + s²_pix/nc`` (columns alike)."""
    n_frames, nr, nc = stack.shape
    mean = stack.mean(axis=0)
    temporal = float(stack.var(axis=0, ddof=1).mean()) if n_frames > 1 else 0.0
    r, c, g = mean.mean(axis=1), mean.mean(axis=0), float(mean.mean())
    resid = mean - r[:, None] - c[None, :] + g
    pix_total = float(np.sum(resid**2) / ((nr - 1) * (nc - 1)))
    return {"pixel_dn2": pix_total - temporal / n_frames, "row_dn2": float(np.var(r, ddof=1)) - pix_total / nc,
            "column_dn2": float(np.var(c, ddof=1)) - pix_total / nr, "rows": nr, "columns": nc,
            "frames": n_frames, "temporal_dn2": temporal}


def sensor_statistics(cs: CaptureSet, ctx: FitContext, results) -> dict[str, Any]:
    spec = cs.spec
    roi = plane_roi((spec.height_px, spec.width_px), 0.5, 0.5)
    darks = cs.of_kind("dark")
    ptc = cs.of_kind("ptc")
    ref = [c for c in darks if c.group in (None, "reference")]
    if not ref:
        raise ConfigError("sensor (EMVA 1288) needs capped-lens dark frames at the reference exposure (kind dark, "
                          "group reference): none given")
    if len(ref) < 2:
        raise ConfigError(f"sensor: the dark noise needs two dark frames at the reference exposure, got {len(ref)} "
                          f"({ref[0].name})")
    t_ref = cs.exposure(ref[0])
    for c in ref:
        if abs(cs.exposure(c) - t_ref) > 1e-9 * t_ref:
            raise ConfigError(f"capture {c.name}: the reference darks must share one exposure ({t_ref} s), got "
                              f"{cs.exposure(c)} s")
    d = _planes(cs, ref, roi)
    dark = {}
    for p in PLANES:
        a, b = d[p][0], d[p][1]
        m, s_hp, temporal = _spatial(d[p])
        # the temporal variance: per pixel over the stack (all frames), or of the difference of two
        var = temporal if d[p].shape[0] >= 3 else float(0.5 * np.var(a - b))
        dark[p] = {"mean": float(d[p].mean()), "var": var, "spatial_var": s_hp,
                   "temporal_var": temporal, "frames": int(d[p].shape[0])}
    # the fixed pattern of the mean dark frame split into rows, columns and pixels (EMVA 1288 4.0)
    stack = np.stack([cs.frame(c) for c in ref])
    fpn = _row_column_split(stack)
    # dark mean against exposure
    by_t: dict[float, list] = {}
    for c in darks:
        by_t.setdefault(round(cs.exposure(c), 12), []).append(c)
    full_frame = (slice(0, spec.height_px), slice(0, spec.width_px))
    dark_vs_t = []
    for t, group in sorted(by_t.items()):
        means = [cs.frame(c)[full_frame].mean() for c in group]
        sem = float(np.sqrt(np.mean([cs.frame(c)[full_frame].var() for c in group]) / (spec.height_px * spec.width_px
                                                                                     * len(group))))
        dark_vs_t.append((t, float(np.mean(means)), len(group), sem))
    # saturation plateau
    sat = None
    sat_caps = cs.of_kind("saturation")
    if sat_caps:
        vals = np.concatenate([cs.frame(c)[roi].ravel() for c in sat_caps])
        plateau = float(np.median(vals))
        on = float(np.mean(np.abs(vals - plateau) <= 0.5))
        if on < 0.99:
            worst = sat_caps[0].name
            raise ConfigError(f"capture {worst}: not saturated ({100 * on:.1f} % of the central region at the plateau "
                              f"{plateau:.0f} DN, need 99 %): take the saturation frames with a longer exposure")
        sat = {"plateau_dn": plateau, "adc_limited": bool(plateau >= spec.full_scale_dn - 0.5)}
    # photon-transfer pairs
    levels: dict[int, list] = {}
    for c in ptc:
        levels.setdefault(c.level if c.level is not None else -1, []).append(c)
    points = []
    for lv, pair in sorted(levels.items()):
        if len(pair) < 2:
            raise ConfigError(f"capture {pair[0].name}: the photon transfer needs two frames per level, level {lv} has "
                              f"one")
        for c in pair:
            if abs(cs.exposure(c) - t_ref) > 1e-9 * t_ref:
                raise ConfigError(f"capture {c.name}: ptc frames are taken at the reference exposure of the darks "
                                  f"({t_ref} s), got {cs.exposure(c)} s")
        a_img, b_img = cs.frame(pair[0]), cs.frame(pair[1])
        top = max(float(a_img[roi].max()), float(b_img[roi].max()))
        pa, pb = planes_of(a_img, spec.bayer_pattern, roi), planes_of(b_img, spec.bayer_pattern, roi)
        for p in PLANES:
            a, b = pa[p], pb[p]
            points.append({"level": lv, "plane": p, "mean": float(0.5 * (a.mean() + b.mean())),
                           "var": float(0.5 * np.var(a - b)), "n": int(a.size), "max_dn": top,
                           "names": [pair[0].name, pair[1].name]})
    grey = None
    prnu_caps = cs.of_kind("prnu")
    if prnu_caps:
        if len(prnu_caps) < 4:
            raise ConfigError(f"sensor: PRNU needs at least 4 frames of the grey stack (kind prnu), got {len(prnu_caps)}")
        g = _planes(cs, prnu_caps, roi)
        if max(float(g[p].max()) for p in PLANES) >= (sat["plateau_dn"] - 1 if sat else spec.full_scale_dn):
            raise ConfigError(f"capture {prnu_caps[0].name}: the PRNU stack is saturated; use a lower grey level")
        grey = {}
        for p in PLANES:
            m, s_hp, temporal = _spatial(g[p])
            grey[p] = {"mean": m, "spatial_var": s_hp, "temporal_var": temporal, "frames": int(g[p].shape[0])}
    return {"t_ref_s": t_ref, "dark": dark, "dark_fpn": fpn, "dark_vs_exposure": dark_vs_t, "saturation": sat,
            "ptc": points, "grey": grey, "full_scale_dn": spec.full_scale_dn}


def sensor_fit(st: dict[str, Any], ctx: FitContext, results) -> BlockResult:
    est: list[Estimate] = []
    notes: list[str] = []
    dark = st["dark"]
    # black level and dark current: the dark mean against exposure
    dvt = st["dark_vs_exposure"]
    if len(dvt) >= 2:
        t = np.array([x[0] for x in dvt])
        y = np.array([x[1] for x in dvt])
        e = np.array([x[3] for x in dvt])
        slope, intercept = np.polyfit(t, y, 1, w=1.0 / np.maximum(e, 1e-12))
        black = float(intercept)
        resid = float(np.sqrt(np.mean((y - (slope * t + intercept)) ** 2)))
        # the means' standard errors through the line (two exposures: exactly determined)
        dt = float(np.ptp(t))
        slope_sigma = float(np.sqrt(e[0] ** 2 + e[-1] ** 2) / dt)
        black_sigma = float(np.hypot(e[0], slope_sigma * t[0]))
    else:
        black = float(np.mean([dark[p]["mean"] for p in PLANES]))
        slope, resid, slope_sigma, black_sigma = None, None, None, float(dvt[0][3])
        notes.append("dark frames at one exposure only: the black level is the dark mean (the dark current, not "
                     "fitted, is in it)")
    mu_dark = {p: dark[p]["mean"] for p in PLANES}
    var_dark = {p: dark[p]["var"] for p in PLANES}
    sat = st["saturation"]
    pts = st["ptc"]
    if len(pts) < 4 * 10 and len({q["level"] for q in pts}) < 10:
        raise ConfigError(f"sensor: the photon transfer needs at least 10 grey levels (kind ptc, two frames each), "
                          f"got {len({q['level'] for q in pts})}")
    x = np.array([q["mean"] - mu_dark[q["plane"]] for q in pts])
    v = np.array([q["var"] - var_dark[q["plane"]] for q in pts])
    n = np.array([q["n"] for q in pts], dtype=np.float64)
    limit = (sat["plateau_dn"] - black) * PTC_LINEAR_FRACTION if sat else 0.6 * (st["full_scale_dn"] - black)
    clipped = np.array([q["max_dn"] >= (sat["plateau_dn"] - 0.5 if sat else st["full_scale_dn"]) for q in pts])
    use = (x > 0.01 * limit) & (x <= limit) & ~clipped
    if int(use.sum()) < 12:
        raise ConfigError(f"sensor: only {int(use.sum())} photon-transfer points lie between 1 % and "
                          f"{100 * PTC_LINEAR_FRACTION:.0f} % of saturation without a clipped pixel; spread the grey "
                          f"levels (or the reference exposure) over the range")
    var_sig = np.sqrt(2.0 / n) * np.maximum(v + np.array([var_dark[q["plane"]] for q in pts]), 1e-6)
    w = 1.0 / var_sig[use] ** 2
    k = float(np.sum(w * x[use] * v[use]) / np.sum(w * x[use] ** 2))
    res = v[use] - k * x[use]
    dof = max(1, int(use.sum()) - 1)
    k_sigma = float(np.sqrt(np.sum(w * res**2) / dof / np.sum(w * x[use] ** 2)))
    k_resid = float(np.sqrt(np.mean((res / np.maximum(v[use], 1e-9)) ** 2)))
    est.append(Estimate("camera.sensor.gain_dn_per_e", k, k_sigma, k_resid, "DN/e-",
                        overlay={"camera.sensor.gain_dn_per_e": k},
                        note=f"slope of the photon transfer over {int(use.sum())} points (residual: RMS relative)"))
    t_ref = st["t_ref_s"]
    dc = None
    if slope is not None:
        dc = float(slope / k)
        dc_sigma = float(slope_sigma / k)
        est.append(Estimate("camera.sensor.dark_current_e_per_s", dc, dc_sigma, resid, "e-/s",
                            overlay={"camera.sensor.dark_current_e_per_s": max(dc, 0.0)},
                            note="slope of the dark mean against exposure over K"))
    else:
        est.append(not_fitted("camera.sensor.dark_current_e_per_s",
                              "needs capped-lens frames at a second exposure (kind dark, group current)", "e-/s"))
    est.append(Estimate("camera.sensor.black_level_dn", black, black_sigma, resid, "DN",
                        overlay={"camera.sensor.black_level_dn": black},
                        note="dark mean extrapolated to zero exposure"))
    mu_d = (dc or 0.0) * t_ref
    sd2 = np.array([(var_dark[p] - 1.0 / 12.0) / k**2 - mu_d for p in PLANES])
    if np.sqrt(np.mean([var_dark[p] for p in PLANES])) < 0.5:
        est.append(not_fitted("camera.sensor.dark_noise_e", f"the dark noise is {np.sqrt(np.mean(list(var_dark.values()))):.2f} DN, "
                              "below the 0.5 DN that quantisation lets through (EMVA 1288): raise the gain", "e-"))
    else:
        sd = float(np.sqrt(max(float(sd2.mean()), 0.0)))
        est.append(Estimate("camera.sensor.dark_noise_e", sd, float(np.std(np.sqrt(np.maximum(sd2, 0))) / 2 + sd * k_sigma / k),
                            float(np.std(np.sqrt(np.maximum(sd2, 0)))), "e- rms",
                            overlay={"camera.sensor.dark_noise_e": sd},
                            note="√(σ²_y.dark − 1/12 − K²μ_d)/K, mean of the four Bayer planes"))
    if sat:
        sat_e = float((sat["plateau_dn"] - black) / k)
        est.append(Estimate("camera.sensor.saturation_e", sat_e, sat_e * k_sigma / k, 0.5 / k, "e-",
                            overlay={"camera.sensor.saturation_e": sat_e},
                            note="plateau of the overexposed frames" + (" (ADC-limited: the effective saturation)"
                                                                          if sat["adc_limited"] else "")))
    else:
        est.append(not_fitted("camera.sensor.saturation_e", "needs overexposed frames (kind saturation)", "e-"))
    # the dark fixed pattern as the grey stack sees it (high-passed per plane), subtracted from the grey's
    dsnu_dn2 = {p: dark[p]["spatial_var"] - dark[p]["temporal_var"] / dark[p]["frames"] for p in PLANES}
    fpn = st["dark_fpn"]
    if fpn["frames"] < 4:
        for key in ("camera.sensor.dsnu_e", "camera.sensor.row_noise_e", "camera.sensor.column_noise_e"):
            est.append(not_fitted(key, "needs at least 4 dark frames at the reference exposure", "e-"))
    else:
        n_px = fpn["rows"] * fpn["columns"]
        for key, part, count in (("camera.sensor.dsnu_e", "pixel_dn2", n_px), ("camera.sensor.row_noise_e", "row_dn2",
                                                                             fpn["rows"]),
                                 ("camera.sensor.column_noise_e", "column_dn2", fpn["columns"])):
            var = max(fpn[part], 0.0)
            val = float(np.sqrt(var) / k)
            # a variance from `count` independent values: relative std sqrt(2/count) (halved for the rms)
            total = var + (fpn["pixel_dn2"] + fpn["temporal_dn2"] / fpn["frames"]) / (n_px / count if part != "pixel_dn2"
                                                                                    else 1.0)
            sigma = float(np.sqrt(2.0 / count) * total / (2.0 * max(np.sqrt(var), 1e-12)) / k)
            est.append(Estimate(key, val, sigma, None, "e- rms", overlay={key: round(val, 6)},
                                note={"pixel_dn2": "pixel part of the mean dark frame's fixed pattern (rows and columns "
                                                   "taken out, its temporal part removed)",
                                      "row_dn2": "variance of the mean dark frame's row means less the pixel part",
                                      "column_dn2": "variance of its column means less the pixel part"}[part]))
    g = st["grey"]
    if g is None:
        est.append(not_fitted("camera.sensor.prnu_pct", "needs the grey stack (kind prnu)", "%"))
    else:
        per = []
        for p in PLANES:
            s2 = g[p]["spatial_var"] - g[p]["temporal_var"] / g[p]["frames"] - max(dsnu_dn2[p], 0.0)
            per.append(100.0 * np.sqrt(max(s2, 0.0)) / (g[p]["mean"] - mu_dark[p]))
        per = np.array(per)
        prnu = float(per.mean())
        est.append(Estimate("camera.sensor.prnu_pct", prnu, float(per.std() / 2), float(per.std()), "%",
                            overlay={"camera.sensor.prnu_pct": prnu},
                            note="high-passed spatial variance of the mean grey frame less temporal and DSNU parts"))
    model = {"ptc_x_dn": x.tolist(), "ptc_var_dn2": v.tolist(), "ptc_used": use.tolist(), "gain": k,
             "planes": [q["plane"] for q in pts], "limit_dn": float(limit)}
    return BlockResult("sensor", est, st, model, notes)


def sensor_compare(a: dict[str, Any], b: dict[str, Any]) -> dict[str, Any]:
    """Photon transfer of the captures (a) against the closure (b): per Bayer plane, the closure's
    temporal variance interpolated at the captures' mean levels (dark-subtracted), relative; and
    the dark statistics."""
    rel_var = []
    for p in PLANES:
        qa = sorted((q["mean"] - a["dark"][p]["mean"], q["var"] - a["dark"][p]["var"]) for q in a["ptc"]
                    if q["plane"] == p)
        qb = sorted((q["mean"] - b["dark"][p]["mean"], q["var"] - b["dark"][p]["var"]) for q in b["ptc"]
                    if q["plane"] == p)
        if len(qb) < 2:
            continue
        xb, vb = np.array(qb).T
        top = (a["saturation"]["plateau_dn"] - a["dark"][p]["mean"]) * PTC_LINEAR_FRACTION if a.get("saturation") \
            else np.inf
        for x, v in qa:
            if xb[0] <= x <= min(xb[-1], top) and v > 0:
                rel_var.append(float(np.interp(x, xb, vb)) / v - 1.0)
    out: dict[str, Any] = {
        "ptc_variance_rms_rel": float(np.sqrt(np.mean(np.square(rel_var)))) if rel_var else None,
        "ptc_points": len(rel_var),
        "dark_mean_dn": [float(np.mean([a["dark"][p]["mean"] for p in PLANES])),
                         float(np.mean([b["dark"][p]["mean"] for p in PLANES]))],
        "dark_var_dn2": [float(np.mean([a["dark"][p]["var"] for p in PLANES])),
                         float(np.mean([b["dark"][p]["var"] for p in PLANES]))],
    }
    if a.get("saturation") and b.get("saturation"):
        out["saturation_plateau_dn"] = [a["saturation"]["plateau_dn"], b["saturation"]["plateau_dn"]]
    return out


FIT_BLOCKS.add("sensor", FitBlock(
    "sensor", ("dark", "ptc", "prnu", "saturation"), (), sensor_statistics, sensor_fit, sensor_compare,
    keys=("camera.sensor.gain_dn_per_e", "camera.sensor.dark_noise_e", "camera.sensor.black_level_dn",
          "camera.sensor.dark_current_e_per_s", "camera.sensor.saturation_e", "camera.sensor.dsnu_e",
          "camera.sensor.row_noise_e", "camera.sensor.column_noise_e",
          "camera.sensor.prnu_pct"),
    doc="EMVA 1288: photon transfer, dark noise, black level, dark current, saturation, DSNU, PRNU"))
