"""Re-verifying what ``synth generate`` (or a sweep) wrote: every file of a sample folder present,
readable with synth's own readers and consistent with the others (:func:`check_sample`), and the
dataset's manifest and error records (:func:`check_dataset`). ``synth check`` prints these
problems; ``synth sweep`` refuses a damaged source with them before it links anything.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from synth.errors import ConfigError, InputFileError
from synth.io.text import read_json_mapping, yaml_safe_load


def dataset_export_config(out_dir: Path) -> dict[str, Any]:
    """The ``export`` section of a dataset's ``dataset.json`` (which files its samples hold)."""
    ds = out_dir / "dataset.json"
    if not out_dir.is_dir():
        raise ConfigError(f"{out_dir}: not a folder (expected a synth dataset)")
    if not ds.exists():
        raise ConfigError(f"{out_dir} is not a synth dataset (no dataset.json); make one with `synth generate`")
    info = read_json_mapping(ds, "synth dataset.json")
    export = (info.get("config") or {}).get("export") if isinstance(info.get("config"), dict) else None
    if not isinstance(export, dict):
        raise InputFileError(f"{ds}: no config.export section; the file is incomplete or not written by synth")
    return dict(export)


#: Relative tolerance of ``disparity == fx * B / Z`` (float32 arithmetic).
DISPARITY_RTOL = 1e-5


def expected_files(export: dict[str, Any]) -> list[str]:
    """The files of a sample folder under the dataset's ``export`` config."""
    names = ["meta.json", "calib.txt", "scene.yaml"]
    for i in (0, 1):
        names += [f"im{i}.png", f"disp{i}.pfm", f"depth{i}.exr", f"mask{i}nocc.png", f"mask{i}lit.png"]
        if export.get("write_normals", True):
            names.append(f"normal{i}.exr")
        if export.get("write_linear_passes", True):
            names += [f"proj{i}.exr", f"amb{i}.exr"]
        if export.get("write_raw", True):
            names.append(f"raw{i}.png")
        if export.get("write_ppn", True):
            names += [f"ppn{i}.png", f"ppn{i}.exr"]
    return names


def _native_factor(meta: dict[str, Any], camera: int) -> int:
    """Native pixels per image pixel of camera ``camera``'s raw mosaic (meta.json's
    ``cameras[i].sensor.mosaic.native_factor``; 1 in datasets from before it was recorded)."""
    try:
        return int(meta["cameras"][camera]["sensor"]["mosaic"]["native_factor"])
    except (KeyError, TypeError, IndexError, ValueError):
        return 1


