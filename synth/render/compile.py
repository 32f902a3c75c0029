"""Compile plain-data scenes into Mitsuba 3 scene dictionaries (the one renderer backend).

:func:`compile_scene` is the only place that knows Mitsuba's plugin names. Its inputs are plain
data (:class:`~synth.scene.spec.SceneSpec`, :class:`~synth.rig.geometry.StereoRig`, the pattern array and
the spectral tables); its output is a dict for ``mi.load_dict``.

Radiometry (checked against closed forms in ``tests/test_render.py``):

* Rendering is linear in light, and each light pass is split further into renders whose
  emitted spectrum is folded into the film's band sensitivity, so that Mitsuba samples
  wavelengths where the light emits and a path's spectral weight is constant: the spectral
  estimate is then free of noise on neutral surfaces and only carries the (smooth) variation of
  the reflectances. Without this, the narrow LED lines make the per-sample estimate jump between
  primaries (0.2 rad of phase noise at 4 spp, measured).
* The projector is Mitsuba's ``projector`` emitter (the same pixel-to-direction mapping as
  ``perspective``) with a Python texture. Its pass is rendered per primary k (and, with the
  ``exact`` method, per camera channel c): the texture returns
  ``p_k(uv) · P_k · max(SPD_k) / (π · A_1m)`` on the primary's spectral support, and the film
  band is ``SPD_k(λ)/max(SPD_k)`` times ``QE_c(λ)·λ/λ_ref`` (``exact``: nine one-band renders;
  ``primary``: three three-band renders) or times ``Σ_c QE_c(λ)·λ/λ_ref`` (``factorised``), see
  :data:`PROJECTOR_SPECTRAL_METHODS`. The product is the physical
  ``Σ_k p_k P_k SPD_k(λ) / (π A_1m)``: ``p_k`` is the pattern (0..1), ``P_k`` the primary's
  radiant power (W), ``SPD_k`` its relative SPD (1/nm), ``A_1m`` the area of the projected image
  at 1 m. Mitsuba's projector turns a texture value T into the irradiance ``π·T`` on the plane
  z = 1 m, so a fully white pattern delivers ``Σ_k P_k`` watts over the image.
* The ambient light is a ``constant`` environment of spectral radiance
  ``L_560 · S_illum(λ)`` (W m⁻² sr⁻¹ nm⁻¹, ``S_illum`` normalised to 1 at 560 nm). Its pass is
  rendered once per camera channel c, with the band ``QE_c(λ) · λ/λ_ref · S_illum(λ)/max(S_illum)``
  and a flat environment of value ``L_560 · max(S_illum)``.
* Other ambient sources (:mod:`synth.scene.lights`: window, area, spot) keep that trick: they share the
  scene's ONE illuminant ``S_illum`` (folded into the same bands), and each emitter is flat,
  ``level_560 · max(S_illum)``, carrying only its spatial and angular distribution (Mitsuba
  ``rectangle`` shapes with an ``area`` emitter, which exist in the ambient scene only and lie
  outside the views; ``spot`` emitters). Two spectrally different ambient lights would need two
  passes: by design a scene has one ambient spectrum.
* Materials (:func:`material_dict`): ``diffuse``, ``roughplastic``, ``roughconductor`` and
  ``conductor`` (Mitsuba's measured complex IOR, ``material="Au"``...); a texture is a
  ``blendbsdf`` of the material with reflectance ρ_a and with ρ_b, weighted by a mono mask
  ``bitmap`` (raw, nearest, repeat) on the mesh's UVs: exact spectral mixing, no RGB upsampling.
* A film value is then ``∫ L(λ) QE_c(λ) λ/λ_ref dλ`` (W m⁻² sr⁻¹); ``× λ_ref/(h·c)`` turns it
  into the stored unit, QE-weighted photon radiance (photons s⁻¹ m⁻² sr⁻¹).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import Any, Literal

import numpy as np

from synth.render.backend import mitsuba
from synth.render.projector import pattern_texture_class, slide_warps, thinlens_projector_class
from synth.registry import Registry
from synth.rig.geometry import StereoRig
from synth.rig.lens import CameraOpticsConfig, aperture_radius_m

PLANCK_J_S = 6.62607015e-34
LIGHT_SPEED_M_S = 299792458.0
LAMBDA_REF_NM = 550.0
#: photons per joule at λ_ref: multiplies film values (W m^-2 sr^-1) into photons s^-1 m^-2 sr^-1
PHOTONS_PER_J_AT_REF = LAMBDA_REF_NM * 1e-9 / (PLANCK_J_S * LIGHT_SPEED_M_S)

LightPass = Literal["projector", "ambient"]
SMOOTH_KINDS = frozenset({"icosphere", "blob", "capsule", "torus", "sphere", "superquadric", "wire", "leaf", "plant"})


@dataclass(frozen=True)
class SpectralInputs:
    """Spectra the compiler needs, on one wavelength grid (nm)."""

    wavelength_nm: np.ndarray  # [N]
    camera_qe: np.ndarray  # [N, 3] R, G, B
    projector_spd: np.ndarray  # [N, 3] R, G, B primaries, each integrating to 1 (1/nm)


def _spectrum_dict(wavelength_nm: np.ndarray, values: np.ndarray) -> dict[str, Any]:
    """A Mitsuba spectrum: ``regular`` on a uniform grid (evaluated by index, not by a binary
    search: film bands are evaluated per band and per wavelength sample, and a 10-band
    ``specfilm`` renders 2x faster so), ``irregular`` otherwise; both interpolate linearly."""
    wl = np.asarray(wavelength_nm, dtype=np.float64)
    values_s = ", ".join(f"{max(float(v), 0.0):.9g}" for v in values)
    step = np.diff(wl)
    if wl.size >= 2 and np.allclose(step, step[0], rtol=0, atol=1e-9 * abs(step[0])):
        return {"type": "regular", "wavelength_min": float(wl[0]), "wavelength_max": float(wl[-1]), "values": values_s}
    return {
        "type": "irregular",
        "wavelengths": ", ".join(f"{w:.6g}" for w in wavelength_nm),
        "values": values_s,
    }


def cv_camera_to_world(centre_m: tuple[float, float, float]):
    """Mitsuba camera space is (x left, y up, z forward); the rig frame is OpenCV's (x right,
    y down, z forward): a 180° turn about z, then the translation to the camera centre."""
    mi = mitsuba()
    return mi.ScalarTransform4f().translate(list(centre_m)) @ mi.ScalarTransform4f().scale([-1.0, -1.0, 1.0])


SUPPORT_FRACTION = 1e-6  # a spectrum is "on" where it exceeds this fraction of its peak


def qe_bands(spectra: SpectralInputs) -> np.ndarray:
    """``QE_c(λ)·λ/λ_ref`` [N, 3]: photon-counting camera bands."""
    return spectra.camera_qe * (spectra.wavelength_nm / LAMBDA_REF_NM)[:, None]


def normalised_support(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(v / max v, [v > SUPPORT_FRACTION·max])`` of a non-negative spectrum [N]."""
    peak = float(np.max(values))
    if not peak > 0:
        raise ValueError("a light spectrum must be positive somewhere")
    return values / peak, values > SUPPORT_FRACTION * peak


