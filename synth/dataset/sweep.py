"""Sweeps: render once, develop many.

A sweep re-runs only the camera stages (sensor -> ISP -> PPN, :func:`synth.camera.pipeline.
develop_pair`) over the linear passes a dataset stored (``proj{i}.exr``, ``amb{i}.exr``), once per
*variant* (one set of parameter values). It never calls Mitsuba, and a variant equals, bit for
bit, what ``synth generate`` writes with the variant's effective config and the same seeds
(the noise streams come from each sample's ``seed`` in its meta.json).

Output layout::

    OUT/sweep.json                    the source, the axes and every variant (name, parameters)
    OUT/v000/                         one complete dataset per variant:
        dataset.json, config.yaml     the variant's effective config
        manifest.json, splits/        rebuilt with :func:`synth.dataset.writer.rebuild_manifest`
        pattern.png ...               links to (or copies of) the source's pattern files
        samples/NNNNNN/               im*, raw*, ppn* (png + exr) and meta.json written anew;
                                      every other file (disp*, depth*, masks, calib.txt,
                                      normal*, proj*/amb*, scene.yaml) a relative symlink to the
                                      source sample (``--copy-gt``: a copy)

Each variant's ``meta.json`` is the source sample's meta with the camera section recomputed,
``config`` replaced by the variant's full effective config and a ``sweep`` section holding the
swept values (as given and as resolved to config paths).

Sweep keys
----------
Short aliases map to config paths (:data:`SWEEP_ALIASES`); full paths work too and behave
exactly like ``synth generate --set``:

=====================  ==========================================================================
``sensor.X``           ``camera.sensor.X`` (both cameras: the right copies the left unless the
                       config sets ``camera.sensor_right``, which then gets X too)
``sensor_right.X``     the right camera only (``camera.sensor_right``, first materialised as the
                       effective right sensor: the left one with ``serial + 1``)
``isp.X``              ``camera.isp.X`` (and ``camera.isp_right.X`` when set); ``isp_right.X``
``ppn.X``              ``ppn.X``
``ambient.level``      ``sensor.ambient_level``  (scale of the ambient pass)
``projector.gain``     ``sensor.projector_gain`` (scale of the projector pass)
``camera.*``           any camera key, e.g. ``camera.sensor.exposure_s``, ``camera.wb_illuminant``
``export.write_raw``   / ``export.write_ppn``: which image files the variant writes
=====================  ==========================================================================

Knobs that change the geometry or the rendered spectra (``rig.*``, ``pattern.*``, ``scene.*``,
``render.*``, ``seed``, the ambient illuminant) are refused with a :class:`ConfigError` that
points at ``synth generate`` (exit code 2).

Values
------
On the command line, ``--set KEY=V1,V2,...``: the values are split at top-level commas (not
inside ``[]``, ``{}`` or quotes) and each is YAML-parsed, so ``0.05``, ``true``, ``null`` and
``[1,0,0]`` work (``isp.wb_gains=[1,1,1],[2,1,1]`` is two values).

Grid files (``--grid FILE``) are a YAML mapping of dotted sweep keys to lists of values, plus
three optional settings::

    mode: grid            # grid (default): every combination; random: `random` draws of them
    random: 8             # number of variants drawn in random mode
    seed: 0               # seed of the random draws (grid points without replacement)
    sensor.crosstalk: [0.0, 0.05, 0.1]
    isp.demosaic: [bilinear, ea]
    isp.wb_gains: [[1, 1, 1], [2, 1, 1]]   # a list-valued knob: a list of lists
    ambient.level: 2.0                     # a scalar: one value (held fixed)

``--set`` axes are added to the file's (replacing an axis with the same key); ``--random K`` and
``--seed S`` override the file's settings. Grid variants are ordered with the last key varying
fastest; random variants are the drawn grid points in grid order.
"""

from __future__ import annotations

import contextlib
import copy
import difflib
import json
import math
import os
import shutil
import sys
import time
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import yaml

import synth
from synth.config import (
    CameraPipelineConfig,
    GenerateConfig,
    config_from_dict,
    config_to_dict,
    save_config,
    set_path,
)
from synth.config_base import RENDER, Acts, ActsAt, marker_at, sweepable_paths
from synth.errors import ConfigError, SynthError
from synth.io.text import json_text, yaml_safe_load

SWEEP_FORMAT_VERSION = 1
SWEEP_JSON = "sweep.json"

#: Files of a sample folder that depend on the camera stages: written anew for every variant.
#: Everything else in a source sample (except meta.json) is linked or copied.
IMAGE_FILES = ("im{i}.png", "raw{i}.png", "ppn{i}.png", "ppn{i}.exr")
#: Files at a dataset root that belong to the dataset itself (not linked into a variant).
DATASET_OWN_FILES = ("dataset.json", "config.yaml", "manifest.json", SWEEP_JSON)

GENERATE_HINT = (
    "needs synth generate: it changes the geometry or the rendered passes, which a sweep reuses; "
    "render a new dataset with `synth generate --set {key}=...` instead"
)
DATASET_HINT = (
    "it shapes the source dataset (what is stored and how), not the images a variant develops; "
    "use `synth generate --set {key}=...`"
)

Path_ = tuple[str, ...]


class SweepError(SynthError):
    """A sweep cannot run as asked (output folder in use, source sample unreadable, ...)."""


# --------------------------------------------------------------------------------------------
# Keys: aliases -> config paths
# --------------------------------------------------------------------------------------------


def _get(data: Mapping[str, Any], path: Path_) -> Any:
    cur: Any = data
    for p in path:
        if not isinstance(cur, Mapping) or p not in cur:
            return None
        cur = cur[p]
    return cur