def check_sample(folder: Path, export: dict[str, Any], skip: frozenset[str] = frozenset()) -> list[str]:
    """Problems of one complete sample folder (empty when it is sound); the files named in
    ``skip`` are not looked at (a sweep writes the images anew, so it checks only the rest)."""
    from synth.io import read_calib, read_exr, read_pfm, read_png

    problems: list[str] = []
    names = [n for n in expected_files(export) if n not in skip]
    missing = [n for n in names if not (folder / n).is_file()]
    if missing:
        problems.append(f"missing files: {', '.join(missing)}")
    try:
        meta = read_json_mapping(folder / "meta.json", "sample meta.json")
        w, h = int(meta["rig"]["width_px"]), int(meta["rig"]["height_px"])
        fx = float(np.asarray(meta["rig"]["K0"])[0][0])
        baseline_m = float(meta["rig"]["baseline_m"])
    except InputFileError as exc:
        return problems + [f"meta.json unreadable: {' '.join(str(exc).split())[:200]}"]
    except (ValueError, KeyError, TypeError, IndexError) as exc:
        return problems + [f"meta.json incomplete ({type(exc).__name__}: {exc})"]
    if str(meta.get("index")) != str(int(folder.name)):
        problems.append(f"meta.json index {meta.get('index')!r} does not match the folder name")
    chk = (meta.get("ground_truth") or {}).get("check") or {}
    err, tol = chk.get("max_reprojection_error_px"), chk.get("tolerance_px")
    if not chk.get("passed") or err is None or tol is None or not (float(err) <= float(tol)):
        problems.append(f"GT check figure {err!r} px is not within its tolerance {tol!r} px (passed={chk.get('passed')!r})")

    arrays: dict[str, Any] = {}

    def load(name: str, reader: Callable[[Path], Any]) -> Any:
        if not (folder / name).is_file():
            return None
        try:
            arrays[name] = reader(folder / name)
        except Exception as exc:  # noqa: BLE001 - any reader failure is a corrupt file to report
            problems.append(f"{name}: unreadable ({type(exc).__name__}: {' '.join(str(exc).split())[:200]})")
            return None
        return arrays[name]

    for name in names:
        if name.endswith(".png"):
            im = load(name, read_png)
            if im is None:
                continue
            want = (h, w, 3) if name.startswith(("im", "ppn")) else (h, w)
            if name.startswith("raw"):  # the sensor's mosaic: at the native pitch, b x b pixels per image pixel
                want = (h * _native_factor(meta, int(name[3])), w * _native_factor(meta, int(name[3])))
            dtype = np.uint16 if name.startswith("raw") else np.uint8
            if im.shape != want or im.dtype != dtype:
                problems.append(f"{name}: {im.dtype}{list(im.shape)}, expected {np.dtype(dtype)}{list(want)}")
            elif name.startswith("mask") and not set(np.unique(im).tolist()) <= {0, 255}:
                problems.append(f"{name}: values other than 0/255")
        elif name.endswith(".exr"):
            chans = load(name, read_exr)
            for ch, a in (chans or {}).items():
                if a.shape[:2] != (h, w):
                    problems.append(f"{name}: channel {ch} is {list(a.shape)}, expected {h}x{w}")
                n_nan = int(np.isnan(a).sum())
                if n_nan:
                    problems.append(f"{name}: {n_nan} NaN values in channel {ch}")
        elif name.endswith(".pfm"):
            d = load(name, read_pfm)
            if d is None:
                continue
            if d.shape != (h, w):
                problems.append(f"{name}: shape {list(d.shape)}, expected [{h}, {w}]")
                continue
            if np.isnan(d).any():
                problems.append(f"{name}: {int(np.isnan(d).sum())} NaN values")
            fin = np.isfinite(d)
            if np.any(np.isinf(d) & (d < 0)):
                problems.append(f"{name}: -inf values (no-GT pixels must be +inf)")
            if np.any(d[fin] <= 0):
                problems.append(f"{name}: {int((d[fin] <= 0).sum())} non-positive finite disparities")
    for i in (0, 1):
        d, z = arrays.get(f"disp{i}.pfm"), (arrays.get(f"depth{i}.exr") or {}).get("Z")
        nocc = arrays.get(f"mask{i}nocc.png")
        if d is None or d.shape != (h, w):
            continue
        fin = np.isfinite(d)
        if nocc is not None and nocc.shape == (h, w):
            bad = (nocc == 255) & ~fin
            if bad.any():
                problems.append(f"disp{i}.pfm: {int(bad.sum())} non-occluded pixels (mask{i}nocc) without a finite disparity")
        if z is not None and z.shape == (h, w):
            surface = np.isfinite(z)
            if np.any(~fin & surface):
                problems.append(f"disp{i}.pfm: {int((~fin & surface).sum())} pixels are +inf/NaN where depth{i}.exr has a surface")
            if np.any(fin & ~surface):
                problems.append(f"disp{i}.pfm: {int((fin & ~surface).sum())} finite pixels where depth{i}.exr has no surface")
            both = fin & surface
            if both.any():
                with np.errstate(divide="ignore", invalid="ignore"):
                    want = fx * baseline_m / z[both].astype(np.float64)
                rel = np.abs(d[both] - want) / np.maximum(np.abs(want), 1e-12)
                if not np.all(rel <= DISPARITY_RTOL):
                    problems.append(f"disp{i}.pfm: disparity != fx*B/Z (worst relative error {float(np.nanmax(rel)):.3g})")
    if (folder / "scene.yaml").is_file():
        from synth.scene.spec import load_scene

        try:
            load_scene(folder / "scene.yaml")
        except ConfigError as exc:
            problems.append(f"scene.yaml: unreadable ({' '.join(str(exc).split())[:200]})")
    calib = load("calib.txt", read_calib)
    if calib is not None:
        if (calib.get("width"), calib.get("height")) != (w, h):
            problems.append(f"calib.txt: {calib.get('width')}x{calib.get('height')} px, meta says {w}x{h}")
        if abs(float(calib.get("baseline", np.nan)) - baseline_m * 1000.0) > 1e-6 * max(1.0, baseline_m * 1000.0):
            problems.append(f"calib.txt: baseline {calib.get('baseline')} mm, meta says {baseline_m * 1000.0} mm")
    return problems