@dataclass(frozen=True)
class RadianceRender:
    """One render of a light pass: its film band(s) (``[N]``, or ``[N, nb]`` for a film with
    ``nb`` bands), the projector primary it lights (None for the ambient pass) and how its
    output adds to the camera channels (R, G, B): ``[3]``, or ``[nb, 3]``."""

    band: np.ndarray
    primary: int | None
    to_camera_rgb: tuple | np.ndarray
    #: per film band, the projector primary whose light it carries (-1: none), when one render
    #: lights every primary (``primary`` None); None: all bands carry ``primary``'s light
    band_primaries: tuple[int, ...] | None = None

    def film_bands(self) -> np.ndarray:
        """``[N, nb]``."""
        b = np.asarray(self.band)
        return b[:, None] if b.ndim == 1 else b

    def to_camera(self) -> np.ndarray:
        """``[nb, 3]``."""
        return np.asarray(self.to_camera_rgb, dtype=np.float64).reshape(-1, 3)


def _band_integral(spectra: SpectralInputs, f: np.ndarray) -> float:
    return float(np.trapezoid(f, spectra.wavelength_nm))


#: How the projector pass is split into single-band renders (``render.projector_spectral``).
PROJECTOR_SPECTRAL_METHODS: Registry = Registry("projector spectral method")


@PROJECTOR_SPECTRAL_METHODS.register("exact")
def _projector_exact(spectra: SpectralInputs) -> list[RadianceRender]:
    """Nine renders (primary k × camera channel c), band ``SPD_k/max · QE_c·λ/λ_ref``: the spectral
    estimate is exact up to the reflectances' variation inside each LED line."""
    q = qe_bands(spectra)
    out = []
    for k in range(3):
        shape, _ = normalised_support(spectra.projector_spd[:, k])
        for c in range(3):
            out.append(RadianceRender(shape * q[:, c], k, tuple(float(c == j) for j in range(3))))
    return out


