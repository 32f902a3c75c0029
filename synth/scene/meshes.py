"""Triangle meshes (trimesh) for every shape kind of a scene spec.

Every builder is registered in :data:`SHAPE_BUILDERS` and maps a ``params`` mapping to a
:class:`trimesh.Trimesh` in the shape's LOCAL frame, in metres, deterministically (``blob`` draws
its noise from ``params["seed"]``). :func:`shape_to_world_mesh` then applies the shape's
``to_world`` (rigid motion and uniform scale, row-major 4x4) to get world (rig-frame) coordinates.

Conventions
-----------
* Closed solids (``box``, ``icosphere``, ``cylinder``, ``capsule``, ``torus``, ``blob``) are
  watertight, consistently wound, with outward normals (positive volume) and centred on the
  local origin.
* ``rectangle`` is a single-sided quad of two triangles in the local plane z = 0, spanning
  x in [-width_m/2, width_m/2] and y in [-height_m/2, height_m/2], whose (front) normal is
  **-z**. With the rig frame's cameras looking along +z, a rectangle placed by a pure translation
  at z = Z > 0 therefore faces the cameras; a floor is obtained by rotating -90 deg about x
  (front normal -> world -y, i.e. "up" in the y-down rig frame).

Parameters of each kind (name: meaning, default; ``*`` = required):

* ``rectangle``: width_m*, height_m*
* ``box``: extents_m* (list of 3 side lengths along local x, y, z)
* ``icosphere``: radius_m*, subdivisions = 3 (<= 5: 20480 faces)
* ``cylinder``: radius_m*, height_m* (axis along local z), sections = 64
* ``capsule``: radius_m*, height_m* (distance between the two hemisphere centres, axis along
  local z; total length height_m + 2 radius_m), sections = 32
* ``torus``: major_radius_m*, minor_radius_m* (< major; axis along local z), major_sections = 48,
  minor_sections = 24
* ``blob``: radius_m*, amplitude = 0.2 (relative radial displacement, < 0.9), frequency = 2.0
  (undulations across the diameter), seed = 0, subdivisions = 4, modes = 8. The surface is
  ``r(p) = radius_m (1 + amplitude n(p))`` on the unit sphere, with
  ``n(p) = Σ_k w_k sin(π frequency (d_k · p) + φ_k) / Σ_k |w_k|`` in [-1, 1] (random unit
  directions d_k, weights w_k and phases φ_k drawn from ``default_rng(seed)``). A radial
  displacement of a sphere is star-shaped, so the blob never self-intersects.
"""

from __future__ import annotations

import difflib
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt
import trimesh

from synth.errors import ConfigError
from synth.registry import Registry


class ShapeLike(Protocol):
    """What :func:`shape_to_world_mesh` reads of a :class:`~synth.scene.spec.ShapeSpec` (the spec
    imports this module for its shape registry, so this module does not import the spec)."""

    kind: str
    params: Mapping[str, Any]
    to_world: Any

__all__ = [
    "SHAPE_BUILDERS",
    "SHAPE_PARAMETERS",
    "CLOSED_SHAPE_KINDS",
    "ParamSpec",
    "validate_shape_params",
    "build_local_mesh",
    "shape_to_world_mesh",
    "to_world_matrix",
]

ShapeBuilder = Callable[[Mapping[str, Any]], trimesh.Trimesh]

#: Shape kind -> builder ``(params) -> trimesh.Trimesh`` in local coordinates (metres).
SHAPE_BUILDERS: Registry[ShapeBuilder] = Registry("shape kind")

_REQUIRED = object()


@dataclass(frozen=True)
class ParamSpec:
    """One parameter of a shape kind: its type, default (``None``: required) and range."""

    kind: type  # float, int, str or list (list of floats)
    default: Any = _REQUIRED
    min: float | None = None
    max: float | None = None
    min_exclusive: bool = False
    length: int | None = None  # for lists
    doc: str = ""


#: Shape kind -> parameter name -> :class:`ParamSpec`.
SHAPE_PARAMETERS: dict[str, dict[str, ParamSpec]] = {}

#: Shape kinds that are closed, watertight solids.
CLOSED_SHAPE_KINDS: set[str] = set()


