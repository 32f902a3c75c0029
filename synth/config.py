"""The top-level config of ``synth generate``: one typed section per stage.

YAML is read with ``yaml.safe_load`` only. Every error is a :class:`~synth.errors.ConfigError`
that names the key path (``render.projector_spp``), with a close-match suggestion for unknown
keys; the CLI turns it into exit code 2 before any rendering starts.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import yaml
from pydantic import Field, ValidationError, model_validator

from synth.config_base import StrictModel, validation_error_to_config_error
from synth.errors import ConfigError
from synth.camera.isp import IspConfig
from synth.rig.pattern import PatternConfig
from synth.camera.ppn import PpnConfig
from synth.render.passes import RenderConfig
from synth.rig.geometry import RigConfig
from synth.scene.sampler import SceneSamplerConfig
from synth.camera.sensor import SensorConfig

SCHEMA_VERSION = 1


class CameraPipelineConfig(StrictModel):
    """Sensor and ISP of both cameras. ``*_right`` override the right camera (an ISP or sensor
    mismatch between the two cameras is a domain shift worth studying); when None, the right
    camera copies the left one with ``serial + 1`` (its own fixed-pattern noise)."""

    sensor: SensorConfig = SensorConfig()
    isp: IspConfig = IspConfig()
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

    def isps(self) -> tuple[IspConfig, IspConfig]:
        return self.isp, self.isp_right if self.isp_right is not None else self.isp


class ExportConfig(StrictModel):
    """What goes into each sample folder besides the Middlebury-style core files."""

    write_linear_passes: bool = Field(True, description="proj{0,1}.exr / amb{0,1}.exr for re-processing (sweeps)")
    write_normals: bool = Field(True, description="normal{0,1}.exr")
    write_raw: bool = Field(True, description="raw{0,1}.png, the 16-bit Bayer mosaic")
    write_ppn: bool = Field(True, description="ppn{0,1}.png/.exr, the phase pre-normalized images")
    split_ratios: tuple[int, int, int] = Field((6, 2, 2), description="train:val:test, per block of their sum")
    ndisp_multiple: int = Field(16, ge=1, le=256, description="calib.txt ndisp is rounded up to a multiple of this")


class GenerateConfig(StrictModel):
    """Everything ``synth generate`` needs. Sample ``i`` is fully determined by (config, seed, i)."""

    schema_version: int = Field(SCHEMA_VERSION, description="config schema version")
    seed: int = Field(0, ge=0, le=2**63 - 1, description="dataset seed")
    rig: RigConfig = RigConfig()
    pattern: PatternConfig = PatternConfig()
    scene: SceneSamplerConfig = SceneSamplerConfig()
    render: RenderConfig = RenderConfig()
    camera: CameraPipelineConfig = CameraPipelineConfig()
    ppn: PpnConfig = PpnConfig()
    export: ExportConfig = ExportConfig()

    @model_validator(mode="after")
    def _check_consistency(self) -> "GenerateConfig":
        if self.schema_version != SCHEMA_VERSION:
            raise ValueError(f"schema_version={self.schema_version} is not supported (this synth reads {SCHEMA_VERSION})")
        for key, s in zip(("camera.sensor", "camera.sensor_right"), (self.camera.sensor, self.camera.sensor_right)):
            if s is not None and abs(s.pixel_pitch_um - self.rig.camera.pixel_pitch_um) > 1e-9:
                raise ValueError(
                    f"{key}.pixel_pitch_um={s.pixel_pitch_um} differs from rig.camera.pixel_pitch_um="
                    f"{self.rig.camera.pixel_pitch_um}; they describe the same sensor"
                )
        return self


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
        return parts, yaml.safe_load(value)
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
    out = yaml.safe_load(yaml.safe_dump(data))  # deep copy of plain data
    for text in overrides:
        parts, value = parse_override(text)
        set_path(out, parts, value, f"--set {'.'.join(parts)}")
    return out


def read_yaml(path: str | Path) -> dict[str, Any]:
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"cannot read config {str(p)!r}: {exc.strerror}") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ConfigError(f"{p}: not valid YAML: {exc}") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"{p}: the top level must be a mapping of sections, got {type(data).__name__}")
    return data


def config_from_dict(data: Mapping[str, Any], source: str = "") -> GenerateConfig:
    try:
        return GenerateConfig.model_validate(dict(data))
    except ValidationError as exc:
        raise validation_error_to_config_error(exc, GenerateConfig, source) from None
    except ConfigError as exc:
        raise ConfigError(f"{source}: {exc}" if source else str(exc)) from None


def load_config(path: str | Path | None, overrides: Sequence[str] = ()) -> GenerateConfig:
    """Read, override and validate a config (``None`` = all defaults)."""
    data = read_yaml(path) if path is not None else {}
    data = apply_overrides(data, overrides)
    return config_from_dict(data, str(path) if path is not None else "<defaults>")


def config_to_dict(cfg: StrictModel) -> dict[str, Any]:
    """Plain data (``model_dump(mode="json")``), safe to ``yaml.safe_dump``/``json.dump``."""
    return cfg.model_dump(mode="json")


def save_config(cfg: StrictModel, path: str | Path) -> None:
    Path(path).write_text(yaml.safe_dump(config_to_dict(cfg), sort_keys=False), encoding="utf-8")