@PROJECTOR_SPECTRAL_METHODS.register("primary")
def _projector_primary(spectra: SpectralInputs) -> list[RadianceRender]:
    """Three renders (one per primary k), each a three-band film ``SPD_k/max · QE_c·λ/λ_ref``:
    unbiased like ``exact``, at a third of its cost; the three channels share every sub-pixel
    sample and light path, and the only extra noise is the variation of the channels' QE shares
    across one LED line (narrow, so small)."""
    q = qe_bands(spectra)
    out = []
    for k in range(3):
        shape, _ = normalised_support(spectra.projector_spd[:, k])
        out.append(RadianceRender(shape[:, None] * q, k, np.eye(3)))
    return out


def primary_partition(spectra: SpectralInputs) -> np.ndarray:
    """int [N]: which primary owns each wavelength of the grid (the largest of the SPDs, each
    integrating to 1), -1 where no primary emits (below 1e-9 of the peaks)."""
    s = spectra.projector_spd
    own = np.argmax(s, axis=1)
    own[s.max(axis=1) < 1e-9 * float(s.max())] = -1
    return own


#: Wavelengths (nm) of the empty film band that takes a quarter of the wavelength samples in the
#: ``joint`` method (no light of the default LEDs there)
JOINT_DUMMY_BAND_NM = (360.0, 395.0)


def _joint_render(spectra: SpectralInputs, bands: list, rows: list, prim: list, method: str) -> RadianceRender:
    """The one render of a joint spectral method: its primaries' ``bands`` (with their ``rows``
    and primary indices ``prim``) plus the empty band of :data:`JOINT_DUMMY_BAND_NM`, which must
    hold no projector light."""
    lo, hi = JOINT_DUMMY_BAND_NM
    wl = spectra.wavelength_nm
    dummy = ((wl >= lo) & (wl <= hi)).astype(np.float64)
    if np.any(spectra.projector_spd[dummy > 0] > 1e-9 * spectra.projector_spd.max()):
        raise ValueError(f"the {method} spectral method needs {lo}-{hi} nm free of projector light")
    bands = [*bands, dummy / _band_integral(spectra, dummy)]
    return RadianceRender(np.stack(bands, axis=1), None, np.asarray([*rows, [0.0, 0.0, 0.0]]), (*prim, -1))


@PROJECTOR_SPECTRAL_METHODS.register("joint")
def _projector_joint(spectra: SpectralInputs) -> list[RadianceRender]:
    """One render for all primaries and channels: a 10-band film, bands (k, c) =
    ``SPD_k/max · QE_c·λ/λ_ref`` on the wavelengths primary k owns (:func:`primary_partition`, so
    the primaries do not mix: 0.2 % of a primary's light at most lies outside its own range and is
    dropped) scaled so that each primary's bands hold a quarter of the film's sensitivity, plus an
    empty band (:data:`JOINT_DUMMY_BAND_NM`) holding the fourth quarter. Mitsuba's ``specfilm``
    samples the four wavelengths of each ray stratified from the film's summed sensitivity, so
    every ray takes exactly one wavelength in each primary's line: no primary is ever missed or
    doubled, and the render costs a third of ``primary``'s."""
    q = qe_bands(spectra)
    own = primary_partition(spectra)
    bands, rows, prim = [], [], []
    for k in range(3):
        shape, _ = normalised_support(spectra.projector_spd[:, k])
        mine = shape * (own == k)
        scale = 1.0 / _band_integral(spectra, mine * q.sum(axis=1))
        for c in range(3):
            bands.append(scale * mine * q[:, c])
            rows.append([float(c == j) / scale for j in range(3)])
            prim.append(k)
    return [_joint_render(spectra, bands, rows, prim, "joint")]


@PROJECTOR_SPECTRAL_METHODS.register("joint_factorised")
def _projector_joint_factorised(spectra: SpectralInputs) -> list[RadianceRender]:
    """One render for all primaries, a 4-band film: band k = ``SPD_k/max · Q̄`` on the
    wavelengths primary k owns (``Q̄ = Σ_c QE_c·λ/λ_ref``), each holding a quarter of the film's
    sensitivity like :func:`_projector_joint`, plus the empty band. Each ray's weight in band k
    is then constant across the LED line: no spectral noise at speckle edges (in ``joint`` a
    ray's channel weights follow QE_c across the line, and which wavelength meets which sub-pixel
    position changes with the seed). Channel c gets ``w_ck`` of band k, as in ``factorised``:
    exact where the reflectance is constant across each LED line, a second-order error in the
    line width elsewhere."""
    q = qe_bands(spectra)
    qbar = q.sum(axis=1)
    own = primary_partition(spectra)
    bands, rows, prim = [], [], []
    for k in range(3):
        shape, _ = normalised_support(spectra.projector_spd[:, k])
        mine = shape * (own == k)
        denom = _band_integral(spectra, mine * qbar)
        w = [_band_integral(spectra, mine * q[:, c]) / denom for c in range(3)]
        bands.append(mine * qbar / denom)
        rows.append([x * denom for x in w])
        prim.append(k)
    return [_joint_render(spectra, bands, rows, prim, "joint_factorised")]