def _set(data: dict[str, Any], path: Path_, value: Any, key: str) -> None:
    """``data[path] = value``, creating missing sections (as ``synth generate --set`` does)."""
    set_path(data, path, copy.deepcopy(value), f"sweep key {key}")


Stage = Literal["sensor", "isp", "optics"]


def _materialise_right(data: dict[str, Any], stage: Stage) -> None:
    """Make ``camera.<stage>_right`` explicit (the effective right camera) before changing it."""
    cam = data.setdefault("camera", {})
    if cam.get(f"{stage}_right") is not None:
        return
    try:
        pipeline = CameraPipelineConfig.model_validate(cam)
    except Exception:  # noqa: BLE001 - the full validation of the variant reports it with key paths
        cam[f"{stage}_right"] = copy.deepcopy(cam.get(stage) or {})
        return
    right = {"sensor": pipeline.sensors, "isp": pipeline.isps, "optics": pipeline.lenses}[stage]()[1]
    cam[f"{stage}_right"] = right.model_dump(mode="json")


def _both(stage: Stage) -> Callable[[str, dict[str, Any]], list[Path_]]:
    def resolve(rest: str, data: dict[str, Any]) -> list[Path_]:
        paths = [("camera", stage, *rest.split("."))]
        if _get(data, ("camera", f"{stage}_right")) is not None:
            paths.append(("camera", f"{stage}_right", *rest.split(".")))
        return paths

    return resolve


def _right(stage: Stage) -> Callable[[str, dict[str, Any]], list[Path_]]:
    def resolve(rest: str, data: dict[str, Any]) -> list[Path_]:
        _materialise_right(data, stage)
        return [("camera", f"{stage}_right", *rest.split("."))]

    return resolve


def _ppn(rest: str, data: dict[str, Any]) -> list[Path_]:
    return [("ppn", *rest.split("."))]


def _fixed(field_name: str, generate_what: str) -> Callable[[str, dict[str, Any]], list[Path_]]:
    """``ambient.level`` / ``projector.gain``: one sensor scale; any other sub-key is refused."""

    def resolve(rest: str, data: dict[str, Any]) -> list[Path_]:
        if rest != field_name.split("_")[-1]:
            raise ConfigError(
                f"sweep key {generate_what}.{rest}: cannot be swept; only {generate_what}."
                f"{field_name.split('_')[-1]} scales a stored pass. The {generate_what} "
                f"{'spectrum and illuminant are' if generate_what == 'ambient' else 'optics and pattern are'} "
                f"part of the render: use `synth generate`"
            )
        return _both("sensor")(field_name, data)

    return resolve


def _projector(rest: str, data: dict[str, Any]) -> list[Path_]:
    """``projector.gain`` (the projector pass's scale), ``projector.response.gain`` and
    ``projector.sequence.*`` (per-primary, after the render); the rest of the projector
    (its response curve, lens, pattern) is rendered."""
    if rest == "gain":
        return _both("sensor")("projector_gain", data)
    full = ("rig", "projector", *rest.split("."))
    if _acts_after_render(full):
        return [full]
    after = sorted(k.removeprefix("rig.") for k in sweepable_keys() if k.startswith("rig.projector."))
    raise ConfigError(
        f"sweep key projector.{rest}: cannot be swept; needs synth generate: the projector's response curve, "
        f"black level, lens and pattern are part of the render; after the render only projector.gain and "
        f"{', '.join(after)} apply (render a new dataset with `synth generate --set rig.projector.{rest}=...`)")


#: Short sweep key prefix -> ``fn(rest_of_key, config_data) -> config paths to set``. A
#: resolver may make an implicit section explicit first (``sensor_right`` from ``sensor``).
SWEEP_ALIASES: dict[str, Callable[[str, dict[str, Any]], list[Path_]]] = {
    "sensor": _both("sensor"),
    "sensor_right": _right("sensor"),
    "isp": _both("isp"),
    "isp_right": _right("isp"),
    "optics": _both("optics"),
    "optics_right": _right("optics"),
    "ppn": _ppn,
    "ambient": _fixed("ambient_level", "ambient"),
    "projector": _projector,
}


def sweepable_keys() -> list[str]:
    """Every config key path a sweep may vary: the fields marked as acting after the render (or
    at render time only under a condition that a variant may leave unmet), read from the config's
    field markers (:func:`synth.config_base.sweepable_paths`)."""
    return sweepable_paths(GenerateConfig)


def _marker(path: Path_) -> ActsAt:
    """The effective marker of a key path; an unknown key takes its deepest known section's (the
    variant's validation then names the unknown key)."""
    for n in range(len(path), 0, -1):
        found = marker_at(GenerateConfig, path[:n])
        if found is not None:
            return found[0]
    return RENDER


def _acts_after_render(path: Path_) -> bool:
    m = _marker(path)
    return m.acts is Acts.POST_RENDER or m.when is not None


def _check_path(path: Path_, key: str) -> None:
    """Refuse a config path whose marker says it acts at render time or shapes the dataset."""
    m = _marker(path)
    if m.acts is Acts.POST_RENDER or m.when is not None:
        return
    hint = m.reason or (GENERATE_HINT if m.acts is Acts.RENDER else DATASET_HINT).format(key=key)
    if path[0] == "export":
        after = [k.removeprefix("export.") for k in sweepable_keys() if k.startswith("export.")]
        hint += f" (of export, only {after} change what a variant writes)"
    raise ConfigError(f"sweep key {key}: cannot be swept; {hint}")


