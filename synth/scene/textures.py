"""Procedural texture masks and UV mappings (plain functions of plain parameters).

A textured material (:class:`synth.scene.spec.TextureSpec`) mixes two spectral reflectances
``ρ_a`` (mask 0) and ``ρ_b`` (mask 1) with a mono mask ``m(u, v)`` in [0, 1]: the BSDF is
``(1 - m)·f_a + m·f_b`` (Mitsuba ``blendbsdf``), physically exact and free of any RGB-to-spectrum
upsampling. The mask is one tile of a periodic pattern, generated here from ``(kind, seed,
resolution_px, duty)``, never stored as an image; the UVs are local coordinates divided by the
tile size ``period_m`` (so the texture is fixed to the object) and the tile repeats.

Mask kinds (:data:`TEXTURE_MASKS`): ``checker`` (2x2 cells, cell side = period/2), ``stripes``
(vertical bars, ``duty`` = fraction at 1), ``text`` (rows of random glyph-like blocks: a
repeated texture that fools passive matching), ``noise`` (tileable smooth value noise, binarised
at ``duty``... kept continuous in [0, 1]).
UV mappings (:data:`UV_MAPPINGS`): ``planar`` (local x, y), ``box`` (per face, the two local
axes across its dominant normal axis; faces get their own vertices), ``spherical`` (longitude,
latitude scaled by the mean radius: a seam at the -x meridian).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import numpy.typing as npt

from synth.registry import Registry

__all__ = ["TEXTURE_MASKS", "UV_MAPPINGS", "texture_mask", "mesh_uv"]

MaskFn = Callable[[np.random.Generator, int, float], npt.NDArray[np.float32]]
#: kind -> ``fn(rng, resolution_px, duty) -> float32 [R, R]`` in [0, 1], one periodic tile.
TEXTURE_MASKS: Registry[MaskFn] = Registry("texture kind")


@TEXTURE_MASKS.register("checker")
def _checker(rng: np.random.Generator, n: int, duty: float) -> npt.NDArray[np.float32]:
    i = np.arange(n) * 2 // n
    return ((i[:, None] + i[None, :]) % 2).astype(np.float32)


@TEXTURE_MASKS.register("stripes")
def _stripes(rng: np.random.Generator, n: int, duty: float) -> npt.NDArray[np.float32]:
    x = (np.arange(n) + 0.5) / n
    return np.broadcast_to((x < duty).astype(np.float32)[None, :], (n, n)).copy()


@TEXTURE_MASKS.register("text")
def _text(rng: np.random.Generator, n: int, duty: float) -> npt.NDArray[np.float32]:
    """Four lines of eight 'glyphs'; each glyph is a random 5x7 bit pattern on a 6x8 grid, the
    same set repeated along the line (repeated text fools passive matching)."""
    out = np.zeros((n, n), np.float32)
    glyphs = rng.uniform(size=(4, 7, 5)) < max(duty, 0.05)
    rows, cols = 4, 8
    cell_h, cell_w = n // rows, n // cols
    for r in range(rows):
        for c in range(cols):
            g = glyphs[(c + r) % 4]
            y0, x0 = r * cell_h, c * cell_w
            gh, gw = cell_h * 7 // 9, cell_w * 5 // 7
            ys = (np.arange(gh) * 7 // max(gh, 1))
            xs = (np.arange(gw) * 5 // max(gw, 1))
            out[y0 + cell_h // 9 : y0 + cell_h // 9 + gh, x0 + cell_w // 7 : x0 + cell_w // 7 + gw] = g[np.ix_(ys, xs)]
    return out


@TEXTURE_MASKS.register("noise")
def _noise(rng: np.random.Generator, n: int, duty: float) -> npt.NDArray[np.float32]:
    """Tileable smooth noise: a random Fourier series of low integer frequencies, mapped to
    [0, 1] with its ``duty`` quantile at 0.5."""
    y, x = np.mgrid[0:n, 0:n] / n
    acc = np.zeros((n, n))
    for fx in range(-4, 5):
        for fy in range(-4, 5):
            if fx == 0 and fy == 0:
                continue
            amp = rng.normal() / (fx * fx + fy * fy)
            acc += amp * np.cos(2 * math.pi * (fx * x + fy * y) + rng.uniform(0, 2 * math.pi))
    thr = np.quantile(acc, 1.0 - duty)
    s = np.std(acc) + 1e-12
    return (1.0 / (1.0 + np.exp(-(acc - thr) / (0.25 * s)))).astype(np.float32)


def texture_mask(kind: str, seed: int, resolution_px: int = 256, duty: float = 0.5) -> npt.NDArray[np.float32]:
    """One periodic tile ``float32 [R, R]`` in [0, 1] (row 0 = v = 0), deterministic."""
    fn = TEXTURE_MASKS.get_method(kind, key="texture.kind")
    return fn(np.random.default_rng(seed), int(resolution_px), float(duty))


UvFn = Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray]]
#: mapping -> ``fn(vertices_local [V, 3], faces [F, 3]) -> (vertices, faces, uv [V', 2] metres)``
UV_MAPPINGS: Registry[UvFn] = Registry("UV mapping")


@UV_MAPPINGS.register("planar")
def _planar(v: np.ndarray, f: np.ndarray):
    return v, f, v[:, :2].copy()


@UV_MAPPINGS.register("box")
def _box(v: np.ndarray, f: np.ndarray):
    tri = v[f]  # [F, 3, 3]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    axis = np.argmax(np.abs(n), axis=1)
    keep = np.array([[1, 2], [0, 2], [0, 1]])[axis]  # [F, 2]
    uv = np.take_along_axis(tri, keep[:, None, :], axis=2)  # [F, 3, 2]
    return tri.reshape(-1, 3), np.arange(3 * len(f)).reshape(-1, 3), uv.reshape(-1, 2)


@UV_MAPPINGS.register("spherical")
def _spherical(v: np.ndarray, f: np.ndarray):
    c = v - v.mean(axis=0)
    r = np.linalg.norm(c, axis=1)
    rm = float(np.mean(r)) or 1.0
    lon = np.arctan2(c[:, 2], c[:, 0])
    lat = np.arcsin(np.clip(c[:, 1] / np.maximum(r, 1e-12), -1, 1))
    return v, f, np.stack([lon * rm, lat * rm], axis=1)


def mesh_uv(vertices: np.ndarray, faces: np.ndarray, mapping: str, period_m: float, angle_deg: float = 0.0):
    """UVs in tiles: the mapping's metric coordinates rotated by ``angle_deg`` and divided by
    ``period_m``. Returns ``(vertices [V', 3], faces [F, 3], uv float [V', 2])``; ``box`` splits
    vertices per face."""
    v, f, uv = UV_MAPPINGS.get_method(mapping, key="texture.mapping")(np.asarray(vertices, float), np.asarray(faces))
    a = math.radians(angle_deg)
    rot = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    return v, f, (uv @ rot.T) / period_m