@PROJECTOR_SPECTRAL_METHODS.register("factorised")
def _projector_factorised(spectra: SpectralInputs) -> list[RadianceRender]:
    """Three renders (one per primary k), band ``SPD_k/max · Q̄`` with ``Q̄ = Σ_c QE_c·λ/λ_ref``;
    channel c gets ``w_ck = ∫SPD_k QE_c λ / ∫SPD_k Q̄ λ`` of it. Exact when a surface's reflectance
    is constant across each (narrow) LED line; the error for real reflectances is second order
    in the line width (``tests/test_render.py`` measures it against ``exact``)."""
    q = qe_bands(spectra)
    qbar = q.sum(axis=1)
    out = []
    for k in range(3):
        spd = spectra.projector_spd[:, k]
        shape, _ = normalised_support(spd)
        denom = _band_integral(spectra, spd * qbar)
        w = tuple(_band_integral(spectra, spd * q[:, c]) / denom for c in range(3))
        out.append(RadianceRender(shape * qbar, k, w))
    return out


def ambient_renders(spectra: SpectralInputs, illuminant_shape: np.ndarray, method: str = "channel") -> list[RadianceRender]:
    """The ambient pass's renders (``render.ambient_spectral``, :data:`AMBIENT_SPECTRAL_METHODS`)."""
    return AMBIENT_SPECTRAL_METHODS.get_method(method, key="render.ambient_spectral")(spectra, illuminant_shape)


#: How the ambient pass is split into renders (``render.ambient_spectral``).
AMBIENT_SPECTRAL_METHODS: Registry = Registry("ambient spectral method")


@AMBIENT_SPECTRAL_METHODS.register("joint")
def _ambient_joint(spectra: SpectralInputs, illuminant_shape: np.ndarray) -> list[RadianceRender]:
    """One render with a three-band film ``S_illum/max · QE_c·λ/λ_ref``: the channels share every
    path; the illuminant is broad, so the per-wavelength channel weights vary smoothly."""
    shape, _ = normalised_support(illuminant_shape)
    return [RadianceRender(shape[:, None] * qe_bands(spectra), None, np.eye(3))]


@AMBIENT_SPECTRAL_METHODS.register("channel")
def _ambient_channel(spectra: SpectralInputs, illuminant_shape: np.ndarray) -> list[RadianceRender]:
    """Three renders (one per camera channel c), band ``S_illum/max · QE_c·λ/λ_ref`` (round one)."""
    shape, _ = normalised_support(illuminant_shape)
    q = qe_bands(spectra)
    return [RadianceRender(shape * q[:, c], None, tuple(float(c == j) for j in range(3))) for c in range(3)]


def projector_texture(pattern_rgb: np.ndarray, rig: StereoRig, spectra: SpectralInputs, filter_mode: str = "nearest",
                      partition: bool = False):
    """The projector's spectral texture (per-primary coefficients, see the module docstring; the
    lens's slide warps, :mod:`synth.render.projector`). ``pattern_rgb``: the emitted light of each
    primary relative to its full white, [H, W, 3] (:func:`synth.rig.projector.drive_to_emission`
    of the pattern's drive)."""
    mi = mitsuba()
    pattern_texture_class()
    tex = mi.load_dict({"type": "synth_spectral_pattern"})
    proj = rig.projector
    coeffs = np.zeros_like(spectra.projector_spd)
    own = primary_partition(spectra) if partition else None
    for k in range(3):
        spd = spectra.projector_spd[:, k]
        _, on = normalised_support(spd)
        if own is not None:  # one render lights every primary: each emits on its own wavelengths only
            on = own == k
        coeffs[:, k] = np.where(on, proj.power_w[k] * spd.max() / (math.pi * proj.image_plane_area_m2), 0.0)
    wl = spectra.wavelength_nm
    step = float(wl[1] - wl[0])
    if not np.allclose(np.diff(wl), step):
        raise ValueError("projector spectra must lie on a regular wavelength grid")
    slide = projector_slide(pattern_rgb, proj)
    warps = slide_warps(proj.optics, slide.shape[1], slide.shape[0], proj.canvas_fov_x_deg)
    tex.configure(slide, float(wl[0]), step, coeffs, warps, filter_mode)
    return tex