def check_key(key: str) -> None:
    """Refuse a sweep key that needs a re-render (or is unknown), before anything runs. Whether a
    key acts after the render is read from its config field's marker (:mod:`synth.config_base`).

    Raises
    ------
    ConfigError
        Naming the key; for geometry/spectrum knobs the message says to use ``synth generate``.
    """
    parts = tuple(p for p in key.split(".") if p)
    if not parts:
        raise ConfigError("sweep key '': empty key")
    head = parts[0]
    if head in ("ambient", "projector"):
        for path in SWEEP_ALIASES[head](".".join(parts[1:]), {"camera": {}}):  # raises for a rendered key
            _check_path(path, key)
        return
    if head in SWEEP_ALIASES:
        if len(parts) < 2:
            raise ConfigError(f"sweep key {key}: name a parameter, e.g. {head}.{_example(head)}")
        return
    if head not in GenerateConfig.model_fields:
        sections = sorted([*SWEEP_ALIASES, *GenerateConfig.model_fields])
        close = difflib.get_close_matches(head, sections, n=1, cutoff=0.5)
        hint = f"; did you mean {close[0]!r}?" if close else f"; sweep keys start with one of {sections}"
        raise ConfigError(f"sweep key {key}: unknown section {head!r}{hint}")
    if head == "camera" and len(parts) < 2:
        raise ConfigError(f"sweep key {key}: name a parameter, e.g. camera.{_example('camera')}")
    _check_path(parts, key)


def _example(head: str) -> str:
    return {"sensor": "crosstalk", "sensor_right": "crosstalk", "isp": "demosaic", "isp_right": "demosaic",
            "ppn": "decoder", "camera": "sensor.exposure_s", "optics": "lateral_ca_ppm",
            "optics_right": "rectification_error.rotation_deg"}.get(head, "...")


def resolve_key(key: str, data: dict[str, Any]) -> list[Path_]:
    """The config paths a sweep key sets in ``data`` (may make ``*_right`` explicit in ``data``)."""
    check_key(key)
    parts = [p for p in key.split(".") if p]
    resolver = SWEEP_ALIASES.get(parts[0])
    if resolver is not None:
        return resolver(".".join(parts[1:]), data)
    return [tuple(parts)]


# --------------------------------------------------------------------------------------------
# Axes, plans, variants
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SweepAxis:
    """One swept key and its values (plain YAML data)."""

    key: str
    values: tuple[Any, ...]


@dataclass(frozen=True)
class SweepPlan:
    """What to sweep: the axes, ``grid`` (every combination) or ``random`` (``num_random`` distinct
    grid points drawn with ``seed``)."""

    axes: tuple[SweepAxis, ...]
    mode: Literal["grid", "random"] = "grid"
    num_random: int | None = None
    seed: int = 0

    @property
    def grid_size(self) -> int:
        return math.prod(len(a.values) for a in self.axes)


@dataclass(frozen=True)
class Variant:
    """One variant: its name, the swept values (key as given -> value), the config paths they set
    and the full effective config."""

    name: str
    parameters: dict[str, Any]
    resolved: dict[str, Any]
    config: GenerateConfig = field(repr=False)

    def as_dict(self) -> dict[str, Any]:
        return {"name": self.name, "parameters": self.parameters, "resolved": self.resolved}


def split_values(text: str) -> list[str]:
    """Split ``"0,[1,0,0],'a,b'"`` at top-level commas -> ``["0", "[1,0,0]", "'a,b'"]``.

    >>> split_values("0,0.05, 0.1")
    ['0', '0.05', '0.1']
    >>> split_values("[1,1,1],[2,1,1]")
    ['[1,1,1]', '[2,1,1]']
    """
    out, cur, depth, quote = [], [], 0, ""
    for ch in text:
        if quote:
            quote = "" if ch == quote else quote
        elif ch in "'\"":
            quote = ch
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        elif ch == "," and depth == 0:
            out.append("".join(cur).strip())
            cur = []
            continue
        cur.append(ch)
    out.append("".join(cur).strip())
    return out


def parse_axis(text: str) -> SweepAxis:
    """``"sensor.crosstalk=0,0.05"`` -> ``SweepAxis("sensor.crosstalk", (0, 0.05))``; values YAML."""
    if "=" not in text:
        raise ConfigError(f"--set {text!r}: expected KEY=V1,V2,..., e.g. sensor.crosstalk=0,0.05,0.1")
    key, value_text = (s.strip() for s in text.split("=", 1))
    pieces = split_values(value_text)
    if any(p == "" for p in pieces):
        raise ConfigError(f"--set {key}: empty value in {value_text!r}")
    values = []
    for p in pieces:
        try:
            values.append(yaml_safe_load(p))
        except yaml.YAMLError as exc:
            raise ConfigError(f"--set {key}: value {p!r} is not valid YAML ({exc})") from None
    check_key(key)
    for v in values:
        refuse_non_finite(key, v, "--set")
    return SweepAxis(key, tuple(values))


def refuse_non_finite(key: str, value: Any, where: str) -> None:
    """A sweep value that is NaN or infinite (``.inf``, ``.nan``, also inside a list) is refused
    naming the key: no camera parameter is meaningful at infinity, and numpy would fail deep in
    the pipeline with a message that names no key."""
    if isinstance(value, float) and not math.isfinite(value):
        raise ConfigError(f"{where} {key}: value {value!r} is not a finite number")
    if isinstance(value, (list, tuple)):
        for x in value:
            refuse_non_finite(key, x, where)
    elif isinstance(value, dict):
        for x in value.values():
            refuse_non_finite(key, x, where)


GRID_SETTINGS = ("mode", "random", "seed")