def _shape(name: str, params: dict[str, ParamSpec], closed: bool):
    def deco(fn: Callable[[dict[str, Any]], trimesh.Trimesh]) -> ShapeBuilder:
        def builder(p: Mapping[str, Any]) -> trimesh.Trimesh:
            return fn(validate_shape_params(name, p))

        builder.__name__ = fn.__name__
        builder.__doc__ = fn.__doc__
        SHAPE_PARAMETERS[name] = params
        if closed:
            CLOSED_SHAPE_KINDS.add(name)
        SHAPE_BUILDERS.add(name, builder)
        return builder

    return deco


def validate_shape_params(
    kind: str, params: Mapping[str, Any], key: str = "params"
) -> dict[str, Any]:
    """Check ``params`` of a shape ``kind`` and return them completed with the defaults.

    Raises
    ------
    ConfigError
        Unknown kind, unknown or missing parameter, wrong type or out-of-range value; the message
        names ``key`` and the parameter.
    """
    SHAPE_BUILDERS.get_method(kind, key="kind")
    specs = SHAPE_PARAMETERS[kind]
    out: dict[str, Any] = {}
    def at(pname: str) -> str:
        return f"{key}.{pname}" if key else pname

    for pname in params:
        if pname not in specs:
            close = difflib.get_close_matches(str(pname), list(specs), n=1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise ConfigError(
                f"{at(pname)}: unknown parameter of shape kind {kind!r}; "
                f"choose from {sorted(specs)}{hint}"
            )
    for pname, spec in specs.items():
        where = at(pname)
        if pname not in params:
            if spec.default is _REQUIRED:
                raise ConfigError(f"{where}: missing (required by shape kind {kind!r})")
            out[pname] = spec.default
            continue
        v = params[pname]
        if spec.kind is str:
            if not isinstance(v, str) or not v:
                raise ConfigError(f"{where}: expected a non-empty string, got {v!r}")
            out[pname] = v
            continue
        if spec.kind is list:
            if not isinstance(v, (list, tuple)) or any(
                isinstance(x, bool) or not isinstance(x, (int, float)) for x in v
            ):
                raise ConfigError(f"{where}: expected a list of numbers, got {v!r}")
            if spec.length is not None and len(v) != spec.length:
                raise ConfigError(f"{where}: expected {spec.length} numbers, got {len(v)}")
            vals = [float(x) for x in v]
            out[pname] = vals
        elif spec.kind is int:
            if isinstance(v, bool) or not (
                isinstance(v, int) or (isinstance(v, float) and v.is_integer())
            ):
                raise ConfigError(f"{where}: expected an integer, got {v!r}")
            vals = [int(v)]
            out[pname] = int(v)
        else:
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise ConfigError(f"{where}: expected a number, got {v!r}")
            vals = [float(v)]
            out[pname] = float(v)
        for x in vals:
            if not math.isfinite(x):
                raise ConfigError(f"{where}: must be finite, got {x!r}")
            lo_bad = spec.min is not None and (
                x <= spec.min if spec.min_exclusive else x < spec.min
            )
            hi_bad = spec.max is not None and x > spec.max
            if lo_bad or hi_bad:
                lo = "-inf" if spec.min is None else f"{spec.min:g}"
                hi = "inf" if spec.max is None else f"{spec.max:g}"
                bracket = "(" if spec.min_exclusive else "["
                raise ConfigError(
                    f"{where}: {x!r} is outside the allowed range {bracket}{lo}, {hi}]"
                )
    return out


def _pos(doc: str = "") -> ParamSpec:
    return ParamSpec(float, min=0.0, min_exclusive=True, max=100.0, doc=doc)


def _finish_closed(mesh: trimesh.Trimesh, kind: str) -> trimesh.Trimesh:
    if mesh.volume < 0:
        mesh.invert()
    if not (mesh.is_watertight and mesh.is_winding_consistent):  # pragma: no cover - builder bug
        raise ConfigError(f"shape kind {kind!r} produced a mesh that is not a closed solid")
    return mesh


@_shape("rectangle", {"width_m": _pos(), "height_m": _pos()}, closed=False)
def _rectangle(p: dict[str, Any]) -> trimesh.Trimesh:
    """Two-triangle quad in local z = 0, front normal -z (faces cameras after a translation)."""
    hw, hh = 0.5 * p["width_m"], 0.5 * p["height_m"]
    v = np.array([[-hw, -hh, 0.0], [hw, -hh, 0.0], [hw, hh, 0.0], [-hw, hh, 0.0]])
    # counter-clockwise seen from -z  =>  right-handed normal (v1-v0) x (v2-v0) = -z
    f = np.array([[0, 2, 1], [0, 3, 2]])
    return trimesh.Trimesh(vertices=v, faces=f, process=False)


@_shape(
    "box",
    {"extents_m": ParamSpec(list, length=3, min=0.0, min_exclusive=True, max=100.0)},
    closed=True,
)
def _box(p: dict[str, Any]) -> trimesh.Trimesh:
    return _finish_closed(trimesh.creation.box(extents=p["extents_m"]), "box")


@_shape(
    "icosphere",
    {"radius_m": _pos(), "subdivisions": ParamSpec(int, default=3, min=0, max=5)},
    closed=True,
)
def _icosphere(p: dict[str, Any]) -> trimesh.Trimesh:
    m = trimesh.creation.icosphere(subdivisions=p["subdivisions"], radius=p["radius_m"])
    return _finish_closed(m, "icosphere")


@_shape(
    "cylinder",
    {
        "radius_m": _pos(),
        "height_m": _pos(),
        "sections": ParamSpec(int, default=64, min=3, max=256),
    },
    closed=True,
)
def _cylinder(p: dict[str, Any]) -> trimesh.Trimesh:
    m = trimesh.creation.cylinder(
        radius=p["radius_m"], height=p["height_m"], sections=p["sections"]
    )
    return _finish_closed(m, "cylinder")


@_shape(
    "capsule",
    {
        "radius_m": _pos(),
        "height_m": _pos(),
        "sections": ParamSpec(int, default=32, min=4, max=128),
    },
    closed=True,
)
def _capsule(p: dict[str, Any]) -> trimesh.Trimesh:
    n = p["sections"]
    m = trimesh.creation.capsule(height=p["height_m"], radius=p["radius_m"], count=[n, n])
    return _finish_closed(m, "capsule")


@_shape(
    "torus",
    {
        "major_radius_m": _pos(),
        "minor_radius_m": _pos(),
        "major_sections": ParamSpec(int, default=48, min=3, max=256),
        "minor_sections": ParamSpec(int, default=24, min=3, max=128),
    },
    closed=True,
)
def _torus(p: dict[str, Any]) -> trimesh.Trimesh:
    if p["minor_radius_m"] >= p["major_radius_m"]:
        raise ConfigError(
            f"params.minor_radius_m: {p['minor_radius_m']!r} must be smaller than "
            f"major_radius_m {p['major_radius_m']!r} (a self-intersecting torus)"
        )
    m = trimesh.creation.torus(
        major_radius=p["major_radius_m"],
        minor_radius=p["minor_radius_m"],
        major_sections=p["major_sections"],
        minor_sections=p["minor_sections"],
    )
    return _finish_closed(m, "torus")


@_shape(
    "blob",
    {
        "radius_m": _pos(),
        "amplitude": ParamSpec(float, default=0.2, min=0.0, max=0.9),
        "frequency": ParamSpec(float, default=2.0, min=0.0, max=20.0),
        "seed": ParamSpec(int, default=0, min=0, max=2**63 - 1),
        "subdivisions": ParamSpec(int, default=4, min=1, max=5),
        "modes": ParamSpec(int, default=8, min=1, max=64),
    },
    closed=True,
)
def _blob(p: dict[str, Any]) -> trimesh.Trimesh:
    """Icosphere displaced radially by smooth random noise (deterministic from ``seed``)."""
    sphere = trimesh.creation.icosphere(subdivisions=p["subdivisions"], radius=1.0)
    u = np.asarray(sphere.vertices, dtype=np.float64)
    u = u / np.linalg.norm(u, axis=1, keepdims=True)
    rng = np.random.default_rng(p["seed"])
    k = p["modes"]
    d = rng.normal(size=(k, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    w = rng.normal(size=k)
    phase = rng.uniform(0.0, 2.0 * math.pi, size=k)
    n = np.sin(math.pi * p["frequency"] * (u @ d.T) + phase) @ w / np.sum(np.abs(w))
    r = p["radius_m"] * (1.0 + p["amplitude"] * n)
    m = trimesh.Trimesh(vertices=u * r[:, None], faces=np.asarray(sphere.faces), process=False)
    return _finish_closed(m, "blob")


def build_local_mesh(kind: str, params: Mapping[str, Any]) -> trimesh.Trimesh:
    """Mesh of a shape kind in its local frame (metres); :class:`ConfigError` on bad input."""
    return SHAPE_BUILDERS.get_method(kind, key="kind")(params)


def to_world_matrix(to_world: Any) -> npt.NDArray[np.float64]:
    """A row-major 4x4 ``to_world`` (nested lists) as a float64 [4, 4] array."""
    m = np.asarray(to_world, dtype=np.float64)
    if m.shape != (4, 4):
        raise ConfigError(f"to_world must be 4x4, got shape {m.shape}")
    return m


def shape_to_world_mesh(shape: ShapeLike) -> trimesh.Trimesh:
    """The shape's mesh in world (rig-frame) coordinates, metres.

    ``to_world`` is applied as ``p_world = M @ [p_local, 1]`` (row-major M). Since it is a rigid
    motion with a positive uniform scale (validated by :class:`~synth.scene.spec.ShapeSpec`), the
    winding and hence outward normals are preserved.
    """
    mesh = build_local_mesh(shape.kind, shape.params)
    m = to_world_matrix(shape.to_world)
    v = np.asarray(mesh.vertices, dtype=np.float64)
    # explicit product (rather than trimesh.apply_transform) keeps exact values for exact inputs
    vw = v @ m[:3, :3].T + m[:3, 3]
    return trimesh.Trimesh(vertices=vw, faces=np.asarray(mesh.faces), process=False)


# --------------------------------------------------------------------------------------------
# Object families (issue 4): superquadrics, thin structures, containers, stacks, bins, files
# --------------------------------------------------------------------------------------------


def _sweep(
    centres: npt.NDArray[np.float64],
    u: npt.NDArray[np.float64],
    v: npt.NDArray[np.float64],
    a: npt.NDArray[np.float64],
    b: npt.NDArray[np.float64],
    sections: int,
) -> trimesh.Trimesh:
    """Closed tube with sphere topology: ``centres[0]`` and ``centres[-1]`` are poles, ring i
    (1 <= i <= n-2) is ``c_i + a_i cos φ u_i + b_i sin φ v_i``. Watertight by construction (a
    revolve is the special case of centres on the axis and a = b = r)."""
    n = centres.shape[0]
    phi = np.linspace(0.0, 2.0 * math.pi, sections, endpoint=False)
    cphi, sphi = np.cos(phi), np.sin(phi)
    rings = (
        centres[1:-1, None, :]
        + (a[1:-1, None, None] * cphi[None, :, None]) * u[1:-1, None, :]
        + (b[1:-1, None, None] * sphi[None, :, None]) * v[1:-1, None, :]
    )
    verts = np.concatenate([centres[:1], rings.reshape(-1, 3), centres[-1:]])
    nr = n - 2
    ring = lambda i: 1 + i * sections + np.arange(sections)  # noqa: E731
    nxt = lambda idx: np.roll(idx, -1)  # noqa: E731
    faces = []
    r0 = ring(0)
    faces.append(np.stack([np.zeros(sections, int), nxt(r0), r0], axis=1))
    for i in range(nr - 1):
        ra, rb = ring(i), ring(i + 1)
        faces.append(np.stack([ra, nxt(ra), nxt(rb)], axis=1))
        faces.append(np.stack([ra, nxt(rb), rb], axis=1))
    last = ring(nr - 1)
    top = len(verts) - 1
    faces.append(np.stack([last, nxt(last), np.full(sections, top)], axis=1))
    return trimesh.Trimesh(vertices=verts, faces=np.concatenate(faces), process=False)


def _revolve(r: npt.ArrayLike, z: npt.ArrayLike, sections: int) -> trimesh.Trimesh:
    """Revolve a simple profile (r_i, z_i) about local z; first and last points lie on the axis."""
    r, z = np.asarray(r, float), np.asarray(z, float)
    n = r.size
    centres = np.stack([np.zeros(n), np.zeros(n), z], axis=1)
    ex, ey = np.tile([1.0, 0.0, 0.0], (n, 1)), np.tile([0.0, 1.0, 0.0], (n, 1))
    return _sweep(centres, ex, ey, r, r, sections)


def _frames(curve: npt.NDArray[np.float64]) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """Parallel-transport normal frames (u, v) along a polyline [n, 3]."""
    t = np.gradient(curve, axis=0)
    t /= np.linalg.norm(t, axis=1, keepdims=True)
    ref = np.array([1.0, 0.0, 0.0]) if abs(t[0, 0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = np.empty_like(curve)
    u0 = np.cross(t[0], ref)
    u[0] = u0 / np.linalg.norm(u0)
    for i in range(1, len(curve)):
        w = u[i - 1] - np.dot(u[i - 1], t[i]) * t[i]
        u[i] = w / np.linalg.norm(w)
    v = np.cross(t, u)
    return u, v


def _capped_tube(curve_fn: Callable[[npt.NDArray[np.float64]], npt.NDArray[np.float64]], length_m: float,
                 radius_m: float, rings: int, sections: int) -> trimesh.Trimesh:
    """Tube of constant radius along ``curve_fn(s)`` (s in [0, 1], arc length ~ s·length) with
    hemispherical end caps (the ends are poles of :func:`_sweep`)."""
    cap = min(radius_m / length_m, 0.5)
    k = 6  # rings per cap
    th = np.linspace(0.0, 0.5 * math.pi, k + 1)
    s_cap = cap * (1.0 - np.cos(th))  # dense near the pole
    mid = np.linspace(cap, 1.0 - cap, max(rings, 2))[1:-1]
    s = np.concatenate([s_cap, mid, 1.0 - s_cap[::-1]])
    rad = np.concatenate([radius_m * np.sin(th), np.full(mid.size, radius_m), radius_m * np.sin(th)[::-1]])
    curve = curve_fn(s)
    u, v = _frames(curve)
    return _sweep(curve, u, v, rad, rad, sections)


@_shape(
    "superquadric",
    {
        "extents_m": ParamSpec(list, length=3, min=0.0, min_exclusive=True, max=100.0, doc="semi-axes a, b, c"),
        "e1": ParamSpec(float, default=1.0, min=0.1, max=2.0, doc="north-south exponent"),
        "e2": ParamSpec(float, default=1.0, min=0.1, max=2.0, doc="east-west exponent"),
        "rings": ParamSpec(int, default=32, min=4, max=128),
        "sections": ParamSpec(int, default=48, min=4, max=256),
    },
    closed=True,
)
def _superquadric(p: dict[str, Any]) -> trimesh.Trimesh:
    """Superellipsoid ``|x/a|^(2/e2) + |y/b|^(2/e2))^(e2/e1) + |z/c|^(2/e1) = 1`` (Barr 1981),
    sampled on the (η, ω) sphere grid; e = 1: ellipsoid, e -> 0.1: a rounded box."""
    a, b, c = p["extents_m"]
    eta = np.linspace(-0.5 * math.pi, 0.5 * math.pi, p["rings"] + 2)
    f = lambda x, e: np.sign(x) * np.abs(x) ** e  # noqa: E731
    n = eta.size
    centres = np.stack([np.zeros(n), np.zeros(n), c * f(np.sin(eta), p["e1"])], axis=1)
    ce = np.abs(np.cos(eta)) ** p["e1"]
    # the ring shape |cos ω|^e2 is not an ellipse: build it directly
    om = np.linspace(0.0, 2.0 * math.pi, p["sections"], endpoint=False)
    ring = np.stack([a * f(np.cos(om), p["e2"]), b * f(np.sin(om), p["e2"])], axis=1)
    verts = [centres[0]]
    for i in range(1, n - 1):
        verts.extend(np.column_stack([ce[i] * ring, np.full(len(om), centres[i, 2])]))
    verts.append(centres[-1])
    base = _sweep(centres, np.tile([1.0, 0, 0], (n, 1)), np.tile([0, 1.0, 0], (n, 1)), ce, ce, p["sections"])
    m = trimesh.Trimesh(vertices=np.asarray(verts), faces=np.asarray(base.faces), process=False)
    return _finish_closed(m, "superquadric")


@_shape(
    "wire",
    {
        "length_m": _pos("arc length of the centre line"),
        "radius_m": _pos("wire radius"),
        "bend": ParamSpec(float, default=0.15, min=0.0, max=0.3, doc="lateral wiggle / length"),
        "seed": ParamSpec(int, default=0, min=0, max=2**63 - 1),
        "rings": ParamSpec(int, default=48, min=4, max=256),
        "sections": ParamSpec(int, default=12, min=3, max=64),
    },
    closed=True,
)
def _wire(p: dict[str, Any]) -> trimesh.Trimesh:
    """A thin tube along a smooth random curve in local x (two sine modes per lateral axis,
    amplitude ``bend·length``, deterministic from ``seed``), centred on the origin."""
    rng = np.random.default_rng(p["seed"])
    L, amp = p["length_m"], p["bend"] * p["length_m"]
    k = rng.uniform(0.5, 1.5, size=(2, 2))
    ph = rng.uniform(0, 2 * math.pi, size=(2, 2))
    w = rng.normal(size=(2, 2)) / 2.0

    def curve(s):
        y = sum(w[0, j] * np.sin(math.pi * k[0, j] * s + ph[0, j]) for j in range(2))
        z = sum(w[1, j] * np.sin(math.pi * k[1, j] * s + ph[1, j]) for j in range(2))
        c = np.stack([(s - 0.5) * L, amp * y, amp * z], axis=1)
        return c - c.mean(axis=0)

    m = _capped_tube(curve, L, p["radius_m"], p["rings"], p["sections"])
    return _finish_closed(m, "wire")


def _leaf_mesh(length_m: float, width_m: float, thickness_m: float, curl: float, rings: int,
               sections: int) -> trimesh.Trimesh:
    """A thin closed leaf along local +x from the origin (its stalk end): elliptic cross
    sections of half-width ``width/2·sin(πt)^0.7`` and half-thickness ``thickness/2·sin(πt)^0.5``
    on a midrib bent by ``curl`` (relative sag along local +y, "down")."""
    t = np.linspace(0.0, 1.0, rings + 2)
    centres = np.stack([t * length_m, curl * length_m * t**2, np.zeros_like(t)], axis=1)
    u, v = _frames(centres)
    half_w = 0.5 * width_m * np.sin(math.pi * t) ** 0.7
    half_t = 0.5 * thickness_m * np.sin(math.pi * t) ** 0.5
    # u, v span the cross-section; make the width lie along local z
    ez = np.tile([0.0, 0.0, 1.0], (t.size, 1))
    n = np.cross(ez, np.gradient(centres, axis=0))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    return _sweep(centres, ez, n, half_w, half_t, sections)


@_shape(
    "leaf",
    {
        "length_m": _pos(),
        "width_m": _pos(),
        "thickness_m": ParamSpec(float, default=0.002, min=0.0, min_exclusive=True, max=1.0),
        "curl": ParamSpec(float, default=0.15, min=0.0, max=0.5),
        "rings": ParamSpec(int, default=24, min=4, max=128),
        "sections": ParamSpec(int, default=16, min=4, max=64),
    },
    closed=True,
)
def _leaf(p: dict[str, Any]) -> trimesh.Trimesh:
    """A single thin leaf (closed, a few mm thick), centred on the origin."""
    m = _leaf_mesh(p["length_m"], p["width_m"], p["thickness_m"], p["curl"], p["rings"], p["sections"])
    m.vertices -= m.bounds.mean(axis=0)
    return _finish_closed(m, "leaf")


def _rotation(axis: npt.ArrayLike, angle: float) -> npt.NDArray[np.float64]:
    return np.asarray(trimesh.transformations.rotation_matrix(angle, axis)[:3, :3])


def _concatenate(parts: list[trimesh.Trimesh]) -> trimesh.Trimesh:
    """Concatenate closed parts without merging vertices (each stays watertight, so does the
    union's edge structure); parts may interpenetrate, which a ray tracer handles."""
    verts, faces, off = [], [], 0
    for m in parts:
        verts.append(np.asarray(m.vertices))
        faces.append(np.asarray(m.faces) + off)
        off += len(m.vertices)
    return trimesh.Trimesh(vertices=np.concatenate(verts), faces=np.concatenate(faces), process=False)


@_shape(
    "plant",
    {
        "height_m": _pos("stem length"),
        "stem_radius_m": ParamSpec(float, default=0.003, min=0.0, min_exclusive=True, max=0.05),
        "leaves": ParamSpec(int, default=5, min=1, max=24),
        "leaf_length_m": ParamSpec(float, default=0.06, min=0.0, min_exclusive=True, max=1.0),
        "leaf_width_m": ParamSpec(float, default=0.025, min=0.0, min_exclusive=True, max=1.0),
        "seed": ParamSpec(int, default=0, min=0, max=2**63 - 1),
    },
    closed=True,
)
def _plant(p: dict[str, Any]) -> trimesh.Trimesh:
    """A plant-like cluster: a slightly bent stem (up = local -y) with ``leaves`` leaves at
    random heights and azimuths, each leaf's stalk end embedded in the stem."""
    rng = np.random.default_rng(p["seed"])
    h, rs = p["height_m"], p["stem_radius_m"]
    bend = rng.normal(size=2) * 0.08 * h

    def stem_curve(s):
        return np.stack([bend[0] * s**2, -(s - 0.5) * h, bend[1] * s**2], axis=1)

    parts = [_capped_tube(stem_curve, h, rs, 24, 10)]
    for _ in range(p["leaves"]):
        s = rng.uniform(0.35, 0.95)
        base = stem_curve(np.array([s]))[0]
        leaf = _leaf_mesh(p["leaf_length_m"] * rng.uniform(0.7, 1.2), p["leaf_width_m"] * rng.uniform(0.7, 1.2),
                          0.0015, rng.uniform(0.05, 0.3), 16, 12)
        r = _rotation([0, 1, 0], rng.uniform(0, 2 * math.pi)) @ _rotation([0, 0, 1], rng.uniform(0.2, 0.9))
        leaf.vertices = np.asarray(leaf.vertices) @ r.T + base
        parts.append(_finish_closed(leaf, "plant"))
    m = _concatenate(parts)
    m.vertices -= m.bounds.mean(axis=0)
    return _finish_closed(m, "plant")


@_shape(
    "container",
    {
        "radius_m": _pos("outer radius at the rim"),
        "height_m": _pos(),
        "taper": ParamSpec(float, default=0.8, min=0.3, max=1.0, doc="bottom radius / rim radius"),
        "wall_m": ParamSpec(float, default=0.004, min=0.0, min_exclusive=True, max=0.1),
        "sections": ParamSpec(int, default=48, min=8, max=256),
    },
    closed=True,
)
def _container(p: dict[str, Any]) -> trimesh.Trimesh:
    """A cup or bucket: a tapered cylinder open at the top (local -z) with walls and a bottom of
    thickness ``wall_m``; a closed solid (concave, self-occluding), centred on the origin."""
    rt, h, t = p["radius_m"], p["height_m"], p["wall_m"]
    rb = rt * p["taper"]
    if 2 * t >= min(rb, h):
        raise ConfigError(f"params.wall_m: {t!r} is too thick for radius {rb:g} m / height {h:g} m")
    r_in_b = rb + (rt - rb) * t / h - t
    # bottom at z = +h/2 (away from the cameras after a translation), rim at -h/2
    r = [0.0, rb, rt, rt - t, r_in_b, 0.0]
    z = [0.5 * h, 0.5 * h, -0.5 * h, -0.5 * h, 0.5 * h - t, 0.5 * h - t]
    return _finish_closed(_revolve(r, z, p["sections"]), "container")


def _box_at(extents: npt.ArrayLike, centre: npt.ArrayLike, rot: npt.NDArray[np.float64] | None = None) -> trimesh.Trimesh:
    m = trimesh.creation.box(extents=extents)
    v = np.asarray(m.vertices)
    if rot is not None:
        v = v @ rot.T
    return trimesh.Trimesh(vertices=v + np.asarray(centre), faces=np.asarray(m.faces), process=False)


@_shape(
    "box_stack",
    {
        "size_m": _pos("footprint size of the bottom box"),
        "count": ParamSpec(int, default=3, min=1, max=12),
        "seed": ParamSpec(int, default=0, min=0, max=2**63 - 1),
    },
    closed=True,
)
def _box_stack(p: dict[str, Any]) -> trimesh.Trimesh:
    """``count`` boxes stacked upwards (local -y), each resting on the one below, smaller or
    equal, shifted and turned about the vertical; sharp edges and planar faces."""
    rng = np.random.default_rng(p["seed"])
    s = p["size_m"]
    parts, y, foot = [], 0.0, s
    for _ in range(p["count"]):
        ex = foot * rng.uniform(0.6, 1.0)
        ez = foot * rng.uniform(0.6, 1.0)
        ey = s * rng.uniform(0.25, 0.6)
        shift = rng.uniform(-0.1, 0.1, size=2) * foot
        rot = _rotation([0, 1, 0], rng.uniform(-0.4, 0.4))
        # each box sinks 0.5 mm into the one below: no coincident faces (an exact contact would
        # leave two coplanar faces facing each other, and a crack where float rounding opens it)
        sink = 0.0 if not parts else min(5e-4, 0.1 * ey)
        parts.append(_box_at([ex, ey, ez], [shift[0], y + sink - 0.5 * ey, shift[1]], rot))
        y += sink - ey
        foot = min(ex, ez)
    m = _concatenate(parts)
    m.vertices -= m.bounds.mean(axis=0)
    return _finish_closed(m, "box_stack")


@_shape(
    "open_box",
    {
        "extents_m": ParamSpec(list, length=3, min=0.0, min_exclusive=True, max=100.0),
        "wall_m": ParamSpec(float, default=0.01, min=0.0, min_exclusive=True, max=0.2),
    },
    closed=True,
)
def _open_box(p: dict[str, Any]) -> trimesh.Trimesh:
    """A bin: outer extents (x, y, z), open towards local -z (faces the cameras after a
    translation), bottom at +z; five slabs of thickness ``wall_m`` touching face to face."""
    w, h, d = p["extents_m"]
    t = p["wall_m"]
    if 2 * t >= min(w, h) or t >= d:
        raise ConfigError(f"params.wall_m: {t!r} is too thick for extents {p['extents_m']}")
    dz = d - t
    zc = -0.5 * d + 0.5 * dz
    parts = [
        _box_at([w, h, t], [0, 0, 0.5 * d - 0.5 * t]),
        _box_at([t, h, dz], [-0.5 * w + 0.5 * t, 0, zc]),
        _box_at([t, h, dz], [0.5 * w - 0.5 * t, 0, zc]),
        _box_at([w - 2 * t, t, dz], [0, -0.5 * h + 0.5 * t, zc]),
        _box_at([w - 2 * t, t, dz], [0, 0.5 * h - 0.5 * t, zc]),
    ]
    return _finish_closed(_concatenate(parts), "open_box")


#: Limits for user mesh files when ``synth.limits.check_mesh_file`` is not available.
MESH_FILE_MAX_BYTES = 256 * 1024 * 1024
MESH_FILE_MAX_FACES = 2_000_000
MESH_FILE_SUFFIXES = (".obj", ".ply", ".stl", ".glb", ".gltf", ".off")


def check_mesh_file(path: str, max_bytes: int = MESH_FILE_MAX_BYTES, max_faces: int = MESH_FILE_MAX_FACES) -> trimesh.Trimesh | None:
    """Refuse a hostile or oversized mesh file: ``synth.limits.check_mesh_file`` when that module
    exists (it returns the loaded mesh), else a suffix and size check before parsing (None)."""
    from pathlib import Path

    try:
        from synth import limits  # written by another module owner; optional
    except ImportError:
        limits = None
    if limits is not None and hasattr(limits, "check_mesh_file"):
        loaded = limits.check_mesh_file(path, max_bytes, max_faces)
        return loaded if isinstance(loaded, trimesh.Trimesh) else None
    p = Path(path)
    if p.suffix.lower() not in MESH_FILE_SUFFIXES:
        raise ConfigError(f"params.path: {path!r} is not a mesh file ({', '.join(MESH_FILE_SUFFIXES)})")
    if not p.is_file():
        raise ConfigError(f"params.path: mesh file {path!r} does not exist")
    size = p.stat().st_size
    if size > max_bytes:
        raise ConfigError(f"params.path: {path!r} has {size} bytes, more than the limit {max_bytes}")


@_shape(
    "mesh_file",
    {
        "path": ParamSpec(str, doc="OBJ/PLY/STL/GLB file (absolute, or relative to the working directory)"),
        "size_m": _pos("largest bounding-box extent after scaling"),
    },
    closed=False,
)
def _mesh_file(p: dict[str, Any]) -> trimesh.Trimesh:
    """A user mesh loaded with trimesh (scenes flattened), centred on its bounding box and
    scaled uniformly so that its largest extent is ``size_m``. Watertight inputs get outward
    normals; others are kept as they are (not in CLOSED_SHAPE_KINDS)."""
    loaded = check_mesh_file(p["path"])
    if loaded is None:
        try:
            loaded = trimesh.load(p["path"], force="mesh", process=True)
        except Exception as exc:  # trimesh raises many types on malformed input
            raise ConfigError(f"params.path: cannot read mesh {p['path']!r}: {exc}") from None
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
        raise ConfigError(f"params.path: {p['path']!r} holds no triangles")
    if len(loaded.faces) > MESH_FILE_MAX_FACES:
        raise ConfigError(f"params.path: {p['path']!r} has {len(loaded.faces)} faces, more than {MESH_FILE_MAX_FACES}")
    v = np.asarray(loaded.vertices, dtype=np.float64)
    lo, hi = v.min(axis=0), v.max(axis=0)
    ext = float(np.max(hi - lo))
    if not (np.all(np.isfinite(v)) and ext > 0):
        raise ConfigError(f"params.path: {p['path']!r} has degenerate or non-finite vertices")
    m = trimesh.Trimesh(vertices=(v - 0.5 * (lo + hi)) * (p["size_m"] / ext), faces=np.asarray(loaded.faces), process=False)
    if m.is_watertight and m.is_winding_consistent and m.volume < 0:
        m.invert()
    return m