def projector_slide(pattern_rgb: np.ndarray, proj) -> np.ndarray:
    """What the rendered projector shows: the emitted image times the lens's fall-off
    (:meth:`~synth.rig.geometry.Projector.relative_illumination`), placed in the frustum centred
    on the lens axis (:attr:`~synth.rig.geometry.Projector.canvas_px`, dark outside the image),
    so that a lens offset moves the image off the axis and the lens's distortion and lateral
    colour act radially about the axis. Without either, the emitted image itself (bit for bit)."""
    img = pattern_rgb
    if proj.optics is not None and proj.optics.falloff_exponent > 0:
        img = np.asarray(img, dtype=np.float32)
        if img.shape[:2] != (proj.height_px, proj.width_px):  # a smaller slide shown stretched (e.g. a flat field)
            import cv2

            img = cv2.resize(img, (proj.width_px, proj.height_px), interpolation=cv2.INTER_NEAREST)
        img = (img * proj.relative_illumination()[..., None]).astype(np.float32)
    w, h, left, top = proj.canvas_px
    if (w, h) == (proj.width_px, proj.height_px):
        return img
    canvas = np.zeros((h, w, 3), dtype=np.float32)
    canvas[top:top + proj.height_px, left:left + proj.width_px] = img
    return canvas


def projector_dict(texture, rig: StereoRig) -> dict[str, Any]:
    """The projector emitter: Mitsuba's ``projector`` (a pinhole: same mapping as ``perspective``)
    or, with a thin-lens projector lens, ``synth_thinlens_projector`` (defocus)."""
    proj = rig.projector
    d = {"type": "projector", "irradiance": texture, "fov": proj.canvas_fov_x_deg, "fov_axis": "x",
         "to_world": cv_camera_to_world(proj.centre_m)}
    if proj.optics is not None and proj.optics.thin_lens:
        thinlens_projector_class()
        if proj.optics.defocus == "prefiltered":
            step, n = proj.optics.defocus_levels(proj.fx_px)
            texture.configure_defocus(step, n)
        d = {"type": "synth_thinlens_projector", "irradiance": texture, "fov": proj.canvas_fov_x_deg,
             "to_world": cv_camera_to_world(proj.centre_m), "aperture_radius": proj.optics.aperture_radius_m,
             "focus_distance": float(proj.optics.focus_distance_m), "defocus": proj.optics.defocus}
    return d


def mesh_object(name: str, vertices: np.ndarray, faces: np.ndarray, vertex_normals: np.ndarray | None, bsdf,
                uv: np.ndarray | None = None):
    """An in-memory ``mi.Mesh`` (no files written); ``uv`` [V, 2] in texture tiles."""
    mi = mitsuba()
    mesh = mi.Mesh(
        name,
        vertex_count=int(vertices.shape[0]),
        face_count=int(faces.shape[0]),
        has_vertex_normals=vertex_normals is not None,
        has_vertex_texcoords=uv is not None,
        props=mi.Properties(),
    )
    params = mi.traverse(mesh)
    params["vertex_positions"] = mi.Float(np.ascontiguousarray(vertices, dtype=np.float32).ravel())
    params["faces"] = mi.UInt32(np.ascontiguousarray(faces, dtype=np.uint32).ravel())
    if vertex_normals is not None:
        params["vertex_normals"] = mi.Float(np.ascontiguousarray(vertex_normals, dtype=np.float32).ravel())
    if uv is not None:
        params["vertex_texcoords"] = mi.Float(np.ascontiguousarray(uv, dtype=np.float32).ravel())
    params.update()
    mesh.set_bsdf(bsdf)
    return mesh


def _bsdf_dict(material, reflectance) -> dict[str, Any]:
    refl = _spectrum_dict(np.asarray(reflectance.wavelength_nm), np.asarray(reflectance.value))
    if material.kind == "diffuse":
        return {"type": "diffuse", "reflectance": refl}
    if material.kind == "roughplastic":
        return {
            "type": "roughplastic",
            "distribution": "ggx",
            "alpha": float(material.alpha),
            "int_ior": float(material.int_ior),
            "diffuse_reflectance": refl,
        }
    if material.kind == "roughconductor":
        return {"type": "roughconductor", "distribution": "ggx", "alpha": float(material.alpha),
                "material": material.conductor, "specular_reflectance": refl}
    if material.kind == "conductor":
        return {"type": "conductor", "material": material.conductor, "specular_reflectance": refl}
    raise ValueError(f"material kind {material.kind!r} has no Mitsuba mapping")


@lru_cache(maxsize=64)
def _mask_array(kind: str, seed: int, resolution_px: int, duty: float) -> np.ndarray:
    from synth.scene.textures import texture_mask

    m = texture_mask(kind, seed, resolution_px, duty)
    m.setflags(write=False)
    return m


