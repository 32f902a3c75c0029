"""Per-dataset scene statistics: material, shape and ambient distributions of scene specs."""

from __future__ import annotations

from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from synth.scene.spec import SceneSpec, load_scene

__all__ = ["scene_statistics", "dataset_scene_specs", "format_statistics"]


def _dist(values: list[float]) -> dict[str, float] | None:
    if not values:
        return None
    a = np.asarray(values, float)
    return {"min": float(a.min()), "median": float(np.median(a)), "mean": float(a.mean()), "max": float(a.max())}


def scene_statistics(specs: list[SceneSpec]) -> dict[str, Any]:
    """Summary (plain JSON data) of a list of scene specs: counts per shape kind, layout-role,
    material kind, reflectance source, albedo class, metal, texture kind, illuminant and ambient
    setup, plus distributions of the object count, the ambient/projector ratio and the mean
    reflectance (over 400..700 nm) of object materials."""
    kinds, roles, mats, sources, albedo, metals, textures = (Counter() for _ in range(7))
    illums, setups = Counter(), Counter()
    n_obj, ratios, mean_refl = [], [], []
    for spec in specs:
        n_obj.append(sum(s.role == "object" for s in spec.shapes))
        for s in spec.shapes:
            kinds[s.kind] += 1
            roles[s.role] += 1
            m = s.material
            mats[m.kind] += 1
            parts = m.label.split(",")
            sources[parts[0].split(":")[0] or "unlabelled"] += 1
            albedo["dark" if "dark" in parts else "bright" if "bright" in parts else "as_drawn"] += 1
            if m.kind in ("roughconductor", "conductor"):
                metals[m.conductor] += 1
            else:
                wl = np.asarray(m.reflectance.wavelength_nm)
                grid = np.arange(400.0, 701.0, 10.0)
                mean_refl.append(float(np.mean(np.interp(grid, wl, m.reflectance.value))))
            textures[m.texture.kind if m.texture is not None else "none"] += 1
        illums[spec.ambient.illuminant] += 1
        setups["+".join(["constant"] * (spec.ambient.radiance_w_m2_sr_nm > 0) + [li.kind for li in spec.ambient.lights]) or "off"] += 1
        if spec.ambient.ratio_to_projector is not None:
            ratios.append(spec.ambient.ratio_to_projector)
    srt = lambda c: dict(sorted(c.items()))  # noqa: E731
    return {
        "num_scenes": len(specs),
        "objects_per_scene": _dist(n_obj),
        "shape_kinds": srt(kinds),
        "shape_roles": srt(roles),
        "material_kinds": srt(mats),
        "reflectance_sources": srt(sources),
        "albedo_classes": srt(albedo),
        "metals": srt(metals),
        "textures": srt(textures),
        "mean_reflectance_400_700nm": _dist(mean_refl),
        "illuminants": srt(illums),
        "ambient_setups": srt(setups),
        "ambient_ratio_to_projector": _dist(ratios),
    }


def dataset_scene_specs(dataset_dir: str | Path) -> list[SceneSpec]:
    """Every ``samples/*/scene.yaml`` of a dataset (or ``*/scene.yaml``), sorted by path;
    temporary folders (``.tmp-*``) are skipped."""
    d = Path(dataset_dir)
    paths = sorted(p for p in list(d.glob("samples/*/scene.yaml")) + list(d.glob("*/scene.yaml"))
                   if not p.parent.name.startswith("."))
    return [load_scene(p) for p in paths]


def format_statistics(stats: dict[str, Any]) -> str:
    """Human-readable text of :func:`scene_statistics`."""
    lines = [f"scenes: {stats['num_scenes']}"]
    for key, value in stats.items():
        if key == "num_scenes":
            continue
        if isinstance(value, dict) and value and all(isinstance(v, int) for v in value.values()):
            total = sum(value.values())
            body = ", ".join(f"{k} {v} ({100.0 * v / total:.0f}%)" for k, v in sorted(value.items(), key=lambda kv: -kv[1]))
            lines.append(f"{key}: {body}")
        elif isinstance(value, dict):
            lines.append(f"{key}: " + ", ".join(f"{k} {v:.4g}" for k, v in value.items()))
        else:
            lines.append(f"{key}: {value}")
    return "\n".join(lines)