def load_grid(path: str | Path) -> tuple[list[SweepAxis], dict[str, Any]]:
    """Read a grid file: (axes, settings with ``mode`` / ``random`` / ``seed`` when present)."""
    from synth.io.text import read_yaml_file

    p = Path(path)
    data = read_yaml_file(p, "sweep grid YAML")
    if not isinstance(data, dict) or not data:
        raise ConfigError(f"{p}: a grid file is a mapping of sweep keys to lists of values (see `synth sweep --help`)")
    settings = {k: data[k] for k in GRID_SETTINGS if k in data}
    axes = []
    for key, values in data.items():
        if key in GRID_SETTINGS:
            continue
        if isinstance(values, dict):
            raise ConfigError(f"{p}: {key}: write dotted keys (e.g. {key}.{next(iter(values), 'x')}: [..]), not nested sections")
        vals = tuple(values) if isinstance(values, list) else (values,)
        if not vals:
            raise ConfigError(f"{p}: {key}: empty list of values")
        try:
            check_key(str(key))
            for v in vals:
                refuse_non_finite(str(key), v, "grid key")
        except ConfigError as exc:
            raise ConfigError(f"{p}: {exc}") from None
        axes.append(SweepAxis(str(key), vals))
    return axes, settings


def make_plan(
    axes: Sequence[SweepAxis],
    *,
    mode: str | None = None,
    num_random: int | None = None,
    seed: int | None = None,
    settings: Mapping[str, Any] | None = None,
) -> SweepPlan:
    """Merge explicit arguments over grid-file ``settings`` and validate them."""
    settings = dict(settings or {})
    if num_random is not None:
        mode = mode or "random"
    mode = mode or settings.get("mode", "random" if "random" in settings else "grid")
    if mode not in ("grid", "random"):
        raise ConfigError(f"mode: must be 'grid' or 'random', got {mode!r}")
    k = num_random if num_random is not None else settings.get("random")
    s = seed if seed is not None else settings.get("seed", 0)
    if not isinstance(s, int) or isinstance(s, bool) or s < 0:
        raise ConfigError(f"seed: must be an integer >= 0, got {s!r}")
    keys = [a.key for a in axes]
    dup = sorted({x for x in keys if keys.count(x) > 1})
    if dup:
        raise ConfigError(f"sweep keys given twice: {dup}")
    if not axes:
        raise ConfigError("nothing to sweep: give --set KEY=V1,V2,... or --grid FILE")
    plan = SweepPlan(tuple(axes), mode, None, s)  # type: ignore[arg-type]
    if mode == "random":
        if not isinstance(k, int) or isinstance(k, bool) or k < 1:
            raise ConfigError(f"random: the number of variants must be an integer >= 1, got {k!r}")
        if k > plan.grid_size:
            raise ConfigError(f"random: {k} variants asked, but the grid has only {plan.grid_size} points")
        plan = SweepPlan(tuple(axes), "random", k, s)
    return plan


def grid_points(plan: SweepPlan) -> list[dict[str, Any]]:
    """The parameter sets of a plan: every combination (last axis fastest), or the ``num_random``
    distinct combinations drawn with ``plan.seed``, in grid order."""
    sizes = [len(a.values) for a in plan.axes]
    if plan.mode == "grid":
        flat: Iterable[int] = range(plan.grid_size)
    else:
        rng = np.random.default_rng(np.random.SeedSequence([int(plan.seed), 0x5EE9]))
        flat = sorted(int(i) for i in rng.choice(plan.grid_size, size=plan.num_random, replace=False))
    points = []
    for f in flat:
        idx = np.unravel_index(f, sizes)
        points.append({a.key: a.values[int(i)] for a, i in zip(plan.axes, idx)})
    return points


def variant_config(base: GenerateConfig, parameters: Mapping[str, Any], source: str = "") -> tuple[GenerateConfig, dict[str, Any]]:
    """The effective config of one variant and the config paths its values set.

    Raises
    ------
    ConfigError
        A refused or unknown key, or an invalid value (the message names the key path).
    """
    data = config_to_dict(base)
    resolved: dict[str, Any] = {}
    for key, value in parameters.items():
        for path in resolve_key(key, data):
            _set(data, path, value, key)
            resolved[".".join(path)] = value
    cfg = config_from_dict(data, source)
    before, after = base.render_fingerprint(), cfg.render_fingerprint()
    if before != after:
        changed = sorted(k for k in set(before) | set(after) if before.get(k) != after.get(k))
        keys = ", ".join(parameters)
        raise ConfigError(
            f"sweep key {keys}: cannot be swept here; needs synth generate: it changes what the render depends on "
            f"({', '.join(changed)}), e.g. the thin lens's aperture or focus (defocus is rendered); render a new "
            f"dataset with `synth generate --set ...` instead")
    return cfg, resolved


def plan_variants(base: GenerateConfig, plan: SweepPlan) -> list[Variant]:
    """Every variant of ``plan`` over ``base``, each config validated (nothing written)."""
    points = grid_points(plan)
    width = max(3, len(str(len(points) - 1)))
    out = []
    for n, params in enumerate(points):
        name = f"v{n:0{width}d}"
        label = ", ".join(f"{k}={v!r}" for k, v in params.items())
        cfg, resolved = variant_config(base, params, f"variant {name} ({label})")
        out.append(Variant(name, params, resolved, cfg))
    return out


# --------------------------------------------------------------------------------------------
# Source datasets
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SourceDataset:
    """A dataset folder to sweep: its config and complete samples (index -> folder)."""

    root: Path
    config: GenerateConfig
    samples: dict[int, Path]