def material_dict(material) -> dict[str, Any]:
    """Mitsuba BSDF dict of a :class:`~synth.scene.spec.MaterialSpec` (see the module docstring);
    a texture becomes ``blendbsdf(weight=mask, bsdf_0=ρ_a, bsdf_1=ρ_b)``."""
    base = _bsdf_dict(material, material.reflectance)
    tex = getattr(material, "texture", None)
    if tex is None:
        return base
    mi = mitsuba()
    mask = _mask_array(tex.kind, int(tex.seed), int(tex.resolution_px), float(tex.duty))
    weight = {"type": "bitmap", "bitmap": mi.Bitmap(np.array(mask[..., None], dtype=np.float32, order="C")),
              "raw": True, "filter_type": "nearest", "wrap_mode": "repeat"}
    return {"type": "blendbsdf", "weight": weight, "bsdf_0": base, "bsdf_1": _bsdf_dict(material, tex.reflectance_b)}


def ambient_emitters(spec, spectra: SpectralInputs) -> dict[str, Any]:
    """Flat ambient emitters (``level_560 · max(S_illum)``) keyed for the scene dict."""
    mi = mitsuba()
    peak = float(np.max(ambient_illuminant_shape(spec, spectra)))
    out: dict[str, Any] = {}
    level = float(spec.ambient.radiance_w_m2_sr_nm)
    if level > 0:
        out["ambient"] = {"type": "constant", "radiance": {"type": "uniform", "value": level * peak}}
    for i, li in enumerate(getattr(spec.ambient, "lights", [])):
        if not li.level() > 0:
            continue
        if li.kind == "spot":
            out[f"ambient_spot_{i:02d}"] = {
                "type": "spot", "intensity": {"type": "uniform", "value": li.level() * peak},
                "cutoff_angle": float(li.cutoff_deg), "beam_width": float(li.beam_width_deg),
                "to_world": mi.ScalarTransform4f().look_at(origin=list(li.position_m), target=list(li.target_m),
                                                           up=[0.0, -1.0, 0.0] if abs(np.subtract(li.target_m, li.position_m)[1]) < 0.99 * np.linalg.norm(np.subtract(li.target_m, li.position_m)) else [0.0, 0.0, 1.0]),
            }
            continue
        c, n, hx, hy = li.rect()
        m = np.eye(4)
        m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = hx, hy, n, c
        out[f"ambient_{li.kind}_{i:02d}"] = {
            "type": "rectangle", "to_world": mi.ScalarTransform4f(m.tolist()),
            "bsdf": {"type": "diffuse", "reflectance": {"type": "uniform", "value": 0.0}},
            "emitter": {"type": "area", "radiance": {"type": "uniform", "value": li.level() * peak}},
        }
    return out


def radiance_camera_dict(cam, lens: CameraOpticsConfig | None) -> dict[str, Any]:
    """The Mitsuba sensor of a camera's radiance passes: ``perspective`` (pinhole), or ``thinlens``
    with the lens's entrance pupil (radius ``f / (2N)``, metres) and focus plane, which gives
    defocus; same pixel-to-direction mapping (``fov`` along x) either way."""
    common = {"type": "perspective", "fov": cam.fov_x_deg, "fov_axis": "x", "to_world": cv_camera_to_world(cam.centre_m),
              "near_clip": 0.01, "far_clip": 100.0}
    if lens is not None and lens.renders_defocus:
        common.update({"type": "thinlens", "aperture_radius": aperture_radius_m(cam.focal_length_mm, lens.f_number),
                       "focus_distance": float(lens.focus_distance_m)})
    return common


def sensor_dicts(rig: StereoRig, spectra: SpectralInputs, renders: list[RadianceRender], spp: int, sampler: str,
                 lenses: tuple[CameraOpticsConfig, CameraOpticsConfig] | None = None,
                 crop_px: tuple[int, int, int, int] | None = None) -> list[dict]:
    """Per camera: one radiance sensor per render (one-band ``specfilm``, box filter; a thin lens
    when the camera's lens model says so, :func:`radiance_camera_dict`), then a GT sensor
    (always a pinhole, ``hdrfilm``, box filter, non-jittered stratified sampler at 1 spp: one ray
    through each pixel centre, the ideal rectified geometry). Index of render j of camera i:
    ``i*(len(renders)+1) + j``; GT last. ``crop_px`` ``(x0, y0, width, height)``: the radiance
    films render that window of the image only."""
    out = []
    crop = {} if crop_px is None else {"crop_offset_x": int(crop_px[0]), "crop_offset_y": int(crop_px[1]),
                                       "crop_width": int(crop_px[2]), "crop_height": int(crop_px[3])}
    for i, cam in enumerate(rig.cameras):
        common = radiance_camera_dict(cam, None)
        radiance = radiance_camera_dict(cam, None if lenses is None else lenses[i])
        for j, r in enumerate(renders):
            film = {"type": "specfilm", "width": cam.width_px, "height": cam.height_px, "component_format": "float32",
                    "rfilter": {"type": "box"}, **crop}
            for b, band in enumerate(r.film_bands().T):  # specfilm keeps declaration order
                film[f"band_{j:02d}_{b}"] = _spectrum_dict(spectra.wavelength_nm, band)
            out.append({**radiance, "sampler": sampler_dict(sampler, spp), "film": film})
        out.append({**common, "sampler": {"type": "stratified", "sample_count": 1, "jitter": False},
                    "film": {"type": "hdrfilm", "width": cam.width_px, "height": cam.height_px, "pixel_format": "rgb",
                             "component_format": "float32", "rfilter": {"type": "box"}}})
    return out


