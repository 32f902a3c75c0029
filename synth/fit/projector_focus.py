"""The projector-focus block: the projector lens's focus distance and f-number from the
modulation of a phase-shifted grey fringe on the plane against depth.

Per depth, the N phase steps of a fringe of period P projector px give at every green site the
mean ``A0`` and the fundamental's amplitude ``A1 = (2/N)|Σ_n y_n e^{-2πi n/N}|`` (harmonics of the
projector's non-linear response below N − 1 leave it alone); the modulation ``A1/A0`` averaged
over a window at the image centre falls with the defocus of both lenses:

``m(z) = m0 · H_p(z) · H_c(z)``

* ``H_p``: the projector's defocus as the renderer makes it (:mod:`synth.render.projector`, the
  pre-filtered stack): the slide blurred by pixel-integrated discs of radius ``l·step``
  projector px, blended linearly at the circle of confusion's radius
  ``R fx_p |1/z − 1/S_p|`` (``R = f_p / (2 N_p)``), its response at ``1/P`` cycles per projector px;
* ``H_c``: the camera's, from the camera-lens block's fitted kernel at the fringe's frequency
  on the sensor, ``fx_p / (P fx_c)`` cycles per px, times the pixel's ``sinc``;
* ``m0``: the emitted fringe's own modulation (the response curve's, the projector pixels'), the
  same at every depth because the same fringe is shown at every depth.

(m0, N_p, S_p) are fitted by least squares from the best of a coarse grid.

References
----------
The depth-of-field of fringe projection: e.g. S. Zhang, High-Speed 3D Imaging with Digital Fringe
Projection Techniques (CRC Press, 2016), ch. 3 (the modulation of a defocused fringe).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from scipy import optimize

from synth.errors import ConfigError
from synth.fit.blocks import FIT_BLOCKS, BlockResult, Estimate, FitBlock, FitContext, dark_offset, not_fitted, plane_roi
from synth.fit.captures import CaptureSet
from synth.fit.lens import MAX_REL_UNCERTAINTY, ROI_FRACTION, _channel_weights, _green_sites, lens_kernel
from synth.rig.lens import disc_kernel


def projector_focus_statistics(cs: CaptureSet, ctx: FitContext, results) -> dict[str, Any]:
    spec = cs.spec
    caps = cs.of_kind("fringe")
    settings = {(c.period_px, c.steps, c.fringe_mean, c.fringe_amplitude) for c in caps}
    if len(settings) != 1:
        raise ConfigError(f"projector focus: every depth must show the same fringe (period, steps, mean, amplitude); "
                          f"the captures hold {len(settings)} different ones")
    period, steps, a, b = next(iter(settings))
    if period is None or steps is None:
        raise ConfigError(f"capture {caps[0].name}: a fringe frame needs period_px and steps")
    by_z: dict[float, dict[int, Any]] = {}
    for c in caps:
        if c.z_m is None or c.step is None:
            raise ConfigError(f"capture {c.name}: a fringe frame needs z_m and step")
        by_z.setdefault(float(c.z_m), {})[int(c.step)] = c
    if len(by_z) < 4:
        raise ConfigError(f"the projector focus fit needs the fringe at >= 4 depths, got {len(by_z)}")
    shape = (spec.height_px, spec.width_px)
    roi = plane_roi(shape, half_px=max(8, int(round(ROI_FRACTION * spec.width_px))))
    rows, cols = _green_sites(shape, spec.bayer_pattern, roi)
    sat = results["sensor"].statistics.get("saturation")
    top = (sat["plateau_dn"] if sat else spec.full_scale_dn) - 0.5
    per = []
    for z, group in sorted(by_z.items()):
        missing = sorted(set(range(steps)) - set(group))
        if missing:
            raise ConfigError(f"projector focus: the fringe at {z:g} m is missing steps {', '.join(map(str, missing))} "
                              f"of {steps}")
        t = cs.exposure(group[0])
        ys = []
        for n in range(steps):
            f = cs.frame(group[n])
            if float(f[rows, cols].max()) >= top:
                raise ConfigError(f"capture {group[n].name}: the fringe is saturated; lower its exposure")
            ys.append(f[rows, cols] - dark_offset(results, cs.exposure(group[n])))
        y = np.asarray(ys)
        delta = 2.0 * np.pi * np.arange(steps) / steps
        a0 = y.mean(axis=0)
        a1 = 2.0 / steps * np.abs(np.exp(-1j * delta) @ y)
        mod = a1 / np.maximum(a0, 1e-9)
        per.append({"z_m": z, "modulation": float(mod.mean()), "sem": float(mod.std() / np.sqrt(mod.size)),
                    "mean_dn": float(a0.mean()), "exposure_s": t})
    return {"per_depth": per, "period_px": period, "steps": steps, "fringe_mean": a, "fringe_amplitude": b}


def _disc_response(diameter_px: float, freq: float) -> float:
    k = disc_kernel(diameter_px)
    r = k.shape[0] // 2
    m = np.arange(-r, r + 1, dtype=np.float64)
    return float(np.sum(k.sum(axis=0) * np.cos(2.0 * np.pi * freq * m)))


def projector_transfer(optics, fx_px: float, z_m: float, freq: float) -> float:
    """The renderer's projector defocus at depth z, as a transfer at ``freq`` cycles per projector px."""
    if not optics.thin_lens:
        return 1.0
    step, n = optics.defocus_levels(fx_px)
    radius = optics.aperture_radius_m * fx_px * abs(1.0 / z_m - 1.0 / optics.focus_distance_m)
    x = min(max(radius / step, 0.0), n - 1.0)
    l0 = min(math.floor(x), n - 2)
    t = x - l0
    d0 = 1.0 if l0 == 0 else _disc_response(2.0 * l0 * step, freq)
    d1 = _disc_response(2.0 * (l0 + 1) * step, freq)
    return (1.0 - t) * d0 + t * d1