def open_source(root: str | Path, verify: bool = False) -> SourceDataset:
    """Open a dataset written by ``synth generate`` (or by a sweep) and check it can be swept.

    With ``verify`` (what ``synth sweep`` and :func:`sweep_dataset` ask for) every file a
    variant reads or links (all but the images it writes anew) is first re-checked as ``synth
    check`` does (:func:`synth.dataset.verify.check_sample`: present, decodable, consistent), so
    that a damaged GT file is refused here instead of being linked into every variant.

    Raises
    ------
    ConfigError
        Not a dataset, no samples, or samples without linear passes
        (``export.write_linear_passes=false``); :class:`~synth.errors.InputFileError` for an
        unreadable ``dataset.json`` or a damaged sample.
    """
    from synth.dataset.writer import existing_samples
    from synth.io.text import read_json_mapping, require_key

    root = Path(root)
    ds = root / "dataset.json"
    if not root.is_dir():
        raise ConfigError(f"{root}: not a folder (expected a dataset written by `synth generate`)")
    if not ds.exists():
        raise ConfigError(f"{root}: not a synth dataset (no dataset.json); make one with `synth generate`")
    info = read_json_mapping(ds, "synth dataset.json")
    cfg = config_from_dict(require_key(info, ds, "config"), str(ds))
    samples = existing_samples(root)
    if not samples:
        raise ConfigError(f"{root}: the dataset has no complete samples to sweep")
    from synth.dataset.verify import require_listed_samples

    require_listed_samples(root, "sweep")
    if not cfg.export.write_linear_passes:
        raise ConfigError(
            f"{root} was generated with export.write_linear_passes=false: it has no linear passes "
            f"(proj*.exr / amb*.exr) to re-develop; regenerate it with `synth generate` and "
            f"export.write_linear_passes=true"
        )
    for _index, folder in samples.items():
        missing = [f"{k}{i}.exr" for k in ("proj", "amb") for i in (0, 1) if not (folder / f"{k}{i}.exr").is_file()]
        if missing:
            raise ConfigError(f"{folder}: linear passes {missing} are missing, so this sample cannot be swept")
    if verify:
        from synth.dataset.verify import check_sample
        from synth.errors import InputFileError

        export = config_to_dict(cfg)["export"]
        rewritten = frozenset(image_file_names() - {"meta.json"})
        for _index, folder in sorted(samples.items()):
            problems = check_sample(folder, export, skip=rewritten)
            if problems:
                more = f" (and {len(problems) - 1} more)" if len(problems) > 1 else ""
                raise InputFileError(f"{folder}: the source sample is damaged: {problems[0]}{more}; nothing was "
                                     f"written (run `synth check {root}` for the full list)")
    return SourceDataset(root, cfg, samples)


@dataclass(frozen=True)
class SampleInputs:
    """What a variant needs from one source sample (read once, shared by every variant)."""

    folder: Path
    index: int
    seed: int
    illuminant_ambient: str
    meta: dict[str, Any]
    projector: tuple[np.ndarray, np.ndarray]
    ambient: tuple[np.ndarray, np.ndarray]
    disparity_px: np.ndarray  # left GT disparity (for the rectification's vertical residual)
    nonoccluded: np.ndarray
    primaries: tuple[np.ndarray | None, np.ndarray | None] = (None, None)  # projector pass per primary
    depths: tuple[np.ndarray | None, np.ndarray | None] = (None, None)  # GT z-depth (defocus: depth)
    lit: tuple[np.ndarray | None, np.ndarray | None] = (None, None)  # GT lit masks (the auto exposure's metering region)


def read_sample_inputs(folder: Path) -> SampleInputs:
    """The linear passes (float32 [H, W, 3], photons s^-1 m^-2 sr^-1), seed and ambient
    illuminant of one sample folder."""
    from synth.io import read_exr, read_pfm, read_png
    from synth.io.passes import read_pass
    from synth.scene.spec import load_scene

    from synth.io.text import read_json_mapping

    meta = read_json_mapping(folder / "meta.json", "sample meta.json")
    spec = load_scene(folder / "scene.yaml")
    passes = {(k, i): read_pass(folder / f"{k}{i}.exr") for k in ("proj", "amb") for i in (0, 1)}
    return SampleInputs(
        folder, int(meta["index"]), int(meta["seed"]), spec.ambient.illuminant, meta,
        (passes["proj", 0].total, passes["proj", 1].total), (passes["amb", 0].total, passes["amb", 1].total),
        read_pfm(folder / "disp0.pfm"), read_png(folder / "mask0nocc.png") > 127,
        (passes["proj", 0].primaries, passes["proj", 1].primaries),
        tuple(read_exr(folder / f"depth{i}.exr")["Z"] for i in (0, 1)),
        tuple(read_png(folder / f"mask{i}lit.png") > 127 for i in (0, 1)),
    )


# --------------------------------------------------------------------------------------------
# Writing variants
# --------------------------------------------------------------------------------------------


def image_file_names() -> set[str]:
    return {f.format(i=i) for f in IMAGE_FILES for i in (0, 1)} | {"meta.json"}


def link_or_copy(src: Path, dst: Path, copy_files: bool) -> None:
    """``dst`` -> ``src`` as a relative symlink to the real file (or a copy with ``copy_files``)."""
    real = src.resolve()
    if copy_files:
        shutil.copy2(real, dst)
    else:
        os.symlink(os.path.relpath(real, dst.parent.resolve()), dst)


