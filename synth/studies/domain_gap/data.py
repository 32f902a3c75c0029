"""The study's datasets: renders (:func:`synth.dataset.generate.generate_dataset`) and sweeps
(:func:`synth.dataset.sweep.sweep_dataset`), called as library functions; the replicates'
training subsets; the nominal camera the factors read; content digests of every dataset."""

from __future__ import annotations

import hashlib
import json
import os
import time
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

from synth.errors import ConfigError
from synth.studies.domain_gap.factors import NominalCamera
from synth.studies.domain_gap.plan import StudyConfig
from synth.io.text import write_json, yaml_safe_load

#: Files of a sample that the digest of a dataset covers (what training and scoring read).
DIGEST_FILES = ("im0.png", "im1.png", "ppn0.png", "ppn1.png", "disp0.pfm", "mask0nocc.png", "mask0lit.png")


def resolve_config(path: str) -> Path:
    from synth.data import data_dir, preset_path

    p = Path(path)
    if not p.is_file():
        p = preset_path(path) or p
    if not p.is_file():
        raise ConfigError(f"study.generate_config: no file {path!r} (nor a preset in {data_dir('render_configs')})")
    return p


def num_samples(root: Path) -> int:
    m = root / "manifest.json"
    return int(json.loads(m.read_text(encoding="utf-8")).get("num_samples", 0)) if m.is_file() else 0


def render_sets(cfg: StudyConfig, seed: int, overrides: dict[str, Any]) -> list[str]:
    """``--set`` list of a render: the study's own, the render's overrides, the seed."""
    return [*cfg.generate_overrides, *(f"{k}={json.dumps(v, allow_nan=False)}" for k, v in overrides.items()), f"seed={seed}"]


def load_render_config(cfg: StudyConfig, seed: int, overrides: dict[str, Any]) -> Any:
    from synth.config import load_config

    return load_config(resolve_config(cfg.generate_config), render_sets(cfg, seed, overrides))


def generate(cfg: StudyConfig, out: Path, num: int, seed: int, overrides: dict[str, Any], progress: bool) -> dict[str, Any]:
    """Generate (or finish, when ``out`` holds a partial dataset) ``num`` samples of the study's
    config with ``overrides``; returns its record (``rendered_now``: samples Mitsuba rendered in
    this call)."""
    from synth.dataset.executors import ExecutorOptions
    from synth.dataset.generate import generate_dataset
    from synth.pipeline import GenerationContext

    before = num_samples(out)
    t0 = time.perf_counter()
    if before < num:
        ctx = GenerationContext.build(load_render_config(cfg, seed, overrides))
        summary = generate_dataset(ctx, out, num, resume=out.exists(), progress=progress,
                                   options=ExecutorOptions(workers=cfg.workers))
        if not summary.ok:
            raise ConfigError(f"study: generating {out} failed: {summary.failure_text('study')}")
    return {"seed": seed, "overrides": overrides, "num_samples": num_samples(out),
            "rendered_now": num_samples(out) - before, "seconds": round(time.perf_counter() - t0, 2)}


def sweep(source: Path, out: Path, settings: dict[str, Any], workers: int = 1, progress: bool = False) -> dict[str, Any]:
    """``synth sweep`` of ``source`` with ``settings`` (every key held at one value) into
    ``out``: one variant, ``out/v000``. Returns its record."""
    from synth.dataset.sweep import SWEEP_JSON, SweepAxis, make_plan, sweep_dataset

    axes = [SweepAxis(k, (v,)) for k, v in settings.items()] + [SweepAxis("export.write_raw", (False,))]
    t0 = time.perf_counter()
    sweep_dataset(source, out, make_plan(axes), resume=(out / SWEEP_JSON).is_file(), workers=workers, progress=progress)
    record = json.loads((out / SWEEP_JSON).read_text(encoding="utf-8"))
    root = out / record["variants"][0]["name"]
    return {"root": root, "settings": settings, "num_samples": num_samples(root),
            "seconds": round(time.perf_counter() - t0, 2)}