def sampler_dict(sampler: str, spp: int) -> dict[str, Any]:
    """A Mitsuba sampler; ``grid`` is the non-jittered ``stratified`` sampler (every dimension
    at its strata's centres, a deterministic quadrature: with the ``box`` projector filter the
    pixel footprint of a fronto-parallel surface is integrated exactly, without Monte Carlo noise)."""
    if sampler == "grid":
        return {"type": "stratified", "sample_count": int(spp), "jitter": False}
    return {"type": sampler, "sample_count": int(spp)}


def sensor_index(n_renders: int, camera: int, render: int | None) -> int:
    """Index of a radiance sensor (``render`` j) or of the GT sensor (``render=None``)."""
    return camera * (n_renders + 1) + (n_renders if render is None else render)


def ambient_illuminant_shape(spec, spectra: SpectralInputs) -> np.ndarray:
    """``S_illum`` on the spectral grid (1 at 560 nm)."""
    from synth.rig.spectra import illuminant_sd

    wl, s = illuminant_sd(spec.ambient.illuminant)
    return np.interp(spectra.wavelength_nm, wl, s)


def integrator_dict(light: LightPass, max_depth: int, light_samples: int = 1) -> dict[str, Any]:
    """``max_depth`` 2 (direct light only) uses the ``direct`` integrator, about 3.5x cheaper per
    sample than ``path`` at depth 3 here; the projector is a delta light that BSDF samples can
    never hit, so its direct pass takes emitter samples only. ``light_samples``: emitter and BSDF
    samples per camera sample (MIS-combined), for the ambient pass's area-like lights."""
    if max_depth <= 2:
        return {"type": "direct", "hide_emitters": True, "emitter_samples": int(light_samples),
                "bsdf_samples": 0 if light == "projector" else int(light_samples)}
    return {"type": "path", "max_depth": int(max_depth), "hide_emitters": True}


def light_pass_renders(spec, spectra: SpectralInputs, light: LightPass, projector_spectral: str = "factorised",
                       ambient_spectral: str = "channel") -> list[RadianceRender]:
    if light == "projector":
        return PROJECTOR_SPECTRAL_METHODS.get_method(projector_spectral, key="render.projector_spectral")(spectra)
    return ambient_renders(spectra, ambient_illuminant_shape(spec, spectra), ambient_spectral)


def compile_scene(
    spec,
    rig: StereoRig,
    pattern_rgb: np.ndarray | None,
    spectra: SpectralInputs,
    light: LightPass,
    *,
    spp: int,
    sampler: str = "ldsampler",
    max_depth: int = 3,
    projector_spectral: str = "factorised",
    meshes: list | None = None,
    lenses: tuple[CameraOpticsConfig, CameraOpticsConfig] | None = None,
    projector_filter: str = "nearest",
    ambient_spectral: str = "channel",
    crop_px: tuple[int, int, int, int] | None = None,
    light_samples: int = 1,
) -> dict[str, Any]:
    """Scene dict for one light pass, with the sensors of :func:`sensor_dicts` for the pass's
    renders (:func:`light_pass_renders`). ``meshes`` are ``(vertices, faces, normals_or_None)``
    per shape of ``spec.shapes`` (built here when not given); ``lenses`` the cameras' lenses (None:
    pinholes)."""
    mi = mitsuba()
    if meshes is None:
        meshes = build_meshes(spec)
    scene: dict[str, Any] = {"type": "scene", "integrator": integrator_dict(light, max_depth, light_samples)}
    renders = light_pass_renders(spec, spectra, light, projector_spectral, ambient_spectral)
    for i, sd in enumerate(sensor_dicts(rig, spectra, renders, spp, sampler, lenses, crop_px)):
        scene[f"sensor_{i:02d}"] = sd
    for i, (shape, mesh) in enumerate(zip(spec.shapes, meshes)):
        v, f, n = mesh[:3]
        uv = mesh[3] if len(mesh) > 3 else None
        bsdf = mi.load_dict(material_dict(shape.material))
        scene[f"shape_{i:03d}_{shape.name}"] = mesh_object(f"shape_{i:03d}", v, f, n, bsdf, uv)
    if light == "projector":
        if pattern_rgb is None:
            raise ValueError("the projector pass needs the pattern")
        joint = any(r.primary is None for r in renders)
        scene["projector"] = projector_dict(projector_texture(pattern_rgb, rig, spectra, projector_filter, joint), rig)
    elif light == "ambient":
        # flat emission; the illuminant's shape lives in the film band (see the module docstring)
        emitters = ambient_emitters(spec, spectra)
        if not emitters:
            raise ValueError("the ambient pass needs a positive ambient level (skip it when it is 0)")
        scene.update(emitters)
    else:
        raise ValueError(f"unknown light pass {light!r}")
    return scene


