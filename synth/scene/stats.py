"""Per-dataset scene statistics: material, shape and ambient distributions of scene specs."""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

from synth.scene.spec import SceneSpec, load_scene

__all__ = ["SceneStatistics", "scene_statistics", "dataset_scene_specs", "format_statistics"]


def _dist(values) -> dict[str, float] | None:
    if not len(values):
        return None
    a = np.asarray(values, float)
    return {"min": float(a.min()), "median": float(np.median(a)), "mean": float(a.mean()), "max": float(a.max())}


class SceneStatistics:
    """:func:`scene_statistics` one spec at a time (:meth:`add`, then :meth:`result`): a
    dataset's manifest is rebuilt without holding its scenes; what it keeps per scene is a few
    float64 values for the medians (``array('d')``, 8 bytes each)."""

    def __init__(self) -> None:
        from array import array

        self.kinds, self.roles, self.mats, self.sources, self.albedo, self.metals, self.textures = (
            Counter() for _ in range(7))
        self.illums, self.setups = Counter(), Counter()
        self.n_obj, self.ratios, self.mean_refl = array("d"), array("d"), array("d")
        self.num_scenes = 0

    def add(self, spec: SceneSpec) -> None:
        self.num_scenes += 1
        self.n_obj.append(sum(s.role == "object" for s in spec.shapes))
        for s in spec.shapes:
            self.kinds[s.kind] += 1
            self.roles[s.role] += 1
            m = s.material
            self.mats[m.kind] += 1
            parts = m.label.split(",")
            self.sources[parts[0].split(":")[0] or "unlabelled"] += 1
            self.albedo["dark" if "dark" in parts else "bright" if "bright" in parts else "as_drawn"] += 1
            if m.kind in ("roughconductor", "conductor"):
                self.metals[m.conductor] += 1
            else:
                wl = np.asarray(m.reflectance.wavelength_nm)
                grid = np.arange(400.0, 701.0, 10.0)
                self.mean_refl.append(float(np.mean(np.interp(grid, wl, m.reflectance.value))))
            self.textures[m.texture.kind if m.texture is not None else "none"] += 1
        self.illums[spec.ambient.illuminant] += 1
        self.setups["+".join(["constant"] * (spec.ambient.radiance_w_m2_sr_nm > 0)
                             + [li.kind for li in spec.ambient.lights]) or "off"] += 1
        if spec.ambient.ratio_to_projector is not None:
            self.ratios.append(spec.ambient.ratio_to_projector)

    def result(self) -> dict[str, Any]:
        srt = lambda c: dict(sorted(c.items()))  # noqa: E731
        n_obj = self.n_obj.tolist()
        return {
            "num_scenes": self.num_scenes,
            "objects_per_scene": _dist(n_obj),
            "shape_kinds": srt(self.kinds),
            "shape_roles": srt(self.roles),
            "material_kinds": srt(self.mats),
            "reflectance_sources": srt(self.sources),
            "albedo_classes": srt(self.albedo),
            "metals": srt(self.metals),
            "textures": srt(self.textures),
            "mean_reflectance_400_700nm": _dist(self.mean_refl),
            "illuminants": srt(self.illums),
            "ambient_setups": srt(self.setups),
            "ambient_ratio_to_projector": _dist(self.ratios),
        }


def scene_statistics(specs: Iterable[SceneSpec]) -> dict[str, Any]:
    """Summary (plain JSON data) of scene specs: counts per shape kind, layout-role,
    material kind, reflectance source, albedo class, metal, texture kind, illuminant and ambient
    setup, plus distributions of the object count, the ambient/projector ratio and the mean
    reflectance (over 400..700 nm) of object materials."""
    acc = SceneStatistics()
    for spec in specs:
        acc.add(spec)
    return acc.result()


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