def all_folders(root: Path) -> list[Path]:
    """Every sample folder of a dataset (its splits' union), in name order."""
    from synth.train.samples import SPLIT_NAMES, read_split

    return sorted(f for s in SPLIT_NAMES for f in read_split(root, s))


def replicate_root(domain: Path, out: Path, seed: int, fraction: float) -> dict[str, Any]:
    """A dataset root for one replicate: ``out/samples`` links to the domain's samples,
    ``out/splits/train.txt`` holds a random ``fraction`` of the domain's training split (drawn
    from ``seed``, independent of anything else), ``val`` and ``test`` are the domain's. Written
    once; returns its record (the indices kept)."""
    lines = (domain / "splits" / "train.txt").read_text(encoding="utf-8").splitlines()
    lines = [ln for ln in lines if ln.strip()]
    keep = max(1, int(round(fraction * len(lines))))
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 17]))
    idx = sorted(int(i) for i in rng.choice(len(lines), size=keep, replace=False))
    record = {"domain": domain.name, "seed": int(seed), "fraction": fraction, "train_indices": idx, "of": len(lines)}
    if (out / "replicate.json").is_file():
        return json.loads((out / "replicate.json").read_text(encoding="utf-8"))
    (out / "splits").mkdir(parents=True, exist_ok=True)
    link = out / "samples"
    if not link.is_symlink():
        os.symlink(os.path.relpath(domain / "samples", out), link)
    (out / "splits" / "train.txt").write_text("".join(lines[i] + "\n" for i in idx), encoding="utf-8")
    for split in ("val", "test"):
        (out / "splits" / f"{split}.txt").write_text((domain / "splits" / f"{split}.txt").read_text(encoding="utf-8"),
                                                   encoding="utf-8")
    write_json(out / "replicate.json", record)
    return record


def dataset_digest(root: Path) -> str:
    """SHA-256 over :data:`DIGEST_FILES` of every sample (name and bytes), in sample order: two
    runs that render and sweep the same data give the same digest."""
    h = hashlib.sha256()
    for folder in all_folders(root):
        for name in DIGEST_FILES:
            p = folder / name
            if p.is_file():
                h.update(f"{folder.name}/{name}".encode())
                h.update(p.read_bytes())
    return h.hexdigest()


def read_nominal(root: Path, ratio_rendered: float) -> NominalCamera:
    """The nominal camera of a rendered dataset (first sample's calib and meta, the config)."""

    from synth.io import read_calib

    folder = sorted((root / "samples").iterdir())[0]
    calib = read_calib(folder / "calib.txt")
    conf = yaml_safe_load((root / "config.yaml").read_text(encoding="utf-8"))
    meta = json.loads((folder / "meta.json").read_text(encoding="utf-8"))
    cam = meta["cameras"][0]
    optics = cam["optics"]["config"]
    return NominalCamera(
        fx_px=float(calib["K0"][0, 0]), width_px=int(calib["width"]), height_px=int(calib["height"]),
        focal_length_mm=float(conf["rig"]["camera"]["focal_length_mm"]), f_number=float(optics["f_number"]),
        transmittance=float(optics["transmittance"]), focus_distance_m=float(optics["focus_distance_m"]),
        near_z_m=float(conf["scene"]["z_range_m"][0]), wb_gains=tuple(float(g) for g in cam["isp"]["white_balance"]["gains"]),
        sensor=dict(conf["camera"]["sensor"]), ambient_ratio_rendered=float(ratio_rendered))


def merge_settings(parts: Iterable[tuple[str, dict[str, Any]]], what: str = "study.target_factors") -> dict[str, Any]:
    """Union of several factors' settings; a key set twice to different values is an error."""
    out: dict[str, Any] = {}
    origin: dict[str, str] = {}
    for name, d in parts:
        for k, v in d.items():
            if k in out and out[k] != v:
                raise ConfigError(f"{what}: {name} sets {k}={v!r}, {origin[k]} set {out[k]!r}")
            out[k], origin[k] = v, name
    return out