#: The largest face or shape count whose index a float32 AOV holds exactly (2^24).
AOV_INDEX_LIMIT = 1 << 24


def aov_shape_lookup(mi, scene, n_shapes: int):
    """A function mapping the ``shape_index`` AOV of ``scene`` (float [H, W]) to the index of the
    shape in ``spec.shapes`` (int64 [H, W], -1 where no shape was hit).

    The AOV holds the shape's Dr.Jit registry id in the JIT variants and its 1-based position in
    ``scene.shapes()`` in the scalar ones; the spec index comes from the name compile_scene gave
    the shape (``shape_NNN_<name>``)."""
    import re

    import drjit as dr

    if n_shapes >= AOV_INDEX_LIMIT:
        raise ValueError(f"{n_shapes} shapes: a float32 AOV cannot index them exactly")
    keys, values = [], []
    for pos, shape in enumerate(scene.shapes()):
        m = re.fullmatch(r"shape_(\d{3,})_.*", shape.id())
        if m is None:
            continue
        if dr.is_jit_v(mi.Float):
            key = int(np.asarray(dr.reinterpret_array(mi.UInt32, mi.ShapePtr(shape)))[0])
        else:
            key = pos + 1
        keys.append(key)
        values.append(int(m.group(1)))
    table = np.full(max(keys, default=0) + 1, -1, np.int64)
    table[keys] = values
    if sorted(values) != list(range(n_shapes)):
        raise ValueError(f"the scene's shapes {sorted(values)} are not the spec's {n_shapes}")

    def lookup(aov: np.ndarray) -> np.ndarray:
        k = np.rint(np.asarray(aov)).astype(np.int64)
        ok = (k >= 0) & (k < table.size)
        return np.where(ok, table[np.where(ok, k, 0)], -1)

    return lookup


def build_meshes(spec) -> list[tuple[np.ndarray, np.ndarray, np.ndarray | None, np.ndarray | None]]:
    """World-space triangle meshes ``(vertices, faces, normals or None, uv or None)`` of every
    shape of a spec (deterministic). UVs (in texture tiles, from the LOCAL coordinates, see
    :func:`synth.scene.textures.mesh_uv`) only for textured materials."""
    import trimesh

    from synth.scene.meshes import build_local_mesh, to_world_matrix
    from synth.scene.textures import mesh_uv

    out = []
    for shape in spec.shapes:
        local = build_local_mesh(shape.kind, shape.params)
        v, f = np.asarray(local.vertices, dtype=np.float64), np.asarray(local.faces)
        tex = getattr(shape.material, "texture", None)
        uv = None
        smooth = shape.kind in SMOOTH_KINDS
        if tex is not None:
            normals_local = np.asarray(local.vertex_normals) if smooth else None
            v2, f2, uv = mesh_uv(v, f, tex.mapping, tex.period_m, tex.angle_deg)
            if normals_local is not None and len(v2) != len(v):  # box mapping split the vertices
                normals_local = normals_local[f.ravel()]
            v, f = v2, f2
        else:
            normals_local = None
        m = to_world_matrix(shape.to_world)
        # explicit product (as synth.scene.meshes.shape_to_world_mesh) keeps exact values for exact inputs
        vw = v @ m[:3, :3].T + m[:3, 3]
        if smooth:
            if normals_local is not None:
                r = m[:3, :3] / np.cbrt(np.linalg.det(m[:3, :3]))
                normals = normals_local @ r.T
            else:
                normals = np.asarray(trimesh.Trimesh(vertices=vw, faces=f, process=False).vertex_normals)
        else:
            normals = None
        out.append((vw, f, normals, uv))
    return out
