"""The projector in Mitsuba: the spectral pattern texture (with the lens's per-primary slide
warps) and the thin-lens projector emitter.

* :class:`SpectralPatternTexture` (``synth_spectral_pattern``) returns ``p_k(uv)·c_k(λ)`` for the
  active primary k: a nearest lookup of the emitted-light image (``drive_to_emission`` of the
  pattern) and per-primary spectral coefficients (see :mod:`synth.render.compile`). With a lens
  that warps the slide (lateral colour, radial distortion: :class:`synth.rig.projector.
  ProjectorOpticsConfig`), the light leaving towards the direction of ``uv`` comes, for primary k,
  from the slide point ``D⁻¹(x / (1 + m_k))`` (x the normalised direction, D the radial distortion
  ``1 + k1 r² + k2 r⁴``, inverted by fixed-point iteration), looked up per primary.
* :class:`ThinLensProjector` (``synth_thinlens_projector``): Mitsuba's ``projector`` emitter with
  a finite aperture. For a shading point p it samples a point a on the lens (a disc of radius
  ``f / (2N)``, uniform) and returns the light of the slide point conjugate to p through a: the
  point where the line a -> p crosses the focus plane, projected through the lens centre. Averaged
  over the aperture, a point at distance z receives the pattern averaged over the circle of
  confusion ``2 R fx |1/z - 1/S|`` (projector pixels), which is the thin-lens defocus, with the
  same irradiance normalisation as ``projector`` (π T / z² on a fronto-parallel plane). Each sample
  is a point light at a (delta position), so, like the pinhole projector, it lights diffuse
  surfaces only directly (no caustics through mirrors; see the README).
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from synth.render.backend import mitsuba

__all__ = ["pattern_texture_class", "thinlens_projector_class", "slide_warps", "defocus_stack"]

#: fixed-point iterations that invert the projector lens's radial distortion (converges
#: quadratically-ish for |k1 r²| < 0.1; 10 iterations reach float precision)
_UNDISTORT_ITERATIONS = 10


def slide_warps(optics, width_px: int, height_px: int, fov_x_deg: float) -> tuple | None:
    """Per primary, the warp parameters ``(1/(1+m_k), k1, k2)`` of the texture lookup, plus the
    projector's focal length in pixels; None when the lens warps nothing."""
    if optics is None or not optics.warps_slide:
        return None
    fx = 0.5 * width_px / math.tan(math.radians(fov_x_deg) / 2.0)
    k1, k2 = (float(x) for x in optics.distortion)
    return tuple((1.0 / (1.0 + m * 1e-6), k1, k2) for m in optics.lateral_ca_ppm), fx


_STACKS: dict[tuple, np.ndarray] = {}


def defocus_stack(image: np.ndarray, step_px: float, n_levels: int) -> np.ndarray:
    """[L, H, W, 3]: the projector image blurred by discs of radius ``l * step_px`` (level 0 the
    image itself), each the pixel-integrated uniform disc of :func:`synth.rig.lens.disc_kernel`
    (cached per image and levels: the same pattern serves every sample)."""
    import hashlib

    import cv2

    from synth.rig.lens import disc_kernel

    key = (hashlib.sha1(np.ascontiguousarray(image).tobytes()).hexdigest(), image.shape, float(step_px), int(n_levels))
    stack = _STACKS.get(key)
    if stack is None:
        img = np.ascontiguousarray(image, dtype=np.float32)
        stack = np.stack([img] + [cv2.filter2D(img, -1, disc_kernel(2.0 * level * step_px), borderType=cv2.BORDER_REPLICATE)
                                  for level in range(1, n_levels)])
        stack.setflags(write=False)
        _STACKS.clear()  # one pattern per process in practice; keep memory bounded
        _STACKS[key] = stack
    return stack