def check_pattern_files(root: Path) -> list[str]:
    """Problems of a dataset's pattern files (``pattern.png``, ``pattern_phase.exr``/``.npy``,
    ``pattern.yaml``) against the pattern its ``dataset.json`` config makes: a pattern written
    over them (``synth pattern --out DATASET`` of another config) is found here, not by the
    networks trained on images of the true one."""

    from synth.config import config_from_dict
    from synth.io import read_exr, read_png
    from synth.rig.pattern import make_pattern, rgb_to_uint8

    ds = root / "dataset.json"
    try:
        cfg = config_from_dict(read_json_mapping(ds, "synth dataset.json")["config"], str(ds))
    except (ConfigError, KeyError, TypeError) as exc:
        return [f"dataset: cannot rebuild the pattern from {ds}: {' '.join(str(exc).split())[:200]}"]
    pattern = make_pattern(cfg.pattern, cfg.rig.projector.response)
    problems: list[str] = []

    def differs(name: str, same: Callable[[Path], bool]) -> None:
        p = root / name
        if not p.is_file():
            problems.append(f"dataset: {name} is missing (the pattern of the config; `synth generate --resume` "
                            f"writes it again)")
            return
        try:
            ok = same(p)
        except Exception as exc:  # noqa: BLE001 - any reader failure is a corrupt file to report
            problems.append(f"dataset: {name} unreadable ({type(exc).__name__}: {' '.join(str(exc).split())[:160]})")
            return
        if not ok:
            problems.append(f"dataset: {name} does not match the pattern of the dataset's config (written over by "
                            f"another pattern?); the images were rendered with the config's pattern")

    phase = np.asarray(pattern.phase_rad, dtype=np.float32)
    differs("pattern_phase.npy", lambda p: np.array_equal(np.load(p, allow_pickle=False), phase))
    differs("pattern_phase.exr", lambda p: np.array_equal(read_exr(p)["phase"], phase))
    differs("pattern.png", lambda p: np.array_equal(read_png(p), rgb_to_uint8(pattern.rgb)))
    differs("pattern.yaml", lambda p: yaml_safe_load(p.read_text(encoding="utf-8"))
            == pattern.config.model_dump(mode="json"))
    return problems


def missing_listed_samples(root: Path) -> list[str]:
    """Sample folders ``manifest.json`` lists that are not complete on disk (deleted, or a
    ``meta.json`` removed); empty when the dataset has no manifest. An unreadable manifest is an
    :class:`~synth.errors.InputFileError`."""
    from synth.dataset.writer import existing_samples

    path = Path(root) / "manifest.json"
    if not path.exists():
        return []
    manifest = read_json_mapping(path, "dataset manifest.json")
    records = manifest.get("samples")
    if not isinstance(records, list) or not all(isinstance(r, dict) and isinstance(r.get("name"), str) for r in records):
        raise InputFileError(f"{path}: no list of samples with names; the file is incomplete or not written by synth")
    on_disk = {p.name for p in existing_samples(Path(root)).values()}
    return sorted(r["name"] for r in records if r["name"] not in on_disk)


def require_listed_samples(root: Path, command: str) -> None:
    """Refuse a dataset whose manifest lists samples that are missing: working on the rest would
    give a partial result that looks whole (exit code 2, naming the samples)."""
    missing = missing_listed_samples(root)
    if missing:
        shown = ", ".join(missing[:5]) + (f" (and {len(missing) - 5} more)" if len(missing) > 5 else "")
        raise InputFileError(f"{Path(root) / 'manifest.json'}: lists {len(missing)} sample(s) that are missing from "
                             f"{Path(root) / 'samples'}: {shown}; synth {command} works on whole datasets only: make "
                             f"them again with `synth generate --resume` (a sweep variant: `synth sweep --resume`); "
                             f"`synth check {root}` lists every problem")


def check_dataset(out_dir: Path) -> tuple[int, list[str]]:
    """(number of complete samples checked, problems as ``"NNNNNN: what"`` / ``"dataset: what"``)."""
    from synth.dataset.executors import ERRORS_DIR
    from synth.dataset.writer import SAMPLES_DIR, existing_samples

    export = dataset_export_config(out_dir)
    problems: list[str] = []
    samples = existing_samples(out_dir)
    sdir = out_dir / SAMPLES_DIR
    if sdir.is_dir():
        for p in sorted(sdir.iterdir()):
            if p.name.isdigit() and p.name not in {f.name for f in samples.values()}:
                problems.append(f"{p.name}: incomplete sample folder (no meta.json)")
            elif not p.name.isdigit() and not p.name.startswith(".tmp-"):
                problems.append(f"dataset: unexpected entry samples/{p.name}")
    for _index, folder in sorted(samples.items()):
        problems += [f"{folder.name}: {msg}" for msg in check_sample(folder, export)]
    try:
        manifest = read_json_mapping(out_dir / "manifest.json", "dataset manifest.json")
        listed = {r["name"] for r in manifest["samples"]}
        on_disk = {f.name for f in samples.values()}
        if listed != on_disk:
            extra, absent = sorted(listed - on_disk), sorted(on_disk - listed)
            problems.append(f"dataset: manifest.json differs from the sample folders (listed but absent: {extra}; "
                            f"present but unlisted: {absent}); rebuild it with `synth generate --resume`")
        if manifest.get("num_samples") != len(listed):
            problems.append(f"dataset: manifest.json num_samples {manifest.get('num_samples')} != {len(listed)} entries")
    except InputFileError as exc:
        problems.append(f"dataset: manifest.json unreadable: {' '.join(str(exc).split())[:200]}")
    except (ValueError, KeyError, TypeError) as exc:
        problems.append(f"dataset: manifest.json incomplete ({type(exc).__name__}: {exc})")
    problems += check_pattern_files(out_dir)
    errs = out_dir / ERRORS_DIR
    if errs.is_dir():
        for e in sorted(errs.glob("*.txt")):
            problems.append(f"{e.stem}: failed during generation (see {e})")
    return len(samples), problems
