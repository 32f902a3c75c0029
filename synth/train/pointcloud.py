"""Disparity -> depth -> coloured point cloud (binary PLY), and depth / depth-error images.

With the Middlebury ``calib.txt`` of a sample (``cam0`` = K of the left camera, ``baseline`` in
mm, ``doffs`` = cx1 - cx0 in px), a left-view disparity d at pixel (u, v) gives

    Z = fx·B / (d + doffs),   X = (u - cx)·Z / fx,   Y = (v - cy)·Z / fy

in the rig frame (left camera, OpenCV axes: x right, y down, z forward), metres.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt

from synth.errors import ConfigError, OutputError


def disparity_to_depth(disp: npt.ArrayLike, calib: dict[str, Any]) -> np.ndarray:
    """float32 [H, W] depth Z in metres; +inf where the disparity is not finite or d + doffs <= 0."""
    d = np.asarray(disp, dtype=np.float64)
    fx = float(calib["K0"][0, 0])
    b_m = float(calib["baseline"]) / 1000.0
    den = d + float(calib["doffs"])
    ok = np.isfinite(den) & (den > 0)
    z = np.full(d.shape, np.inf)
    z[ok] = fx * b_m / den[ok]
    return z.astype(np.float32)


def disparity_to_points(
    disp: npt.ArrayLike, calib: dict[str, Any], valid: npt.ArrayLike | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """3-D points of the finite (and ``valid``) pixels.

    Returns
    -------
    (xyz, mask): float32 [N, 3] in metres, row-major pixel order; bool [H, W] of the pixels used.
    """
    z = disparity_to_depth(disp, calib)
    mask = np.isfinite(z)
    if valid is not None:
        mask &= np.asarray(valid, dtype=bool)
    K = np.asarray(calib["K0"], dtype=np.float64)
    v, u = np.nonzero(mask)
    zz = z[mask].astype(np.float64)
    x = (u - K[0, 2]) * zz / K[0, 0]
    y = (v - K[1, 2]) * zz / K[1, 1]
    return np.stack([x, y, zz], axis=1).astype(np.float32), mask


def write_ply(path: str | Path, xyz: npt.ArrayLike, rgb: npt.ArrayLike) -> None:
    """Binary little-endian PLY: one ``vertex`` element with ``x y z`` float32 and
    ``red green blue`` uchar (what Open3D, MeshLab and trimesh read)."""
    p = np.asarray(xyz, dtype=np.float32)
    c = np.asarray(rgb, dtype=np.uint8)
    if p.ndim != 2 or p.shape[1] != 3 or c.shape != p.shape:
        raise ConfigError(f"write_ply {path}: expected xyz [N, 3] and rgb [N, 3], got {p.shape} and {c.shape}")
    rec = np.empty(len(p), dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("r", "u1"), ("g", "u1"), ("b", "u1")])
    rec["x"], rec["y"], rec["z"] = p[:, 0], p[:, 1], p[:, 2]
    rec["r"], rec["g"], rec["b"] = c[:, 0], c[:, 1], c[:, 2]
    header = (
        "ply\nformat binary_little_endian 1.0\ncomment synth point cloud, rig frame (OpenCV axes), metres\n"
        f"element vertex {len(p)}\nproperty float x\nproperty float y\nproperty float z\n"
        "property uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n"
    )
    with open(path, "wb") as f:
        f.write(header.encode("ascii"))
        f.write(rec.tobytes())


def colormap_png(path: str | Path, values: npt.ArrayLike, vmin: float, vmax: float, what: str, unit: str, *,
                 sidecar_path: str | Path | None = None, image_name: str | None = None) -> dict[str, Any]:
    """Write ``values`` colour-mapped (OpenCV TURBO, vmin -> dark blue, vmax -> dark red; non-finite
    -> black) and a JSON sidecar (``sidecar_path``, default ``<path>.json``) with the scale, naming
    the image ``image_name`` (default: the file's name); returns the sidecar data."""
    a = np.asarray(values, dtype=np.float64)
    ok = np.isfinite(a)
    span = vmax - vmin if vmax > vmin else 1.0
    t = np.zeros(a.shape, dtype=np.uint8)
    t[ok] = np.clip(np.rint((a[ok] - vmin) / span * 255.0), 0, 255).astype(np.uint8)
    bgr = cv2.applyColorMap(t, cv2.COLORMAP_TURBO)
    bgr[~ok] = 0
    if not cv2.imwrite(str(path), bgr):
        raise OutputError(f"could not write {path}")
    side = {"image": image_name or Path(path).name, "quantity": what, "unit": unit, "colormap": "turbo (OpenCV COLORMAP_TURBO)",
            "vmin": float(vmin), "vmax": float(vmax), "black": "no value (no GT or no prediction)",
            "mean": float(a[ok].mean()) if ok.any() else None, "median": float(np.median(a[ok])) if ok.any() else None}
    Path(sidecar_path or str(path) + ".json").write_text(json.dumps(side, indent=2) + "\n", encoding="utf-8")
    return side