@lru_cache(maxsize=None)
def pattern_texture_class():
    """The spectral pattern texture, defined once the Mitsuba variant is set."""
    mi = mitsuba()
    import drjit as dr

    class SpectralPatternTexture(mi.Texture):
        """``p_k(uv)·c_k(λ)`` for the active primary ``k`` (:meth:`set_primary`), or
        ``Σ_k p_k(uv)·c_k(λ)`` when none is set: nearest lookup of a [H, W, 3] pattern and
        per-primary spectra ``c_k`` on a regular wavelength grid (linear interpolation, 0
        outside). The JIT traces ``eval`` at render time, so switching the primary between
        renders switches the kernel."""

        def __init__(self, props):
            mi.Texture.__init__(self, props)
            self._primary: int | None = None
            self._warps = None
            self._defocus: tuple[float, int] | None = None

        def set_primary(self, k: int | None) -> None:
            self._primary = k

        def configure(self, pattern: np.ndarray, wl0_nm: float, step_nm: float, coeffs: np.ndarray, warps=None,
                      filter_mode: str = "nearest"):
            h, w, _ = pattern.shape
            self._res = (w, h)
            self.pattern_image = pattern
            self._tex = mi.Texture2f(
                mi.TensorXf(np.ascontiguousarray(pattern, dtype=np.float32)),
                filter_mode={"nearest": dr.FilterMode.Nearest, "bilinear": dr.FilterMode.Linear,
                             "box": dr.FilterMode.Nearest}[filter_mode],
                wrap_mode=dr.WrapMode.Clamp,
            )
            self._box_half_px = None
            self._levels = None
            if getattr(self, "_defocus", None) is not None:  # a new slide: its defocus stack too
                self.configure_defocus(*self._defocus)
            self._wl0, self._step, self._n = float(wl0_nm), float(step_nm), coeffs.shape[0]
            self._coeffs = [mi.Float(np.ascontiguousarray(coeffs[:, k], dtype=np.float32)) for k in range(3)]
            self._warps = warps

        def configure_defocus(self, step_px: float, n_levels: int) -> None:
            """The pattern blurred by the circle of confusion: :func:`defocus_stack` [L, H, W, 3],
            level l the disc of radius ``l * step_px`` projector pixels (level 0 sharp), stacked
            into one texture; :meth:`eval_defocused` blends the two levels around a radius. Kept
            across :meth:`configure`: a new slide gets its own stack."""
            self._defocus = (float(step_px), int(n_levels))
            levels = defocus_stack(self.pattern_image, float(step_px), int(n_levels))
            n, h, w, _ = levels.shape
            self._levels = (mi.Texture2f(mi.TensorXf(np.ascontiguousarray(levels.reshape(n * h, w, 3), dtype=np.float32)),
                                         filter_mode=dr.FilterMode.Nearest, wrap_mode=dr.WrapMode.Clamp),
                            int(n), float(step_px))

        def set_box(self, half_width_px: float | None) -> None:
            """The half width (projector pixels, <= 0.5) of the exact box pre-filter of the lookup
            (None: a point lookup). Set per render, like the primary."""
            self._box_half_px = None if half_width_px is None else float(min(max(half_width_px, 1e-4), 0.5))

        def _lookup(self, uv, active, level=None):
            """The pattern at ``uv`` (3 channels): a point lookup, or with :meth:`set_box` the exact
            average of the piecewise-constant pixels over the box of that half width around it
            (at most 2 x 2 pixels, weighted by their overlap). ``level`` (a Float per lane):
            the same in that level of the defocus stack."""
            tex = self._tex
            if level is not None:
                tex, n_levels, _ = self._levels

                def at(p):  # the level's rows of the stacked texture
                    return mi.Point2f(p.x, (level + dr.clip(p.y, 0.0, 1.0 - 1e-7)) / n_levels)
            else:
                def at(p):
                    return p
            if self._box_half_px is None:
                return tex.eval(at(uv), active)
            w, h = self._res
            hw = self._box_half_px
            out = [mi.Float(0.0), mi.Float(0.0), mi.Float(0.0)]
            axes = []
            for coord, n in ((uv.x, w), (uv.y, h)):
                x = coord * n - 0.5  # pixel j covers [j - 1/2, j + 1/2]
                j0 = dr.floor(x - hw + 0.5)
                w0 = dr.clip((j0 + 0.5 - (x - hw)) / (2.0 * hw), 0.0, 1.0)
                axes.append(((j0 + 0.5) / n, w0, (j0 + 1.5) / n, 1.0 - w0))
            (ux0, wx0, ux1, wx1), (vy0, wy0, vy1, wy1) = axes
            for uu, wu in ((ux0, wx0), (ux1, wx1)):
                for vv, wv in ((vy0, wy0), (vy1, wy1)):
                    v = tex.eval(at(mi.Point2f(uu, vv)), active)
                    for c in range(3):
                        out[c] = dr.fma(wu * wv, v[c], out[c])
            return out

        def _coeff(self, k, wl, active):
            x = (wl - self._wl0) / self._step
            i = dr.clip(mi.Int32(dr.floor(x)), 0, self._n - 2)
            t = x - mi.Float(i)
            inside = active & (x >= 0) & (x <= self._n - 1)
            a = dr.gather(mi.Float, self._coeffs[k], mi.UInt32(i), inside)
            b = dr.gather(mi.Float, self._coeffs[k], mi.UInt32(i + 1), inside)
            return dr.select(inside, dr.fma(t, b - a, a), 0.0)

        def _slide_uv(self, uv, k):
            """The slide position whose light primary k sends towards ``uv``'s direction."""
            (inv_mag, k1, k2), fx = self._warps[0][k], self._warps[1]
            w, h = self._res
            yx = (uv.x * w - 0.5 * w) / fx * inv_mag
            yy = (uv.y * h - 0.5 * h) / fx * inv_mag
            sx, sy = yx, yy
            if k1 != 0.0 or k2 != 0.0:
                for _ in range(_UNDISTORT_ITERATIONS):
                    r2 = sx * sx + sy * sy
                    d = 1.0 + r2 * (k1 + k2 * r2)
                    sx, sy = yx / d, yy / d
            return mi.Point2f((sx * fx + 0.5 * w) / w, (sy * fx + 0.5 * h) / h)

        def _blurred(self, uv, active, radius):
            """The pattern at ``uv`` blurred by a circle of confusion of ``radius`` projector px:
            the two stack levels around it, blended linearly."""
            if radius is None:
                return self._lookup(uv, active)
            _, n_levels, step = self._levels
            x = dr.clip(radius / step, 0.0, n_levels - 1.0)
            l0 = dr.minimum(dr.floor(x), n_levels - 2.0)
            t = x - l0
            a, b = self._lookup(uv, active, l0), self._lookup(uv, active, l0 + 1.0)
            return [dr.fma(t, b[c] - a[c], a[c]) for c in range(3)]

        def _drive(self, si, active, ks, radius=None):
            """The pattern value p_k of each primary k in ``ks`` at ``si.uv`` (per-primary warps;
            blurred by a circle of confusion of ``radius`` projector pixels when given)."""
            if self._warps is None:
                p = self._blurred(si.uv, active, radius)
                return {k: p[k] for k in ks}
            out = {}
            for k in ks:
                uv = self._slide_uv(si.uv, k)
                on = active & (uv.x >= 0) & (uv.x <= 1) & (uv.y >= 0) & (uv.y <= 1)
                out[k] = dr.select(on, self._blurred(uv, on, radius)[k], 0.0)
            return out

        def eval_defocused(self, si, radius, active=True):
            """:meth:`eval` of the pattern blurred by a circle of confusion of ``radius`` projector
            pixels (a Float per lane), from the stack of :meth:`configure_defocus`."""
            return self._spectrum(si, active, radius)

        def eval(self, si, active=True):
            return self._spectrum(si, active, None)

        def _spectrum(self, si, active, radius):
            ks = range(3) if self._primary is None else (self._primary,)
            p = self._drive(si, active, ks, radius)
            out = mi.UnpolarizedSpectrum(0.0)
            for j in range(len(out)):
                wl = si.wavelengths[j]
                acc = mi.Float(0.0)
                for k in ks:
                    acc = dr.fma(p[k], self._coeff(k, wl, active), acc)
                out[j] = acc
            return out

        def eval_1(self, si, active=True):
            p = self._drive(si, active, range(3))
            return (p[0] + p[1] + p[2]) / 3.0

        def mean(self):
            return 1.0

        def resolution(self):
            return mi.ScalarVector2i(*self._res)

        def is_spatially_varying(self):
            return True

        def to_string(self):
            return f"SpectralPatternTexture[{self._res[0]}x{self._res[1]}]"

    mi.register_texture("synth_spectral_pattern", lambda props: SpectralPatternTexture(props))
    return SpectralPatternTexture