def develop_variant_sample(
    inputs: SampleInputs, variant: Variant, samples_dir: Path, *, copy_gt: bool = False
) -> dict[str, Any]:
    """Develop one source sample with one variant's config and write it atomically into
    ``samples_dir/NNNNNN`` (images new, GT linked or copied, meta.json last); returns timings."""
    from synth.camera.pipeline import develop_pair, resolve_illuminant
    from synth.dataset.writer import TMP_PREFIX, image_meta, is_complete, sample_name, write_images
    from synth.io.atomic import FolderExistsError, atomic_folder
    from synth.io.files import naming_file
    from synth.io.text import write_json
    from synth.pipeline import context_for

    t0 = time.perf_counter()
    cfg = variant.config
    ctx = context_for(cfg)
    illum = resolve_illuminant(cfg.camera.wb_illuminant, inputs.illuminant_ambient, ctx.projector_white)
    setups = ctx.camera_setups()
    images = develop_pair(inputs.projector, inputs.ambient, setups, cfg.ppn, illum, inputs.seed, inputs.primaries,
                          inputs.depths, inputs.lit)
    t1 = time.perf_counter()
    final = samples_dir / sample_name(inputs.index)
    try:
        with atomic_folder(final, tmp_name=f"{TMP_PREFIX}{final.name}-{os.getpid()}", policy="keep_complete",
                           complete=is_complete) as folder:
            tmp = folder.tmp
            write_images(tmp, images, cfg.export.write_raw, cfg.export.write_ppn, cfg.export.ppn_exr_precision == "half")
            t2 = time.perf_counter()
            skip = image_file_names()
            for src in sorted(inputs.folder.iterdir()):
                if src.name not in skip and src.is_file():
                    with naming_file(tmp / src.name):
                        link_or_copy(src, tmp / src.name, copy_gt)
            timing = {"camera_pipeline_s": t1 - t0, "write_s": t2 - t1, "total_s": time.perf_counter() - t0}
            meta = dict(inputs.meta)
            meta.update(image_meta(images, cfg, setups, inputs.disparity_px, inputs.nonoccluded))
            meta["config"] = config_to_dict(cfg)
            meta["timing_s"] = timing
            meta["sweep"] = {
                "variant": variant.name,
                "parameters": variant.parameters,
                "resolved": variant.resolved,
                "source_sample": str(inputs.folder.resolve()),
                "source_timing_s": inputs.meta.get("timing_s"),
                "synth_version": synth.__version__,
                "note": "images re-developed from the source's linear passes; versions are the source render's",
            }
            write_json(tmp / "meta.json", meta)  # written last: its presence marks a complete folder
    except FolderExistsError:
        raise SweepError(f"{final} exists but is incomplete (no meta.json); remove it and rerun with --resume") from None
    return timing


def _write_variant_root(root: Path, source_root: Path, variant: Variant, copy_gt: bool) -> None:
    """A variant's dataset root in ``root``: config.yaml, the source's pattern files (linked or
    copied), ``samples/``, and dataset.json last (it marks the folder as a dataset)."""
    from synth.dataset.writer import FORMAT_VERSION, SAMPLE_FILES, SAMPLES_DIR
    from synth.io.files import naming_file
    from synth.io.text import write_json

    (root / SAMPLES_DIR).mkdir(exist_ok=True)
    with naming_file(root / "config.yaml"):
        save_config(variant.config, root / "config.yaml")
    for src in sorted(source_root.iterdir()):
        dst = root / src.name
        # the source's own records, its lock and markers (hidden) are not the variant's
        if src.is_file() and src.name not in DATASET_OWN_FILES and not src.name.startswith(".") and not dst.exists():
            with naming_file(dst):
                link_or_copy(src, dst, copy_gt)
    write_json(root / "dataset.json", {
        "format_version": FORMAT_VERSION,
        "synth_version": synth.__version__,
        "config": config_to_dict(variant.config),
        "sample_files": SAMPLE_FILES,
        "sweep": {**variant.as_dict(), "source_dataset": str(source_root.resolve())},
    })


def ensure_variant_dataset(out: Path, source_root: Path, variant: Variant, copy_gt: bool) -> None:
    """Make the variant's dataset root ``out`` when it does not exist yet, whole (written into
    ``.tmp-<name>-<pid>`` and renamed): a variant folder appears only when its first sample is
    about to be written, so a stopped sweep leaves no empty variant folders behind. Two workers
    making the same root at once: the first complete one is kept (they are identical)."""
    from synth.io.atomic import FolderExistsError, atomic_folder

    if (out / "dataset.json").is_file():
        return
    try:
        with atomic_folder(out, tmp_name=f".tmp-{out.name}-{os.getpid()}", policy="keep_complete",
                           complete=lambda p: (p / "dataset.json").is_file()) as folder:
            _write_variant_root(folder.tmp, source_root, variant, copy_gt)
    except FolderExistsError:
        raise SweepError(f"{out} exists but holds no dataset.json; remove it and rerun with --resume") from None


def prepare_variant_dataset(out: Path, source: SourceDataset, variant: Variant, copy_gt: bool) -> None:
    """A variant's dataset root (see :func:`ensure_variant_dataset`)."""
    ensure_variant_dataset(out, source.root, variant, copy_gt)


def sweep_record(source: SourceDataset, plan: SweepPlan, variants: Sequence[Variant]) -> dict[str, Any]:
    return {
        "format_version": SWEEP_FORMAT_VERSION,
        "synth_version": synth.__version__,
        "source": str(source.root.resolve()),
        "mode": plan.mode,
        "random": plan.num_random,
        "seed": plan.seed,
        "axes": {a.key: list(a.values) for a in plan.axes},
        "samples": sorted(source.samples),
        "variants": [v.as_dict() for v in variants],
    }


