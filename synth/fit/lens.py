"""The camera-lens block: aberration blur, focus distance and f-number from a slanted edge at
several depths.

The camera stage blurs the ideal image (each render pixel the integral of the scene over its
square) with discrete kernels at the render pitch: the defocus disc of the thin lens at the
plane's depth (:func:`synth.camera.optics.defocus_by_depth`: the circle of confusion
``c = (f fx / N) |1/z − 1/S|`` render px, in layers 0.5 px apart, each channel about its own
focus with ``axial_ca_um``), then the lens PSF (the Airy pattern at N and a Gaussian of
``blur_sigma_px (N_ref/N)^p`` native px, :func:`synth.camera.optics.psf_kernel`; with
``blur_field_growth`` the stage blends the axis PSF with the corner's per pixel, and so does the
model at each site). A straight edge seen through that is, at a pixel at signed distance s from the edge,
``dark + (light − dark) Σ_mn k[m, n] L(s − m cos a − n sin a)`` with ``L`` the light fraction of a
pixel square (the CDF of the sum of two uniforms, closed form) and a the edge's tilt: the edge
spread function of the simulator, exactly, for given (σ, N, S). The fit:

1. per depth, an erf edge over the green Bayer sites of a window at the image centre gives the
   edge's tilt and position;
2. (σ, N, S) by least squares over every depth's green sites at once, the edge's light and dark
   levels with a linear gradient on each side (the illumination's fall-off) and a small shift of
   the edge from the erf's position (first order, the spread's slope) solved linearly per depth
   (variable projection), from the best of a coarse grid over (N, S);
3. an uncertainty from the Jacobian; a parameter the edges do not constrain (a blur kernel below
   the render pixel at every depth, a circle of confusion under one pixel everywhere) is not fitted.

The report also shows the ISO 12233 edge spread and e-SFR (MTF) per depth: the green sites binned
at a quarter pixel along the edge normal, differentiated, Hamming-windowed and Fourier-transformed.

References
----------
ISO 12233:2017, Photography — Electronic still picture imaging — Resolution and spatial frequency
responses (the slanted-edge e-SFR, annex D).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from scipy import optimize, special

from synth.camera.optics import defocus_by_depth, field_blur_weight, psf_kernel
from synth.errors import ConfigError
from synth.fit.blocks import FIT_BLOCKS, BlockResult, Estimate, FitBlock, FitContext, dark_offset, not_fitted, plane_roi
from synth.fit.captures import CaptureSet, bayer_planes

#: half width of the edge window, as a fraction of the image width
ROI_FRACTION = 0.075
#: a parameter whose relative 1-sigma uncertainty exceeds this is not fitted
MAX_REL_UNCERTAINTY = 0.25
ESF_BIN_PX = 0.25


def light_fraction(s: np.ndarray, angle_rad: float) -> np.ndarray:
    """Fraction of a unit pixel square on the light side (``< 0``) of an edge at signed distance
    ``s`` from the pixel centre, for an edge tilted ``angle_rad``: the CDF of
    ``X cos a + Y sin a`` with X, Y uniform on [−½, ½], at −s, the trapezoid's CDF
    ``[R(t + a) − R(t + b) − R(t − b) + R(t − a)] / (2 c d)`` with ``R(x) = max(x, 0)²``,
    ``c, d = |cos a|, |sin a|``, ``a, b = (c ± d)/2``."""
    c, d = abs(math.cos(angle_rad)), abs(math.sin(angle_rad))
    c, d = max(c, d), min(c, d)
    t = -np.asarray(s, dtype=np.float64)
    if d < 1e-6:
        return np.clip(t / c + 0.5, 0.0, 1.0)
    a, b = 0.5 * (c + d), 0.5 * (c - d)

    def r(x: np.ndarray) -> np.ndarray:
        y = np.maximum(x, 0.0)
        return y * y

    return (r(t + a) - r(t + b) - r(t - b) + r(t - a)) / (2.0 * c * d)


def lens_kernel(ctx: FitContext, sigma_native_px: float, f_number: float, focus_m: float, z_m: float,
                channel_weights: np.ndarray, corner: bool = False) -> np.ndarray:
    """The camera stage's blur kernel at a depth (render px, odd square, sums to 1): the defocus of
    ``defocus_by_depth`` (each channel about its own focus with ``axial_ca_um``) and the PSF of
    ``psf_kernel`` at these lens values (its diffraction and Gaussian parts applied in turn, as
    ``psf_kernel`` composes them), mixed over the channels that reach a site (``channel_weights``,
    the crosstalk's share of each channel's light). ``sigma_native_px`` is ``blur_sigma_px``, the
    blur quoted at ``blur_f_number_ref``: the Gaussian is the lens's aberration blur at
    ``f_number`` (``blur_aperture_exponent``), on the axis or, ``corner``, at the image corner
    (``blur_field_growth``; the camera stage blends the two per pixel, :func:`field_weights`)."""
    base = ctx.cfg.camera.optics
    cam = ctx.camera
    optics = base.model_copy(update={"blur_sigma_px": float(sigma_native_px), "f_number": float(f_number),
                                     "focus_distance_m": float(focus_m)})
    aberration = float(optics.aberration_sigma_native_px(1.0 if corner else 0.0))
    n = 15
    delta = np.zeros((2 * n + 1, 2 * n + 1, 3), np.float32)
    delta[n, n, :] = 1.0
    img = delta
    if base.thin_lens and base.defocus == "depth":
        img = defocus_by_depth(delta, np.full(delta.shape[:2], float(z_m)), cam, optics)
    import cv2

    out = np.zeros(delta.shape[:2], np.float64)
    for c in range(3):
        if channel_weights[c] == 0:
            continue
        ch = np.ascontiguousarray(img[..., c])
        for k in (_airy(ctx, float(f_number), c), _gauss(ctx, aberration, c)):
            if k is not None:
                ch = cv2.filter2D(ch, -1, k, borderType=cv2.BORDER_CONSTANT)
        out += channel_weights[c] * ch
    out /= out.sum()
    nz = np.nonzero(out > 1e-7)
    r = int(max(np.abs(nz[0] - n).max(), np.abs(nz[1] - n).max())) if nz[0].size else 0
    return out[n - r:n + r + 1, n - r:n + r + 1]


#: relative spacing of the f-numbers at which the diffraction kernel is computed (linear in between)
AIRY_STEP = 0.02
_AIRY: dict[tuple, np.ndarray | None] = {}


def _airy_node(ctx: FitContext, n: float, channel: int) -> np.ndarray | None:
    base = ctx.cfg.camera.optics
    key = (id(ctx.cfg), round(n, 9), channel)
    if key not in _AIRY:
        if len(_AIRY) > 256:
            _AIRY.clear()
        o = base.model_copy(update={"blur_sigma_px": 0.0, "f_number": n})
        cam = ctx.camera
        _AIRY[key] = psf_kernel(o, cam.pixel_pitch_um, cam.native_pixel_pitch_um, channel, ctx.cfg.rig.camera_qe)
    return _AIRY[key]


def _airy(ctx: FitContext, f_number: float, channel: int) -> np.ndarray | None:
    """The camera stage's diffraction kernel (``psf_kernel`` without the Gaussian) at an f-number,
    interpolated linearly in log N between nodes ``AIRY_STEP`` apart (computing it costs ~0.1 s)."""
    if not ctx.cfg.camera.optics.diffraction:
        return None
    h = math.log1p(AIRY_STEP)
    x = math.log(f_number) / h
    i = math.floor(x)
    t = x - i
    if t < 1e-9 or t > 1.0 - 1e-9:  # on a node
        return _airy_node(ctx, math.exp(round(x) * h), channel)
    a, b = _airy_node(ctx, math.exp(i * h), channel), _airy_node(ctx, math.exp((i + 1) * h), channel)
    r = max(a.shape[0], b.shape[0]) // 2
    out = np.zeros((2 * r + 1, 2 * r + 1))
    for k, wgt in ((a, 1.0 - t), (b, t)):
        q = k.shape[0] // 2
        out[r - q:r + q + 1, r - q:r + q + 1] += wgt * k
    return (out / out.sum()).astype(np.float32)


def _gauss(ctx: FitContext, sigma_native_px: float, channel: int) -> np.ndarray | None:
    """The camera stage's aberration kernel (``psf_kernel`` without diffraction) of a Gaussian of
    ``sigma_native_px`` native px (the blur where it applies, not ``blur_sigma_px``)."""
    if sigma_native_px <= 0:
        return None
    o = ctx.cfg.camera.optics.model_copy(update={"blur_sigma_px": float(sigma_native_px), "diffraction": False})
    cam = ctx.camera
    return psf_kernel(o, cam.pixel_pitch_um, cam.native_pixel_pitch_um, channel, ctx.cfg.rig.camera_qe,
                      float(sigma_native_px))


def field_weights(ctx: FitContext, rows: np.ndarray, cols: np.ndarray) -> np.ndarray | None:
    """At raw pixels (rows, cols): the weight of the corner's PSF against the axis's in the camera
    stage's field-dependent blur (:func:`synth.camera.optics.field_blur_weight`, which depends on
    ``blur_field_growth`` alone, not on the blur it scales); None where the blur is uniform."""
    base = ctx.cfg.camera.optics
    if base.blur_field_growth == 0:
        return None
    w = field_blur_weight(ctx.camera, base.model_copy(update={"blur_sigma_px": 1.0}))
    return None if w is None else np.asarray(w, np.float64)[np.asarray(rows, int), np.asarray(cols, int)]


def site_spread(ctx: FitContext, s: np.ndarray, angle_rad: float, weights: np.ndarray | None,
                lens: tuple[float, float, float], z_m: float, channel_weights: np.ndarray) -> np.ndarray:
    """The simulator's edge spread at the sites (signed distances ``s``): that of the axis kernel,
    blended per site towards the corner kernel's by the field weights (as the camera stage blends
    the two blurred images)."""
    spread = edge_spread(s, lens_kernel(ctx, *lens, z_m, channel_weights), angle_rad)
    if weights is None or lens[0] <= 0:
        return spread
    corner = edge_spread(s, lens_kernel(ctx, *lens, z_m, channel_weights, corner=True), angle_rad)
    return spread + weights * (corner - spread)


#: step (px) of the central difference that gives the edge spread's slope (the edge's position refinement)
SLOPE_STEP_PX = 0.02


def _spread_and_slope(ctx: FitContext, s: np.ndarray, angle_rad: float, weights: np.ndarray | None,
                      lens: tuple[float, float, float], z_m: float, channel_weights: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray]:
    """:func:`site_spread` at ``s`` and its derivative along ``s`` (central difference)."""
    h = SLOPE_STEP_PX
    both = site_spread(ctx, np.concatenate([s, s + h, s - h]), angle_rad,
                       None if weights is None else np.tile(weights, 3), lens, z_m, channel_weights)
    n = s.size
    return both[:n], (both[n:2 * n] - both[2 * n:]) / (2.0 * h)


def edge_spread(s: np.ndarray, kernel: np.ndarray, angle_rad: float) -> np.ndarray:
    """Σ_mn k[m, n] L(s − m cos a − n sin a): the light fraction of pixels at distances s (1 or 0
    beyond the kernel's reach, where it is exactly that)."""
    s = np.asarray(s, dtype=np.float64)
    r = kernel.shape[0] // 2
    m = np.arange(-r, r + 1, dtype=np.float64)
    # kernel[row=n (v), col=m (u)]
    shift = (m[None, :] * math.cos(angle_rad) + m[:, None] * math.sin(angle_rad)).ravel()
    w = kernel.ravel()
    keep = w > 0
    reach = float(np.abs(shift[keep]).max()) + 1.0 if keep.any() else 1.0
    out = (s < 0).astype(np.float64)
    near = np.abs(s) < reach
    out[near] = light_fraction(s[near][:, None] - shift[None, keep], angle_rad) @ w[keep]
    return out


def _green_sites(shape: tuple[int, int], pattern: str, roi: tuple[slice, slice]) -> tuple[np.ndarray, np.ndarray]:
    """Row and column indices of the green sites inside a ROI."""
    offs = bayer_planes(np.zeros(1), pattern)["G"]
    rows, cols = [], []
    for dy, dx in offs:
        v, u = np.mgrid[roi[0].start + dy:roi[0].stop:2, roi[1].start + dx:roi[1].stop:2]
        rows.append(v.ravel())
        cols.append(u.ravel())
    return np.concatenate(rows), np.concatenate(cols)


def _channel_weights(ctx: FitContext, results) -> np.ndarray:
    """The share of each channel's light in a green site: crosstalk row G times the channels'
    signal under white (the fitted crosstalk when there is one, else the config's)."""
    from synth.camera.sensor import crosstalk_matrix
    from synth.fit.crosstalk import spectral_shares

    if "crosstalk" in results and results["crosstalk"].fitted:
        m = np.asarray(results["crosstalk"].value("camera.sensor.crosstalk_matrix"))
        e = np.asarray(results["crosstalk"].model["shares"]) @ np.asarray(results["crosstalk"].model["alpha"])
    else:
        m = crosstalk_matrix(ctx.cfg.camera.sensor)
        e = spectral_shares(ctx.cfg) @ np.asarray(ctx.cfg.rig.projector.power_w)
    w = m[1] * e
    return w / w.sum()


def lens_statistics(cs: CaptureSet, ctx: FitContext, results) -> dict[str, Any]:
    spec = cs.spec
    caps = cs.of_kind("edge")
    by_z: dict[float, list] = {}
    for c in caps:
        if c.z_m is None:
            raise ConfigError(f"capture {c.name}: an edge frame needs its distance z_m")
        by_z.setdefault(float(c.z_m), []).append(c)
    if len(by_z) < 4:
        raise ConfigError(f"the camera lens fit needs the slanted edge at >= 4 depths, got {len(by_z)} "
                          f"({', '.join(f'{z:g} m' for z in sorted(by_z))})")
    shape = (spec.height_px, spec.width_px)
    half = max(8, int(round(ROI_FRACTION * spec.width_px)))
    roi = plane_roi(shape, half_px=half)
    rows, cols = _green_sites(shape, spec.bayer_pattern, roi)
    sat = results["sensor"].statistics.get("saturation")
    top = (sat["plateau_dn"] if sat else spec.full_scale_dn) - 0.5
    depths = []
    for z, group in sorted(by_z.items()):
        frames = [cs.frame(c) for c in group]
        if max(float(f[roi].max()) for f in frames) >= top:
            raise ConfigError(f"capture {group[0].name}: the edge is saturated at {z:g} m; lower its exposure")
        t = cs.exposure(group[0])
        img = np.mean(frames, axis=0) - dark_offset(results, t)
        y = img[rows, cols]
        hi, lo = np.percentile(y, 95), np.percentile(y, 5)
        if hi - lo < 20.0 * np.sqrt(max(hi, 1.0) * 0.1):
            raise ConfigError(f"capture {group[0].name}: no edge in the centre of the frame at {z:g} m (light "
                              f"{hi:.0f} DN, dark {lo:.0f} DN)")
        a0 = math.radians(group[0].edge_angle_deg if group[0].edge_angle_deg is not None else 5.0)
        depths.append({"z_m": z, "rows": rows.tolist(), "cols": cols.tolist(), "y": y.tolist(), "angle0": a0,
                       "frames": len(group), "names": [c.name for c in group]})
    return {"depths": depths, "centre": [(spec.width_px - 1) / 2.0, (spec.height_px - 1) / 2.0]}


def _erf_edge(u: np.ndarray, v: np.ndarray, y: np.ndarray, centre, a0: float, levels: bool = False):
    """(tilt, position) of an erf edge fitted to the sites (and its light and dark levels)."""
    hi, lo = np.percentile(y, 95), np.percentile(y, 5)

    def model(p):
        a, rho, w, light, dark = p
        s = (u - centre[0]) * np.cos(a) + (v - centre[1]) * np.sin(a) - rho
        return dark + (light - dark) * 0.5 * special.erfc(s / (math.sqrt(2) * abs(w) + 1e-9))

    r = optimize.least_squares(lambda p: (model(p) - y) / np.sqrt(np.maximum(y, 1.0)), [a0, 0.0, 0.8, hi, lo])
    if levels:
        return float(r.x[0]), float(r.x[1]), float(r.x[3]), float(r.x[4])
    return float(r.x[0]), float(r.x[1])


def _sites(d: dict[str, Any], centre) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return np.asarray(d["cols"], np.float64), np.asarray(d["rows"], np.float64), np.asarray(d["y"], np.float64)


def _depth_residual(s: np.ndarray, u: np.ndarray, v: np.ndarray, y: np.ndarray, wts: np.ndarray,
                    spread: np.ndarray, slope: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Weighted residual of the best light/dark levels with a linear gradient on each side and,
    given the spread's ``slope`` along s, the best small shift of the edge: ``c · slope`` with
    ``c = −δ (light − dark)`` is the first order of moving the edge by δ. The erf fit's position
    is biased by the illumination's gradient across the edge (0.015 px at 0.4 m under the
    default cos² projector fall-off, which biased the fitted focus 1.3 % without noise)."""
    du, dv = u - u.mean(), v - v.mean()
    cols = [spread, 1 - spread, spread * du, spread * dv, (1 - spread) * du, (1 - spread) * dv]
    if slope is not None:
        cols.append(slope)
    a = np.column_stack(cols)
    aw = a * wts[:, None]
    # the normal equations of six or seven unknowns (lstsq's SVD costs ten times more here)
    coef = np.linalg.solve(aw.T @ aw + 1e-12 * np.eye(a.shape[1]), aw.T @ (y * wts))
    return (a @ coef - y) * wts, coef


def lens_fit(st: dict[str, Any], ctx: FitContext, results) -> BlockResult:
    centre = st["centre"]
    cw = _channel_weights(ctx, results)
    base = ctx.cfg.camera.optics
    has_defocus = base.thin_lens and base.defocus == "depth"
    data = []
    for d in st["depths"]:
        u, v, y = _sites(d, centre)
        a, rho = _erf_edge(u, v, y, centre, d["angle0"])
        s = (u - centre[0]) * math.cos(a) + (v - centre[1]) * math.sin(a) - rho
        wts = 1.0 / np.sqrt(np.maximum(y, 1.0))
        data.append((d["z_m"], a, rho, s, u, v, y, wts, field_weights(ctx, d["rows"], d["cols"])))

    def residuals(p: np.ndarray) -> np.ndarray:
        lens = (max(float(p[0]), 0.0), float(p[1]), float(p[2]))
        out = []
        for z, a, _rho, s, u, v, y, wts, fw in data:
            out.append(_depth_residual(s, u, v, y, wts, *_spread_and_slope(ctx, s, a, fw, lens, z, cw))[0])
        return np.concatenate(out)

    f_mm = ctx.camera.focal_length_mm
    # coarse grid over focus and f-number (the V of the blur against 1/z has two sides), then refine
    best = None
    if has_defocus:
        for focus in np.geomspace(0.35, 4.0, 11):
            for n in (1.4, 2.0, 2.8, 4.0, 5.6, 8.0, 11.0):
                n = math.exp(round(math.log(n) / math.log1p(AIRY_STEP)) * math.log1p(AIRY_STEP))  # on a node
                if focus <= 2.2 * f_mm * 1e-3:
                    continue
                c = float(np.sum(residuals(np.array([0.5, n, focus])) ** 2))
                if best is None or c < best[0]:
                    best = (c, n, focus)
        x0 = np.array([0.5, best[1], best[2]])
        lo, hi = [0.0, 0.7, 2.2 * f_mm * 1e-3], [20.0, 64.0, 1000.0]
    else:
        x0 = np.array([0.5, base.f_number, base.focus_distance_m])
        lo, hi = [0.0, base.f_number * 0.999, base.focus_distance_m * 0.999], [20.0, base.f_number * 1.001,
                                                                                base.focus_distance_m * 1.001]
    fits = []
    for s0 in (0.3, 0.8):
        x0[0] = s0
        fits.append(optimize.least_squares(residuals, x0, bounds=(lo, hi), diff_step=2e-3, x_scale=[0.3, 0.5, 0.2]))
    r = min(fits, key=lambda q: q.cost)
    dof = max(1, r.fun.size - 3 - 7 * len(data))
    chi2 = float(2 * r.cost / dof)
    jac = r.jac
    with np.errstate(all="ignore"):
        try:
            cov = np.linalg.pinv(jac.T @ jac) * max(chi2, 1.0)
            sig = np.sqrt(np.maximum(np.diag(cov), 0.0))
        except np.linalg.LinAlgError:
            sig = np.full(3, np.inf)
    inert = np.linalg.norm(jac, axis=0) < 1e-6 * max(1.0, float(np.linalg.norm(jac)))
    sigma_px, n_fit, focus_fit = (float(x) for x in r.x)
    resid_rms = float(np.sqrt(np.mean(r.fun**2)))
    est: list[Estimate] = []
    names = [("camera.optics.blur_sigma_px", sigma_px, "native px"), ("camera.optics.f_number", n_fit, ""),
             ("camera.optics.focus_distance_m", focus_fit, "m")]
    for i, (key, val, unit) in enumerate(names):
        rel = sig[i] / abs(val) if val else np.inf
        if i > 0 and not has_defocus:
            est.append(not_fitted(key, "camera.optics has no depth defocus (model pinhole or defocus none/render): "
                                  "the edges do not see the focus", unit))
        elif inert[i] or not np.isfinite(rel) or rel > MAX_REL_UNCERTAINTY:
            why = {0: "the blur kernel stays below the render pixel at every depth (the blur changes no edge by "
                      "more than the noise)",
                   1: "the circle of confusion stays below one pixel at most depths",
                   2: "the circle of confusion stays below one pixel at most depths"}[i]
            est.append(Estimate(key, val, float(sig[i]), resid_rms, unit, fitted=False,
                                reason=f"not identifiable from these edges ({why}; 1-sigma {100 * rel:.0f} %)"))
        else:
            est.append(Estimate(key, val, float(sig[i]), resid_rms, unit, overlay={key: round(val, 6)},
                                note="fit of the simulator's edge spread to every depth's green sites; residual: "
                                     "RMS of the noise-normalised site residuals"))
    # the edge spread and e-SFR per depth, measured and modelled
    per_depth = []
    for z, a, rho, s, u, v, y, wts, fw in data:
        spread, slope = _spread_and_slope(ctx, s, a, fw, (sigma_px, n_fit, focus_fit), z, cw)
        _, coef = _depth_residual(s, u, v, y, wts, spread, slope)
        # the edge where the fit puts it (the erf's position refined by the shift)
        shift = -coef[6] / max(coef[0] - coef[1], 1e-9)
        s = s - shift
        rho = rho + shift
        spread = site_spread(ctx, s, a, fw, (sigma_px, n_fit, focus_fit), z, cw)
        du, dv = u - u.mean(), v - v.mean()
        light = coef[0] + coef[2] * du + coef[3] * dv
        dark = coef[1] + coef[4] * du + coef[5] * dv
        norm = (y - dark) / np.maximum(light - dark, 1e-9)
        bins, esf = binned_esf(s, norm)
        _, esf_model = binned_esf(s, spread)
        f, mtf = esfr(esf)
        _, mtf_model = esfr(esf_model)
        coc = (f_mm * ctx.camera.fx_px * 1e-3 / n_fit) * abs(1.0 / z - 1.0 / focus_fit) if has_defocus else 0.0
        per_depth.append({"z_m": z, "angle_deg": math.degrees(a), "edge_px": rho, "bins_px": bins.tolist(),
                          "esf": esf.tolist(), "esf_model": esf_model.tolist(), "freq_cy_px": f.tolist(),
                          "mtf": mtf.tolist(), "mtf_model": mtf_model.tolist(), "mtf50": mtf50(f, mtf),
                          "mtf50_model": mtf50(f, mtf_model), "coc_px": coc})
    model = {"per_depth": per_depth, "channel_weights": cw.tolist(), "chi2_per_dof": chi2}
    return BlockResult("lens", est, lens_summary(st), model)


def lens_summary(st: dict[str, Any]) -> dict[str, Any]:
    """Per depth, the edge spread (ISO 12233 binning) normalised by an erf edge's light and dark
    levels, its e-SFR and MTF50: model-free, for the report and the closure."""
    if "per_depth" in st:
        return st
    centre = st["centre"]
    out = []
    for d in st["depths"]:
        u, v, y = _sites(d, centre)
        a, rho, light, dark = _erf_edge(u, v, y, centre, d["angle0"], levels=True)
        s = (u - centre[0]) * math.cos(a) + (v - centre[1]) * math.sin(a) - rho
        bins, esf = binned_esf(s, (y - dark) / max(light - dark, 1e-9))
        f, mtf = esfr(esf)
        out.append({"z_m": d["z_m"], "bins_px": bins.tolist(), "esf": esf.tolist(), "freq_cy_px": f.tolist(),
                    "mtf": mtf.tolist(), "mtf50": mtf50(f, mtf)})
    return {"per_depth": out}


def binned_esf(s: np.ndarray, y: np.ndarray, half_px: float = 4.0) -> tuple[np.ndarray, np.ndarray]:
    """The edge spread function: sites binned at ``ESF_BIN_PX`` along the edge normal within
    ``half_px`` of it (bin centres, means; empty bins interpolated)."""
    edges = np.arange(-half_px, half_px + 1e-9, ESF_BIN_PX)
    idx = np.digitize(s, edges) - 1
    ok = (idx >= 0) & (idx < edges.size - 1)
    cnt = np.bincount(idx[ok], minlength=edges.size - 1)
    tot = np.bincount(idx[ok], weights=y[ok], minlength=edges.size - 1)
    centres = 0.5 * (edges[:-1] + edges[1:])
    have = cnt > 0
    esf = np.interp(centres, centres[have], tot[have] / cnt[have])
    return centres, esf


def esfr(esf: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """ISO 12233 e-SFR of a binned ESF: derivative, Hamming window, |FFT| normalised at 0, with
    the discrete derivative's sinc corrected; frequencies in cycles per pixel up to 1."""
    lsf = -np.gradient(esf)
    lsf = lsf * np.hamming(lsf.size)
    spec = np.abs(np.fft.rfft(lsf, n=4 * lsf.size))
    freq = np.fft.rfftfreq(4 * lsf.size, d=ESF_BIN_PX)
    mtf = spec / spec[0]
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = np.where(freq > 0, np.sinc(2 * freq * ESF_BIN_PX), 1.0)  # central difference over 2 bins
    mtf = mtf / np.maximum(np.abs(corr), 1e-3)
    keep = freq <= 1.0
    return freq[keep], mtf[keep]


def mtf50(f: np.ndarray, mtf: np.ndarray) -> float | None:
    below = np.nonzero(mtf < 0.5)[0]
    if not below.size or below[0] == 0:
        return None
    i = below[0]
    return float(f[i - 1] + (0.5 - mtf[i - 1]) * (f[i] - f[i - 1]) / (mtf[i] - mtf[i - 1]))


def lens_compare(a: dict[str, Any], b: dict[str, Any]) -> dict[str, Any]:
    out = {}
    bz = {d["z_m"]: d for d in b["per_depth"]}
    rms = []
    for d in a["per_depth"]:
        e = bz.get(d["z_m"])
        if e is None:
            continue
        r = float(np.sqrt(np.mean((np.asarray(d["esf"]) - np.asarray(e["esf"])) ** 2)))
        out[f"esf_rms_{d['z_m']:g}m"] = r
        rms.append(r)
    out["esf_rms_max"] = max(rms) if rms else None
    return out


FIT_BLOCKS.add("lens", FitBlock(
    "lens", ("edge",), ("sensor",), lens_statistics, lens_fit, lens_compare, lens_summary,
    keys=("camera.optics.blur_sigma_px", "camera.optics.f_number", "camera.optics.focus_distance_m"),
    doc="camera blur, focus distance and f-number from the slanted edge against depth"))