@lru_cache(maxsize=None)
def thinlens_projector_class():
    """The thin-lens projector emitter, defined once the Mitsuba variant is set."""
    mi = mitsuba()
    import drjit as dr

    class ThinLensProjector(mi.Emitter):
        """A projector with a thin lens (see the module docstring). Properties: ``irradiance``
        (the texture), ``fov`` (horizontal, degrees, as ``projector``), ``to_world``,
        ``aperture_radius`` (m), ``focus_distance`` (m), ``scale``."""

        def __init__(self, props):
            mi.Emitter.__init__(self, props)
            self.m_flags = mi.EmitterFlags.DeltaPosition
            self._texture = props["irradiance"]
            self._fov = float(props["fov"])
            m = np.array(props["to_world"].matrix, dtype=np.float64)
            self._to_world = mi.Transform4f(m.tolist())
            self._from_world = mi.Transform4f(np.linalg.inv(m).tolist())
            self._axis = mi.Vector3f(*(m[:3, :3] @ np.array([0.0, 0.0, 1.0])).tolist())
            self._radius = float(props["aperture_radius"])
            self._focus = float(props["focus_distance"])
            self._scale = float(props["scale"]) if "scale" in props else 1.0
            self._method = str(props["defocus"]) if "defocus" in props else "aperture"
            w, h = self._texture.resolution()
            self._fx = 0.5 * w / math.tan(math.radians(self._fov) / 2.0)
            self._centre = mi.Point3f(*(m[:3, 3]).tolist())
            self._camera_to_sample = mi.perspective_projection(
                mi.ScalarVector2i(w, h), mi.ScalarVector2i(w, h), mi.ScalarVector2i(0, 0), self._fov, 1e-4, 1e4)

        def sample_direction(self, it, sample, active=True):
            if self._method == "prefiltered":
                return self._sample_prefiltered(it, active)
            return self._sample_aperture(it, sample, active)

        def _sample_prefiltered(self, it, active):
            """The lens centre as a point light whose pattern is blurred by the circle of
            confusion at the point's distance (deterministic: no aperture noise)."""
            p = self._from_world @ it.p
            uvw = self._camera_to_sample @ p
            uv = mi.Point2f(uvw.x, uvw.y)
            on = active & (p.z > 0) & (uv.x >= 0) & (uv.x <= 1) & (uv.y >= 0) & (uv.y <= 1)
            radius = self._radius * self._fx * dr.abs(1.0 / p.z - 1.0 / self._focus)
            query = dr.zeros(mi.SurfaceInteraction3f)
            query.wavelengths = it.wavelengths
            query.uv = uv
            spec = self._texture.eval_defocused(query, radius, on)
            return self._record(it, self._centre, uv, p, on, spec)

        def _record(self, it, origin, uv, p, on, spec):
            ds = dr.zeros(mi.DirectionSample3f)
            ds.p = origin
            ds.n = self._axis
            ds.uv = uv
            ds.time = it.time
            ds.pdf = dr.select(on, 1.0, 0.0)
            ds.delta = mi.Bool(True)
            d = ds.p - it.p
            dist = dr.norm(d)
            ds.d = d / dist
            ds.dist = dist
            weight = dr.pi * self._scale / (dr.square(p.z) * -dr.dot(ds.n, ds.d))
            return ds, dr.select(on, spec * weight, 0.0)

        def _sample_aperture(self, it, sample, active):
            p = self._from_world @ it.p
            disk = mi.warp.square_to_uniform_disk_concentric(sample) * self._radius
            a = mi.Point3f(disk.x, disk.y, 0.0)
            # the point of the focus plane on the line a -> p, imaged through the lens centre
            q = a + (p - a) * (self._focus / p.z)
            uvw = self._camera_to_sample @ q
            uv = mi.Point2f(uvw.x, uvw.y)
            on = active & (p.z > 0) & (uv.x >= 0) & (uv.x <= 1) & (uv.y >= 0) & (uv.y <= 1)
            query = dr.zeros(mi.SurfaceInteraction3f)
            query.wavelengths = it.wavelengths
            query.uv = uv
            spec = self._texture.eval(query, on)
            return self._record(it, self._to_world @ a, uv, p, on, spec)

        def pdf_direction(self, it, ds, active=True):
            return mi.Float(0.0)

        def eval(self, si, active=True):
            return mi.Spectrum(0.0)

        def bbox(self):
            return mi.ScalarBoundingBox3f()

        def to_string(self):
            return (f"ThinLensProjector[fov={self._fov:.4g} deg, aperture_radius={self._radius:.4g} m, "
                    f"focus_distance={self._focus:.4g} m]")

    mi.register_emitter("synth_thinlens_projector", lambda props: ThinLensProjector(props))
    return ThinLensProjector
