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


#: The comment line of every PLY synth writes (how ``synth pointcloud`` recognises its own file).
PLY_COMMENT = "comment synth point cloud, rig frame (OpenCV axes), metres"


def write_ply(path: str | Path, xyz: npt.ArrayLike, rgb: npt.ArrayLike) -> None:
    """Binary little-endian PLY: one ``vertex`` element with ``x y z`` float32 and
    ``red green blue`` uchar (what Open3D, MeshLab and trimesh read)."""
    from synth.io.files import write_bytes

    p = np.asarray(xyz, dtype=np.float32)
    c = np.asarray(rgb, dtype=np.uint8)
    if p.ndim != 2 or p.shape[1] != 3 or c.shape != p.shape:
        raise ConfigError(f"write_ply {path}: expected xyz [N, 3] and rgb [N, 3], got {p.shape} and {c.shape}")
    rec = np.empty(len(p), dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("r", "u1"), ("g", "u1"), ("b", "u1")])
    rec["x"], rec["y"], rec["z"] = p[:, 0], p[:, 1], p[:, 2]
    rec["r"], rec["g"], rec["b"] = c[:, 0], c[:, 1], c[:, 2]
    header = (
        f"ply\nformat binary_little_endian 1.0\n{PLY_COMMENT}\n"
        f"element vertex {len(p)}\nproperty float x\nproperty float y\nproperty float z\n"
        "property uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n"
    )
    write_bytes(path, header.encode("ascii") + rec.tobytes())


def is_synth_ply(path: Path) -> bool:
    """Whether ``path`` is a PLY that :func:`write_ply` wrote (its header's comment line)."""
    try:
        with open(path, "rb") as f:
            head = f.read(200)
    except OSError:
        return False
    return head.startswith(b"ply\n") and PLY_COMMENT.encode("ascii") in head


def is_synth_colormap(path: Path) -> bool:
    """Whether ``path`` (a PNG, or its ``.png.json`` legend) is a colour-mapped image of
    :func:`colormap_png`: its JSON legend exists and names it."""
    side = path if path.suffix == ".json" else Path(f"{path}.json")
    try:
        data = json.loads(side.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return False
    png = side.with_suffix("")  # x.png.json -> x.png
    return isinstance(data, dict) and data.get("image") == png.name and {"quantity", "colormap"} <= set(data)


def robust_upper(values: np.ndarray) -> float:
    """Top of a colour scale of non-negative errors that outliers do not set: the median plus
    four robust standard deviations (1.4826 x the median absolute deviation, the standard
    deviation of a normal distribution), at most the 99th percentile; 1.0 when every error is 0.
    A few wild matches then show saturated instead of turning every other pixel dark.

    >>> round(robust_upper(np.array([1.0, 1.0, 2.0, 1000.0])), 4)  # 1.5 + 4 * 1.4826 * 0.5
    4.4652
    """
    v = np.asarray(values, dtype=np.float64)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return 1.0
    med = float(np.median(v))
    mad = float(np.median(np.abs(v - med)))
    hi = min(med + 4.0 * 1.4826 * mad, float(np.percentile(v, 99)))
    return hi if hi > 0 else 1.0


#: Width of the legend strip under a colour-mapped image (the image is padded to it when narrower).
LEGEND_WIDTH_PX = 360


def _legend(width: int, vmin: float, vmax: float, what: str, unit: str, saturated: bool) -> np.ndarray:
    """A colour bar with ticks, and a caption, uint8 RGB [H, width, 3]."""
    from synth.dataset.preview import FONT, colour_bar, nice_ticks

    span = vmax - vmin if vmax > vmin else 1.0
    labels = [((t - vmin) / span, f"{t:g}") for t in nice_ticks(vmin, vmax)]
    bar = colour_bar(width, cv2.COLORMAP_TURBO, labels)
    caption = np.full((18, width, 3), 255, np.uint8)
    text = f"{what} ({unit}); black: no value" + (f"; >= {vmax:.3g} {unit} saturated" if saturated else "")
    scale = 0.38
    while scale > 0.2 and cv2.getTextSize(text, FONT, scale, 1)[0][0] > width - 8:
        scale -= 0.02
    cv2.putText(caption, text, (4, 13), FONT, scale, (20, 20, 20), 1, cv2.LINE_AA)
    return np.concatenate([bar, caption], axis=0)


def colormap_png(path: str | Path, values: npt.ArrayLike, vmin: float, vmax: float, what: str, unit: str, *,
                 sidecar_path: str | Path | None = None, image_name: str | None = None) -> dict[str, Any]:
    """Write ``values`` colour-mapped (OpenCV TURBO, vmin -> dark blue, vmax -> dark red, values
    beyond the scale saturated; non-finite -> black) with its legend under it in the image (a
    colour bar with ticks in ``unit`` and a caption; the image is padded white on the right to
    :data:`LEGEND_WIDTH_PX` when narrower), and a JSON sidecar (``sidecar_path``, default
    ``<path>.json``) with the scale, naming the image ``image_name`` (default: the file's name);
    returns the sidecar data. The data occupy the top-left ``H x W`` pixels."""
    from synth.io.files import write_bytes, write_text
    from synth.io.text import json_text

    a = np.asarray(values, dtype=np.float64)
    ok = np.isfinite(a)
    span = vmax - vmin if vmax > vmin else 1.0
    t = np.zeros(a.shape, dtype=np.uint8)
    t[ok] = np.clip(np.rint((a[ok] - vmin) / span * 255.0), 0, 255).astype(np.uint8)
    rgb = np.ascontiguousarray(cv2.applyColorMap(t, cv2.COLORMAP_TURBO)[..., ::-1])
    rgb[~ok] = 0
    h, w = a.shape
    width = max(w, LEGEND_WIDTH_PX)
    legend = _legend(width, vmin, vmax, what, unit, bool(np.any(a[ok] > vmax)))
    canvas = np.full((h + legend.shape[0], width, 3), 255, np.uint8)
    canvas[:h, :w] = rgb
    canvas[h:] = legend
    ok_enc, png = cv2.imencode(".png", np.ascontiguousarray(canvas[..., ::-1]))
    if not ok_enc:
        raise OutputError(f"could not encode {path}")
    write_bytes(path, png.tobytes())
    side = {"image": image_name or Path(path).name, "quantity": what, "unit": unit, "colormap": "turbo (OpenCV COLORMAP_TURBO)",
            "vmin": float(vmin), "vmax": float(vmax), "black": "no value (no GT or no prediction)",
            "saturated_fraction": float(np.mean(a[ok] > vmax)) if ok.any() else 0.0,
            "data_hw": [int(h), int(w)], "legend": "in the image, under the data",
            "mean": float(a[ok].mean()) if ok.any() else None, "median": float(np.median(a[ok])) if ok.any() else None}
    write_text(sidecar_path or str(path) + ".json", json_text(side))
    return side