def check_sweep_output(out: Path, record: dict[str, Any], resume: bool, source_root: Path | None = None, *,
                       holding_lock: bool = False) -> None:
    """What :func:`open_sweep` refuses, checked without writing anything (``--dry-run`` runs it).

    Raises
    ------
    ConfigError
        ``out`` is a file, is or contains or lies inside the source or another dataset; ``resume``
        of a folder without a sweep.
    SweepError
        ``out`` holds a sweep (without ``resume``), another sweep, or files of the user's.
    """
    from synth.io.outputs import check_output_place

    if (out.exists() or out.is_symlink()) and not out.is_dir():
        raise ConfigError(f"--out {out}: exists and is a file, expected a sweep folder")
    check_output_place(out, [("DATASET", source_root)], "--out",
                       own_dataset=lambda root: (root / SWEEP_JSON).is_file() and not (root / "dataset.json").is_file())
    from synth.io.lock import refuse_if_locked

    if not holding_lock:
        refuse_if_locked(out, "--out")
    sj = out / SWEEP_JSON
    if sj.exists():
        if not resume:
            raise SweepError(f"{out} already holds a sweep; use --resume to finish it or choose another --out")
        from synth.io.text import read_json_mapping

        old = read_json_mapping(sj, "sweep.json")
        keys = ("source", "mode", "random", "seed", "axes", "variants")
        differ = [k for k in keys if old.get(k) != json.loads(json_text(record[k]))]
        if differ:
            raise SweepError(f"{out} holds another sweep ({', '.join(differ)} differ); --resume needs the same source "
                             f"and plan")
    elif out.is_dir() and any(out.iterdir()):
        raise SweepError(f"{out} is not empty and holds no sweep; choose an empty or new --out")
    elif resume:
        state = "is empty" if out.is_dir() else "does not exist"
        raise ConfigError(f"--resume {out}: {state}; there is no sweep to resume (leave out --resume to start one)")


@contextlib.contextmanager
def open_sweep(out: Path, record: dict[str, Any], resume: bool, source_root: Path | None = None) -> Iterator[bool]:
    """Create the sweep folder whole (or re-open it with ``resume`` when it holds the same plan)
    and hold its lock for the block; yields True when this call made the folder."""
    from synth.io.lock import folder_lock, new_locked_folder
    from synth.io.text import write_json

    check_sweep_output(out, record, resume, source_root)
    if not (out / SWEEP_JSON).exists():
        with new_locked_folder(out, "--out", "synth sweep", lambda tmp: write_json(tmp / SWEEP_JSON, record)):
            yield True
        return
    with folder_lock(out, "--out", "synth sweep"):
        check_sweep_output(out, record, resume, source_root, holding_lock=True)
        yield False


def prepare_sweep_output(out: Path, record: dict[str, Any], resume: bool) -> None:
    """Create the sweep folder (or check it holds the same plan with ``resume``), unlocked."""
    with open_sweep(out, record, resume):
        pass


@dataclass
class SweepSummary:
    num_variants: int
    num_samples: int
    developed: int
    elapsed_s: float
    out_dir: Path

    @property
    def seconds_per_variant_sample(self) -> float | None:
        """Wall seconds per variant sample developed in this call (None when none was)."""
        return self.elapsed_s / self.developed if self.developed else None

    def __str__(self) -> str:
        per = self.seconds_per_variant_sample
        pace = (f"{self.developed} developed now, {per:.3f} s per variant-sample, {self.elapsed_s:.1f} s in all"
                if per is not None else "nothing left to develop")
        return (f"done: {self.num_variants} variants x {self.num_samples} samples in {self.out_dir} "
                f"({pace}; Mitsuba not used)")


#: Variants a sweep runs without being told it may run more (``--max-variants``).
MAX_VARIANTS = 1000


def check_grid_size(plan: SweepPlan, max_variants: int | None = MAX_VARIANTS) -> int:
    """The number of variants of ``plan``; above ``max_variants`` a :class:`ConfigError` (exit 2)
    says how many and how to allow them, before any variant config is built."""
    n = plan.num_random if plan.mode == "random" and plan.num_random is not None else plan.grid_size
    if max_variants is not None and n > max_variants:
        sizes = " x ".join(f"{a.key}[{len(a.values)}]" for a in plan.axes)
        raise ConfigError(f"the sweep has {n} variants ({sizes}), more than --max-variants {max_variants}; each "
                          f"variant is a dataset folder: use --random K for a sample of the grid, fewer values, or "
                          f"pass --max-variants {n} to run them all")
    return n


def _sweep_one_sample(job: tuple[Path, Path, Sequence[tuple[Variant, Path]], bool]) -> int:
    """Read one source sample once and develop it for every (variant, variant root) job."""
    from synth.dataset.writer import SAMPLES_DIR

    folder, source_root, jobs, copy_gt = job
    inputs = read_sample_inputs(folder)
    for variant, vdir in jobs:
        ensure_variant_dataset(vdir, source_root, variant, copy_gt)
        develop_variant_sample(inputs, variant, vdir / SAMPLES_DIR, copy_gt=copy_gt)
    return len(jobs)


def _variant_root_is_empty(vdir: Path) -> bool:
    """A variant root this sweep made that holds no sample (only its own root files)."""
    from synth.dataset.writer import SAMPLES_DIR

    samples = vdir / SAMPLES_DIR
    if not (vdir / "dataset.json").is_file() or (samples.is_dir() and any(
            not p.name.startswith(".tmp-") for p in samples.iterdir())):
        return False
    own = {"dataset.json", "config.yaml", SAMPLES_DIR, "manifest.json", "splits"}
    return all(p.name in own or p.is_symlink() or p.name.startswith(("pattern", ".")) for p in vdir.iterdir())


def _clean_after_stop(out: Path, variants: Sequence[Variant], made_out: bool) -> None:
    """After a failed or interrupted sweep: no ``.tmp-*`` folders and no variant folder without a
    sample; a sweep folder this run made and that holds no variant sample is removed whole."""
    from synth.dataset.writer import clean_partial

    for p in out.iterdir() if out.is_dir() else ():
        if p.name.startswith(".tmp-"):
            shutil.rmtree(p, ignore_errors=True)
    for v in variants:
        vdir = out / v.name
        if vdir.is_dir():
            clean_partial(vdir)
            if _variant_root_is_empty(vdir):
                shutil.rmtree(vdir, ignore_errors=True)
    if made_out and out.is_dir() and not any(p.is_dir() for p in out.iterdir()):
        shutil.rmtree(out, ignore_errors=True)


