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

__all__ = ["pattern_texture_class", "thinlens_projector_class", "slide_warps"]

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

        def set_primary(self, k: int | None) -> None:
            self._primary = k

        def configure(self, pattern: np.ndarray, wl0_nm: float, step_nm: float, coeffs: np.ndarray, warps=None):
            h, w, _ = pattern.shape
            self._res = (w, h)
            self._tex = mi.Texture2f(
                mi.TensorXf(np.ascontiguousarray(pattern, dtype=np.float32)),
                filter_mode=dr.FilterMode.Nearest,
                wrap_mode=dr.WrapMode.Clamp,
            )
            self._wl0, self._step, self._n = float(wl0_nm), float(step_nm), coeffs.shape[0]
            self._coeffs = [mi.Float(np.ascontiguousarray(coeffs[:, k], dtype=np.float32)) for k in range(3)]
            self._warps = warps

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

        def _drive(self, si, active, ks):
            """The pattern value p_k of each primary k in ``ks`` at ``si.uv`` (per-primary warps)."""
            if self._warps is None:
                p = self._tex.eval(si.uv, active)
                return {k: p[k] for k in ks}
            out = {}
            for k in ks:
                uv = self._slide_uv(si.uv, k)
                on = active & (uv.x >= 0) & (uv.x <= 1) & (uv.y >= 0) & (uv.y <= 1)
                out[k] = dr.select(on, self._tex.eval(uv, on)[k], 0.0)
            return out

        def eval(self, si, active=True):
            ks = range(3) if self._primary is None else (self._primary,)
            p = self._drive(si, active, ks)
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
            w, h = self._texture.resolution()
            self._camera_to_sample = mi.perspective_projection(
                mi.ScalarVector2i(w, h), mi.ScalarVector2i(w, h), mi.ScalarVector2i(0, 0), self._fov, 1e-4, 1e4)

        def sample_direction(self, it, sample, active=True):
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
            ds = dr.zeros(mi.DirectionSample3f)
            ds.p = self._to_world @ a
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