def camera_transfer(ctx: FitContext, lens: tuple[float, float, float], z_m: float, freq: float,
                    weights: np.ndarray) -> float:
    """The camera's pixel and lens kernel at depth z, as a transfer at ``freq`` cycles per px along x."""
    k = lens_kernel(ctx, lens[0], lens[1], lens[2], z_m, weights)
    r = k.shape[0] // 2
    m = np.arange(-r, r + 1, dtype=np.float64)
    return float(np.sinc(freq) * np.sum(k.sum(axis=0) * np.cos(2.0 * np.pi * freq * m)))


def projector_focus_fit(st: dict[str, Any], ctx: FitContext, results) -> BlockResult:
    keys = ("rig.projector.optics.focus_distance_m", "rig.projector.optics.f_number")
    base = ctx.cfg.rig.projector.optics
    if not base.thin_lens:
        return BlockResult("projector_focus", [not_fitted(k, "rig.projector.optics.model is pinhole") for k in keys], st,
                           fitted=False, reason="pinhole projector")
    lens = results.get("lens")
    vals = [None if lens is None else lens.value(k) for k in ("camera.optics.f_number", "camera.optics.focus_distance_m")]
    if lens is None or any(v is None for v in vals):
        why = "needs the camera's f-number and focus from the slanted edges (the camera's blur is in the modulation)"
        return BlockResult("projector_focus", [not_fitted(k, why) for k in keys], st, fitted=False, reason=why)
    sig_est = lens.get("camera.optics.blur_sigma_px")
    cam_lens = (float(sig_est.value if sig_est is not None and sig_est.value is not None else 0.0), float(vals[0]),
                float(vals[1]))
    cw = _channel_weights(ctx, results)
    fx_p = ctx.rig.projector.fx_px
    f_p = 1.0 / float(st["period_px"])
    f_c = fx_p / (float(st["period_px"]) * ctx.camera.fx_px)
    z = np.array([d["z_m"] for d in st["per_depth"]])
    m = np.array([d["modulation"] for d in st["per_depth"]])
    e = np.maximum(np.array([d["sem"] for d in st["per_depth"]]), 1e-4 * m)
    hc = np.array([camera_transfer(ctx, cam_lens, zz, f_c, cw) for zz in z])

    def model(p: np.ndarray) -> np.ndarray:
        o = base.model_copy(update={"f_number": float(p[1]), "focus_distance_m": float(p[2])})
        return p[0] * hc * np.array([projector_transfer(o, fx_p, zz, f_p) for zz in z])

    def resid(p: np.ndarray) -> np.ndarray:
        return (model(p) - m) / e

    best = None
    for focus in np.geomspace(0.3, 5.0, 15):
        for n in (1.0, 1.4, 2.0, 2.8, 4.0, 5.6):
            p = np.array([1.0, n, focus])
            shape = model(p)
            p[0] = float(np.sum(shape * m / e**2) / np.sum(shape**2 / e**2))
            c = float(np.sum(resid(p) ** 2))
            if best is None or c < best[0]:
                best = (c, p)
    r = optimize.least_squares(resid, best[1], bounds=([0.0, 0.7, 0.06], [10.0, 32.0, 1000.0]), diff_step=1e-3,
                               x_scale=[0.1, 0.3, 0.1])
    dof = max(1, z.size - 3)
    chi2 = float(2 * r.cost / dof)
    with np.errstate(all="ignore"):
        cov = np.linalg.pinv(r.jac.T @ r.jac) * max(chi2, 1.0)
    sig = np.sqrt(np.maximum(np.diag(cov), 0.0))
    resid_rms = float(np.sqrt(np.mean(((model(r.x) - m) / m) ** 2)))
    est = []
    for i, key in ((2, keys[0]), (1, keys[1])):
        val = float(r.x[i])
        rel = sig[i] / val
        if not np.isfinite(rel) or rel > MAX_REL_UNCERTAINTY:
            est.append(Estimate(key, val, float(sig[i]), resid_rms, "m" if i == 2 else "", fitted=False,
                                reason=f"not identifiable from the fringe modulation (1-sigma {100 * rel:.0f} %: "
                                       f"the projector's blur stays below what the fringe resolves)"))
        else:
            est.append(Estimate(key, val, float(sig[i]), resid_rms, "m" if i == 2 else "", overlay={key: round(val, 6)},
                                note="fit of the modulation against depth; residual: RMS relative"))
    model_out = {"z_m": z.tolist(), "modulation_model": model(r.x).tolist(), "m0": float(r.x[0]),
                 "camera_transfer": hc.tolist(), "freq_projector_cy_px": f_p, "freq_camera_cy_px": f_c,
                 "chi2_per_dof": chi2}
    return BlockResult("projector_focus", est, st, model_out)


def projector_focus_compare(a: dict[str, Any], b: dict[str, Any]) -> dict[str, Any]:
    bz = {d["z_m"]: d["modulation"] for d in b["per_depth"]}
    rel = [bz[d["z_m"]] / d["modulation"] - 1.0 for d in a["per_depth"] if d["z_m"] in bz]
    return {"modulation_rms_rel": float(np.sqrt(np.mean(np.square(rel)))) if rel else None,
            "modulation_max_rel": float(np.max(np.abs(rel))) if rel else None}


FIT_BLOCKS.add("projector_focus", FitBlock(
    "projector_focus", ("fringe",), ("sensor", "lens"), projector_focus_statistics, projector_focus_fit,
    projector_focus_compare,
    keys=("rig.projector.optics.focus_distance_m", "rig.projector.optics.f_number"),
    doc="projector focus distance and f-number from the fringe modulation against depth"))