def _stopped_message(exc: OSError, out: Path) -> str:
    """``cannot write OUT/v003/samples/.tmp-000002-77/im0.png: No space left on device (ENOSPC); the
    disk is full; ...`` and what was kept."""
    from synth.dataset.writer import existing_samples
    from synth.io.files import os_reason, storage_hint

    where = os.fspath(exc.filename) if exc.filename else os.fspath(out)
    hint = storage_hint(exc)
    kept = sum(len(existing_samples(v)) for v in out.iterdir() if v.is_dir()) if out.is_dir() else 0
    fix = "free space" if hint == "the disk is full" else ("fix the permissions" if hint else "fix the cause")
    then = (f"the sweep stopped and keeps its {kept} complete variant samples: {fix}, then rerun with --resume"
            if out.is_dir() else f"the sweep stopped and left nothing: {fix}, then rerun")
    return f"cannot write {where}: {os_reason(exc)}" + (f"; {hint}" if hint else "") + f"; {then}"


def _develop_all(out: Path, source: SourceDataset, variants: Sequence[Variant], copy_gt: bool, workers: int,
                 progress: bool) -> int:
    """Develop every variant sample of the (locked) sweep ``out`` that is not complete yet, then
    rebuild each variant's manifest; returns the number developed."""
    from tqdm import tqdm

    from synth.dataset.executors import WorkerDied, pool_imap
    from synth.dataset.writer import SAMPLES_DIR, clean_partial, existing_samples, rebuild_manifest

    for p in out.iterdir():
        if p.name.startswith(".tmp-"):  # a variant root a killed run was making
            shutil.rmtree(p, ignore_errors=True)
    done: dict[str, set[int]] = {}
    for v in variants:
        vdir = out / v.name
        if vdir.is_dir():
            clean_partial(vdir)
        done[v.name] = set(existing_samples(vdir)) if vdir.is_dir() else set()
    work = []  # (source folder, source root, [(variant, variant root)], copy_gt) per sample
    for index, folder in sorted(source.samples.items()):
        jobs = [(v, out / v.name) for v in variants if index not in done[v.name]]
        if jobs:
            work.append((folder, source.root, jobs, copy_gt))
    del done
    total = len(variants) * len(source.samples)
    todo = sum(len(j[2]) for j in work)
    developed = 0
    with tqdm(total=total, initial=total - todo, desc="variant samples", unit="pair", disable=not progress,
              file=sys.stderr) as bar:
        if workers == 1:
            for folder, _, jobs, _ in work:
                inputs = read_sample_inputs(folder)
                for variant, vdir in jobs:
                    ensure_variant_dataset(vdir, source.root, variant, copy_gt)
                    develop_variant_sample(inputs, variant, vdir / SAMPLES_DIR, copy_gt=copy_gt)
                    developed += 1
                    bar.update(1)
        else:
            for job, n in pool_imap(_sweep_one_sample, work, min(workers, max(1, len(work))), limits=("opencv",)):
                if isinstance(n, WorkerDied):
                    raise SweepError(f"source sample {job[0]}: {n}; rerun with --resume (complete variant samples "
                                     f"are kept)")
                developed += n
                bar.update(n)
    for v in variants:
        if (out / v.name).is_dir():
            rebuild_manifest(out / v.name, v.config)
    return developed


def sweep_dataset(
    source_dir: str | Path,
    out_dir: str | Path,
    plan: SweepPlan,
    *,
    copy_gt: bool = False,
    resume: bool = False,
    workers: int = 1,
    progress: bool = True,
    source: SourceDataset | None = None,
    max_variants: int | None = MAX_VARIANTS,
) -> SweepSummary:
    """Develop every sample of ``source_dir`` for every variant of ``plan`` into ``out_dir``.

    Every variant config is validated before anything is written. Samples are read once and
    developed for all variants (variants x samples work items). Never calls Mitsuba. The sweep
    folder is locked for the run; a variant's folder appears with its first sample. When the run
    stops (an error, a full disk, Ctrl-C) the complete variant samples are kept for ``resume``,
    and nothing else is left: no ``.tmp-*`` folders, no variant folder without samples, and no
    sweep folder at all when it holds no variant sample.

    Parameters
    ----------
    copy_gt
        Copy the GT files instead of linking them (relative symlinks by default).
    resume
        Finish an interrupted sweep in ``out_dir`` (same plan); complete variant samples are kept.
    workers
        Processes; 1 = in this process. Each worker takes whole source samples.
    source
        The already opened (and checked) source, to skip opening it again.
    max_variants
        Refuse a plan of more variants (None: no limit).

    Raises
    ------
    ConfigError
        A refused key or value, too many variants, an ``out_dir`` on the source.
    SweepError
        ``out_dir`` cannot be used, or a write failed (the message names the file).
    """
    if workers < 1:
        raise ConfigError(f"--workers must be >= 1, got {workers}")
    check_grid_size(plan, max_variants)
    if source is None or Path(source.root) != Path(source_dir):
        source = open_source(source_dir, verify=True)  # every source sample checked before anything is written
    variants = plan_variants(source.config, plan)  # validates every variant up front
    out = Path(out_dir)
    record = sweep_record(source, plan, variants)
    t0 = time.perf_counter()
    try:
        with open_sweep(out, record, resume, source.root) as made_out:
            try:
                developed = _develop_all(out, source, variants, copy_gt, workers, progress)
            except OSError as exc:
                _clean_after_stop(out, variants, made_out)
                raise SweepError(_stopped_message(exc, out)) from None
            except BaseException:
                _clean_after_stop(out, variants, made_out)
                raise
    except OSError as exc:  # making or locking the sweep folder itself
        raise SweepError(_stopped_message(exc, out)) from None
    elapsed = time.perf_counter() - t0
    return SweepSummary(len(variants), len(source.samples), developed, elapsed, out)
