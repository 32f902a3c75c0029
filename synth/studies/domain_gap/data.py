"""The study's datasets: renders (:func:`synth.dataset.generate.generate_dataset`) and sweeps
(:func:`synth.dataset.sweep.sweep_dataset`), called as library functions."""

from __future__ import annotations

import json
import time
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from synth.errors import ConfigError
from synth.studies.domain_gap.factors import NominalCamera
from synth.studies.domain_gap.plan import RENDER_CONFIGS, StudyConfig


# Datasets: renders and sweeps
# --------------------------------------------------------------------------------------------


def _resolve_config(path: str) -> Path:
    p = Path(path)
    if not p.is_file() and (RENDER_CONFIGS / p).is_file():
        p = RENDER_CONFIGS / p
    if not p.is_file():
        raise ConfigError(f"study.generate_config: no file {path!r} (nor in {RENDER_CONFIGS})")
    return p


def _num_samples(root: Path) -> int:
    m = root / "manifest.json"
    return int(json.loads(m.read_text(encoding="utf-8")).get("num_samples", 0)) if m.is_file() else 0


def generate(cfg: StudyConfig, out: Path, num: int, seed: int, overrides: dict[str, Any], progress: bool) -> dict[str, Any]:
    """Generate (or finish, when ``out`` holds a partial dataset) ``num`` samples of the study's
    config with ``overrides``; returns its record (``rendered_now``: samples Mitsuba rendered in
    this call)."""
    from synth.config import load_config
    from synth.dataset.executors import ExecutorOptions
    from synth.dataset.generate import generate_dataset
    from synth.pipeline import GenerationContext

    before = _num_samples(out)
    t0 = time.perf_counter()
    if before < num:
        sets = [*cfg.generate_overrides, *(f"{k}={json.dumps(v)}" for k, v in overrides.items()), f"seed={seed}"]
        ctx = GenerationContext.build(load_config(_resolve_config(cfg.generate_config), sets))
        summary = generate_dataset(ctx, out, num, resume=out.exists(), progress=progress,
                                   options=ExecutorOptions(workers=cfg.workers))
        if not summary.ok:
            raise ConfigError(f"study: generating {out} failed: {summary.failure_text('study')}")
    return {"dataset": str(out), "seed": seed, "overrides": overrides, "num_samples": _num_samples(out),
            "rendered_now": _num_samples(out) - before, "seconds": round(time.perf_counter() - t0, 2)}


def sweep(source: Path, out: Path, settings: dict[str, Any], workers: int = 1, progress: bool = False) -> dict[str, Any]:
    """``synth sweep`` of ``source`` with ``settings`` (every key held at one value) into
    ``out``: one variant, ``out/v000``. Returns its record."""
    from synth.dataset.sweep import SWEEP_JSON, SweepAxis, make_plan, sweep_dataset

    axes = [SweepAxis(k, (v,)) for k, v in settings.items()] + [SweepAxis("export.write_raw", (False,))]
    t0 = time.perf_counter()
    sweep_dataset(source, out, make_plan(axes), resume=(out / SWEEP_JSON).is_file(), workers=workers, progress=progress)
    record = json.loads((out / SWEEP_JSON).read_text(encoding="utf-8"))
    root = out / record["variants"][0]["name"]
    return {"dataset": str(root), "source": str(source), "settings": settings, "num_samples": _num_samples(root),
            "seconds": round(time.perf_counter() - t0, 2)}


def all_folders(root: Path) -> list[Path]:
    from synth.train.samples import SPLIT_NAMES, read_split

    return sorted(f for s in SPLIT_NAMES for f in read_split(root, s))


def read_nominal(root: Path, near_z_m: float) -> NominalCamera:
    """The nominal camera of a rendered dataset (first sample's calib and meta, the config)."""
    import yaml

    from synth.io import read_calib

    folder = sorted((root / "samples").iterdir())[0]
    calib = read_calib(folder / "calib.txt")
    conf = yaml.safe_load((root / "config.yaml").read_text(encoding="utf-8"))
    meta = json.loads((folder / "meta.json").read_text(encoding="utf-8"))
    cam = meta["cameras"][0]
    optics = cam["optics"]["config"]
    return NominalCamera(
        fx_px=float(calib["K0"][0, 0]), width_px=int(calib["width"]), height_px=int(calib["height"]),
        focal_length_mm=float(conf["rig"]["camera"]["focal_length_mm"]), f_number=float(optics["f_number"]),
        transmittance=float(optics["transmittance"]), focus_distance_m=float(optics["focus_distance_m"]),
        near_z_m=near_z_m, wb_gains=tuple(float(g) for g in cam["isp"]["white_balance"]["gains"]),
        sensor=dict(conf["camera"]["sensor"]))


def merge_settings(parts: Iterable[tuple[str, dict[str, Any]]]) -> dict[str, Any]:
    """Union of several factors' settings; a key set twice to different values is an error."""
    out: dict[str, Any] = {}
    origin: dict[str, str] = {}
    for name, d in parts:
        for k, v in d.items():
            if k in out and out[k] != v:
                raise ConfigError(f"study.target_factors: {name} sets {k}={v!r}, {origin[k]} set {out[k]!r}")
            out[k], origin[k] = v, name
    return out


def _near_z(root: Path) -> float:
    import yaml

    conf = yaml.safe_load((root / "config.yaml").read_text(encoding="utf-8"))
    return float(conf["scene"]["z_range_m"][0])
