"""The top-level config of ``synth generate``: one typed section per stage.

YAML is read with ``yaml.safe_load`` only. Every error is a :class:`~synth.errors.ConfigError`
that names the key path (``render.projector_spp``), with a close-match suggestion for unknown
keys; the CLI turns it into exit code 2 before any rendering starts.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Annotated, Any, Literal

import yaml
from pydantic import Field, ValidationError, model_validator

from synth.camera.config import IspConfig, PpnConfig, SensorConfig
from synth.config_base import (
    DATASET,
    POST_RENDER,
    RENDER,
    ActsAt,
    Acts,
    RegistryName,
    StrictModel,
    render_fingerprint,
    validation_error_to_config_error,
)
from synth.errors import ConfigError, InputFileError
from synth.render.config import RenderConfig
from synth.rig.config import PatternConfig, RigConfig
from synth.rig.lens import CameraOpticsConfig
from synth.scene.config import RIG_VIEW_KEYS, SceneSamplerConfig

SCHEMA_VERSION = 1


class CameraPipelineConfig(StrictModel):
    """Lens, sensor and ISP of both cameras. ``*_right`` override the right camera (a lens, ISP or
    sensor mismatch between the two cameras is a domain shift worth studying); when None, the right
    camera copies the left one, the sensor with ``serial + 1`` (its own fixed-pattern noise)."""

    sensor: SensorConfig = Field(default_factory=SensorConfig)
    isp: IspConfig = Field(default_factory=IspConfig)
    sensor_right: SensorConfig | None = None
    isp_right: IspConfig | None = None
    wb_illuminant: str = Field(
        "projector",
        description="illuminant assumed by the 'illuminant' white balance and the fitted CCM: 'projector' "
        "(its full white), 'ambient' (the scene's ambient illuminant) or a colour-science name",
    )

    def sensors(self) -> tuple[SensorConfig, SensorConfig]:
        right = self.sensor_right
        if right is None:
            s = self.sensor.serial
            right = self.sensor.model_copy(update={"serial": (s + 1) if isinstance(s, int) else f"{s}-1"})
        return self.sensor, right

    optics: CameraOpticsConfig = Field(
        default_factory=CameraOpticsConfig, description="the lens (synth.rig.lens): model pinhole|thinlens, f_number, "
        "focus_distance_m, blur, chromatic aberration, vignetting, distortion, rectification_error")
    optics_right: CameraOpticsConfig | None = Field(None, description="the right camera's lens; None = the left's")

    def isps(self) -> tuple[IspConfig, IspConfig]:
        return self.isp, self.isp_right if self.isp_right is not None else self.isp

    def lenses(self) -> tuple[CameraOpticsConfig, CameraOpticsConfig]:
        return self.optics, self.optics_right if self.optics_right is not None else self.optics


class ExportConfig(StrictModel):
    """What goes into each sample folder besides the Middlebury-style core files. It shapes the
    dataset (fixed once it is generated), except which image files a sweep variant writes."""

    write_linear_passes: bool = Field(True, description="proj{0,1}.exr / amb{0,1}.exr for re-processing (sweeps)")
    write_projector_primaries: bool = Field(
        True, description="store the projector pass split by primary (layers primary_r, primary_g of proj*.exr), "
        "so that sweeps can vary the DLP colour sequence and the per-primary gains")
    primary_split: RegistryName("synth.io.passes:PRIMARY_SPLITS") = Field(
        "shares", description="how proj*.exr stores the split by primary (synth.io.passes.PRIMARY_SPLITS): "
        "'shares' (two one-channel layers, each primary's light summed over the camera channels; a channel's "
        "light is split in proportion, exact where the reflectance is constant across each LED line, and the "
        "split always sums to the pass: 5 channels instead of 9) or 'channels' (two RGB layers, exact)")
    pass_encoding: RegistryName("synth.io.passes:PASS_ENCODINGS") = Field(
        "half_noise_matched", description="how the linear passes are stored (synth.io.passes.PASS_ENCODINGS), "
        "always in the unit the files' headers name (1e16 photons s^-1 m^-2 sr^-1): 'half_noise_matched' (float16 "
        "rounded to the coarsest step whose error stays within pass_noise_fraction of the camera's temporal noise: "
        "about a fifth fewer bytes), 'half' (float16, 0.05 % precision) or 'float32'; the images are developed from "
        "the stored values either way, so sweeps reproduce them bit for bit")
    pass_noise_fraction: float = Field(
        0.1, gt=0.0, le=1.0, description="pass_encoding 'half_noise_matched': the RMS rounding error of a stored "
        "pass value as a fraction of the camera's temporal noise at the dataset's exposure cap (shot and dark noise)")
    write_normals: bool = Field(True, description="normal{0,1}.exr")
    write_raw: Annotated[bool, POST_RENDER] = Field(True, description="raw{0,1}.png, the 16-bit Bayer mosaic")
    write_ppn: Annotated[bool, POST_RENDER] = Field(True, description="ppn{0,1}.png/.exr, the phase pre-normalized images")
    ppn_exr_precision: Annotated[Literal["half", "float32"], POST_RENDER] = Field(
        "half", description="precision of ppn{0,1}.exr: 'half' (float16: the phase to 2^-9 rad = 0.002 rad near "
        "±π, 15x below the sensor's phase noise; a third of the bytes) or 'float32'")
    split_ratios: tuple[int, int, int] = Field((6, 2, 2), description="train:val:test, per block of their sum")

    ndisp_multiple: int = Field(16, ge=1, le=256, description="calib.txt ndisp is rounded up to a multiple of this")


class GenerateConfig(StrictModel):
    """Everything ``synth generate`` needs. Sample ``i`` is fully determined by (config, seed, i)."""

    schema_version: Annotated[int, ActsAt(Acts.DATASET, reason="the schema version is not a parameter")] = Field(
        SCHEMA_VERSION, description="config schema version")
    seed: Annotated[int, ActsAt(Acts.RENDER, reason="the seed picks the scenes and the noise; render a new dataset "
                                                    "with `synth generate --seed ...`")] = Field(
        0, ge=0, le=2**63 - 1, description="dataset seed")
    rig: Annotated[RigConfig, RENDER] = Field(default_factory=RigConfig)
    pattern: Annotated[PatternConfig, RENDER] = Field(default_factory=PatternConfig)
    scene: Annotated[SceneSamplerConfig, RENDER] = Field(default_factory=SceneSamplerConfig)
    render: Annotated[RenderConfig, RENDER] = Field(default_factory=RenderConfig)
    camera: Annotated[CameraPipelineConfig, POST_RENDER] = Field(default_factory=CameraPipelineConfig)
    ppn: Annotated[PpnConfig, POST_RENDER] = Field(default_factory=PpnConfig)
    export: Annotated[ExportConfig, DATASET] = Field(default_factory=ExportConfig)

    @model_validator(mode="after")
    def _check_consistency(self) -> "GenerateConfig":
        if self.schema_version != SCHEMA_VERSION:
            raise ValueError(f"schema_version={self.schema_version} is not supported (this synth reads {SCHEMA_VERSION})")
        for key, lens in zip(("camera.optics", "camera.optics_right"), self.camera.lenses()):
            f_m = self.rig.camera.focal_length_mm * 1e-3
            if lens.thin_lens and not lens.focus_distance_m > 2 * f_m:
                raise ValueError(f"{key}.focus_distance_m={lens.focus_distance_m} must exceed twice the focal "
                                 f"length ({2 * f_m} m) for a real image")
        return self

    def render_fingerprint(self) -> dict[str, Any]:
        """What the rendered passes depend on (:func:`synth.config_base.render_fingerprint`: every
        field marked as acting at render time); a sweep, which reuses the passes, refuses a variant
        that changes it."""
        fp = render_fingerprint(self)
        if self.rig.projector.sequence.renders_bitplanes:  # the render holds one exposure's bit-planes
            fp["camera.sensor.exposure_s (rig.projector.sequence.model dlp_bitplane)"] = [
                s.exposure_s for s in self.camera.sensors()]
        return fp


# --------------------------------------------------------------------------------------------
# Errors with key paths
# --------------------------------------------------------------------------------------------


# --------------------------------------------------------------------------------------------
# Loading, overrides, saving
# --------------------------------------------------------------------------------------------


def parse_override(text: str) -> tuple[list[str], Any]:
    """``"render.ambient_spp=32"`` -> (["render", "ambient_spp"], 32); the value is YAML."""
    if "=" not in text:
        raise ConfigError(f"--set {text!r}: expected KEY=VALUE, e.g. render.ambient_spp=32")
    key, value = text.split("=", 1)
    parts = [p for p in key.strip().split(".") if p]
    if not parts:
        raise ConfigError(f"--set {text!r}: empty key")
    try:
        from synth.io.text import yaml_safe_load  # lazily: synth.io imports OpenCV

        return parts, yaml_safe_load(value)
    except yaml.YAMLError as exc:
        raise ConfigError(f"--set {key}: value {value!r} is not valid YAML ({exc})") from None


def set_path(data: dict[str, Any], parts: Sequence[str], value: Any, label: str) -> None:
    """``data[parts[0]]...[parts[-1]] = value``, creating missing sections; a key path that runs
    through a non-section is a :class:`ConfigError` starting with ``label``."""
    cur = data
    for p in parts[:-1]:
        nxt = cur.get(p)
        if nxt is None:
            nxt = cur[p] = {}
        if not isinstance(nxt, dict):
            raise ConfigError(f"{label}: {p!r} is not a section")
        cur = nxt
    cur[parts[-1]] = value


def apply_overrides(data: dict[str, Any], overrides: Sequence[str]) -> dict[str, Any]:
    from synth.io.text import plain_copy

    out = plain_copy(data)  # deep copy of plain data
    for text in overrides:
        parts, value = parse_override(text)
        set_path(out, parts, value, f"--set {'.'.join(parts)}")
    return out


def shipped_presets() -> list[str]:
    """The names of the shipped presets (``render_configs/*.yaml``)."""
    from synth.data import data_dir

    return sorted(q.name for q in data_dir("render_configs").glob("*.yaml"))


def read_yaml(path: str | Path) -> dict[str, Any]:
    """The mapping in a config file (:class:`~synth.errors.InputFileError` naming the file when it
    is missing, a folder, not UTF-8, empty or not YAML; an empty mapping ``{}`` means defaults).
    A path that does not exist but names a shipped preset (``paper``, ``paper.yaml``,
    ``render_configs/paper.yaml``) reads that preset, so an installed synth finds its presets from
    any folder."""
    from synth.io.text import read_yaml_file

    p = Path(path)
    if not p.exists():
        from synth.data import preset_path

        preset = preset_path(p)
        if preset is None:
            raise InputFileError(f"cannot read config {str(p)!r}: no such file (the shipped presets, usable by name: "
                                 f"{', '.join(shipped_presets())})")
        p = preset
    data = read_yaml_file(p, "config YAML")
    if data is None:
        raise InputFileError(f"{p}: empty config file (write `{{}}` in it for the built-in defaults)")
    if not isinstance(data, dict):
        raise ConfigError(f"{p}: the top level must be a mapping of sections, got {type(data).__name__}")
    return data


#: Keys of earlier schemas and where they are now (the error message says so).
MOVED_KEYS: dict[str, str] = {
    **{f"camera.{s}.{old}": new
       for s in ("sensor", "sensor_right")
       for old, new in (("f_number", "camera.optics.f_number (the lens; optics_right for the right camera)"),
                        ("lens_transmittance", "camera.optics.transmittance"),
                        ("pixel_pitch_um", "rig.camera.pixel_pitch_um (the sensor's native pitch)"))},
    **{f"scene.{k}": f"{home} (the scene sampler reads it from the rig)" for k, home in RIG_VIEW_KEYS.items()},
}


def config_from_dict(data: Mapping[str, Any], source: str = "") -> GenerateConfig:
    try:
        return GenerateConfig.model_validate(dict(data))
    except ValidationError as exc:
        raise validation_error_to_config_error(exc, GenerateConfig, source, moved=MOVED_KEYS) from None
    except ConfigError as exc:
        raise ConfigError(f"{source}: {exc}" if source else str(exc)) from None


def read_overlay(path: str | Path) -> dict[str, Any]:
    """A config overlay file (``--set-file``): a YAML mapping of config keys to values, as nested
    sections or dotted key paths (``rig.projector.response.gamma: 2.3``), returned nested. The
    values of ``synth fit``'s ``fitted.yaml`` are such an overlay."""
    from synth.io.text import read_yaml_file

    p = Path(path)
    data = read_yaml_file(p, "config overlay YAML")
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(f"{p}: a config overlay is a mapping of config keys to values, got {type(data).__name__}")
    out: dict[str, Any] = {}
    for key, value in data.items():
        parts = [q for q in str(key).split(".") if q]
        if not parts:
            raise ConfigError(f"{p}: empty key")
        merge_into(out, nest(parts, value), f"{p}: {key}")
    return out


def nest(parts: Sequence[str], value: Any) -> dict[str, Any]:
    """``["a", "b"], 1`` -> ``{"a": {"b": 1}}``."""
    out: Any = value
    for q in reversed(parts):
        out = {q: out}
    return out


def merge_into(base: dict[str, Any], overlay: Mapping[str, Any], label: str = "overlay") -> dict[str, Any]:
    """Deep-merge ``overlay`` into ``base`` (in place; sections merge, any other value replaces)."""
    for k, v in overlay.items():
        if isinstance(v, Mapping) and isinstance(base.get(k), dict):
            merge_into(base[k], v, label)
        elif isinstance(v, Mapping):
            base[k] = merge_into({}, v, label)
        else:
            base[k] = v
    return base


def load_config(path: str | Path | None, overrides: Sequence[str] = (), set_files: Sequence[str | Path] = ()
                ) -> GenerateConfig:
    """Read, overlay, override and validate a config (``None`` = all defaults): the file, then
    each ``--set-file`` overlay in order (:func:`read_overlay`), then each ``--set``. An error
    that the file alone has names the file; one that only the overlays or overrides bring names
    them."""
    data = read_yaml(path) if path is not None else {}
    source = str(path) if path is not None else "<defaults>"
    if not overrides and not set_files:
        return config_from_dict(data, source)
    from synth.io.text import plain_copy

    merged = plain_copy(data)  # deep copy of plain data
    for f in set_files:
        merge_into(merged, read_overlay(f))
    merged = apply_overrides(merged, overrides)
    try:
        return config_from_dict(merged, "")
    except ConfigError as exc:
        config_from_dict(data, source)  # the file's own error first, if it has one
        text = str(exc)
        keys = [o.split("=", 1)[0].strip() for o in overrides]
        named = [f"--set {o}" for o, k in zip(overrides, keys) if k and k in text]
        if not named:
            named = [f"--set-file {f}" for f in set_files] + [f"--set {o}" for o in overrides]
        over = f" (over {source})" if path is not None else ""
        raise ConfigError(f"{', '.join(named)}{over}: {text}") from None


def config_to_dict(cfg: StrictModel) -> dict[str, Any]:
    """Plain data (``model_dump(mode="json")``), safe to ``yaml.safe_dump``/``json.dump``."""
    return cfg.model_dump(mode="json")


def save_config(cfg: StrictModel, path: str | Path) -> None:
    from synth.io.text import yaml_safe_dump

    Path(path).write_text(yaml_safe_dump(config_to_dict(cfg), sort_keys=False), encoding="utf-8")


def _yaml_scalar(value: Any) -> str:
    text = yaml.safe_dump(value, default_flow_style=True, sort_keys=False, width=10_000).strip()
    return text.removesuffix("\n...").removesuffix("...").strip()


def documented_yaml(cfg: StrictModel, indent: int = 0) -> str:
    """The config as YAML with every key's description as a comment above it (the built-in
    defaults spelled out: ``render_configs/default.yaml`` is this of ``GenerateConfig()``)."""
    lines: list[str] = []
    pad = "  " * indent
    data = cfg.model_dump(mode="json")
    for name, field in type(cfg).model_fields.items():
        doc = (field.description or "").strip()
        if doc:
            for chunk in _wrap(doc, 96 - len(pad)):
                lines.append(f"{pad}# {chunk}")
        value = getattr(cfg, name)
        if isinstance(value, StrictModel):
            lines.append(f"{pad}{name}:")
            lines.append(documented_yaml(value, indent + 1))
        else:
            lines.append(f"{pad}{name}: {_yaml_scalar(data[name])}")
    return "\n".join(lines)


def _wrap(text: str, width: int) -> list[str]:
    import textwrap

    return textwrap.wrap(text, width=max(40, width), break_long_words=False, break_on_hyphens=False)


DEFAULT_CONFIG_HEADER = """\
# The built-in defaults of synth, spelled out: `synth generate` without --config uses exactly these
# values (tests/test_defaults.py checks that this file and the code agree). The demo preset: the
# paper's rig (two Basler acA1920-40gc, 12 mm lenses, 165 mm baseline, an XGIMI Z6X-like DLP LED
# projector) at 1/3 resolution (640x400), with the realistic camera optics and projector device on.
# Regenerate it with `python -m synth.config --write-default render_configs/default.yaml`.
"""


def main(argv: Sequence[str] | None = None) -> int:
    import argparse

    parser = argparse.ArgumentParser(prog="python -m synth.config", description="Print or write the built-in defaults.")
    parser.add_argument("--write-default", metavar="YAML", type=Path, help="write the documented defaults there")
    args = parser.parse_args(argv)
    text = DEFAULT_CONFIG_HEADER + documented_yaml(GenerateConfig()) + "\n"
    if args.write_default is None:
        print(text, end="")
    else:
        args.write_default.write_text(text, encoding="utf-8")
        print(args.write_default)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
