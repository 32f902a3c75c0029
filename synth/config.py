"""The top-level config of ``synth generate``: one typed section per stage.

YAML is read with ``yaml.safe_load`` only. Every error is a :class:`~synth.errors.ConfigError`
that names the key path (``render.projector_spp``), with a close-match suggestion for unknown
keys; the CLI turns it into exit code 2 before any rendering starts.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Literal

import yaml
from pydantic import Field, ValidationError, field_validator, model_validator

from synth.config_base import StrictModel, validation_error_to_config_error
from synth.errors import ConfigError, InputFileError
from synth.camera.isp import IspConfig
from synth.rig.pattern import PatternConfig
from synth.camera.pipeline import CameraSetup
from synth.camera.ppn import PpnConfig
from synth.render.passes import RenderConfig
from synth.rig.geometry import RigConfig, StereoRig
from synth.scene.sampler import SceneSamplerConfig
from synth.camera.sensor import SensorConfig
from synth.rig.lens import CameraOpticsConfig

SCHEMA_VERSION = 1


class CameraPipelineConfig(StrictModel):
    """Lens, sensor and ISP of both cameras. ``*_right`` override the right camera (a lens, ISP or
    sensor mismatch between the two cameras is a domain shift worth studying); when None, the right
    camera copies the left one, the sensor with ``serial + 1`` (its own fixed-pattern noise)."""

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

    optics: CameraOpticsConfig = Field(
        CameraOpticsConfig(), description="the lens (synth.rig.lens): model pinhole|thinlens, f_number, "
        "focus_distance_m, blur, chromatic aberration, vignetting, distortion, rectification_error")
    optics_right: CameraOpticsConfig | None = Field(None, description="the right camera's lens; None = the left's")

    def isps(self) -> tuple[IspConfig, IspConfig]:
        return self.isp, self.isp_right if self.isp_right is not None else self.isp

    def lenses(self) -> tuple[CameraOpticsConfig, CameraOpticsConfig]:
        return self.optics, self.optics_right if self.optics_right is not None else self.optics

    def setups(self, rig: StereoRig, rig_cfg: RigConfig) -> tuple[CameraSetup, CameraSetup]:
        """What the camera stages of each camera need (:class:`synth.camera.pipeline.CameraSetup`):
        lens, sensor, ISP, the rig's QE table and the projector's post-render parts."""
        sensors, isps, lenses = self.sensors(), self.isps(), self.lenses()
        proj = rig_cfg.projector
        return tuple(CameraSetup(rig.cameras[i], lenses[i], sensors[i], isps[i], rig_cfg.camera_qe,  # type: ignore[return-value]
                                 tuple(proj.response.gain), proj.sequence)
                     for i in range(2))


class ExportConfig(StrictModel):
    """What goes into each sample folder besides the Middlebury-style core files."""

    write_linear_passes: bool = Field(True, description="proj{0,1}.exr / amb{0,1}.exr for re-processing (sweeps)")
    write_projector_primaries: bool = Field(
        True, description="store the projector pass split by primary (layers primary_r, primary_g of proj*.exr), "
        "so that sweeps can vary the DLP colour sequence and the per-primary gains")
    primary_split: str = Field(
        "shares", description="how proj*.exr stores the split by primary (synth.io.passes.PRIMARY_SPLITS): "
        "'shares' (two one-channel layers, each primary's light summed over the camera channels; a channel's "
        "light is split in proportion, exact where the reflectance is constant across each LED line, and the "
        "split always sums to the pass: 5 channels instead of 9) or 'channels' (two RGB layers, exact)")
    pass_encoding: str = Field(
        "half", description="how the linear passes are stored (synth.io.passes.PASS_ENCODINGS): 'half' (float16 "
        "with an exact power-of-two scale, 0.05 % precision, half the bytes) or 'float32'; the images are "
        "developed from the stored precision either way, so sweeps reproduce them bit for bit")
    write_normals: bool = Field(True, description="normal{0,1}.exr")
    write_raw: bool = Field(True, description="raw{0,1}.png, the 16-bit Bayer mosaic")
    write_ppn: bool = Field(True, description="ppn{0,1}.png/.exr, the phase pre-normalized images")
    ppn_exr_precision: Literal["half", "float32"] = Field(
        "half", description="precision of ppn{0,1}.exr: 'half' (float16: the phase to 2^-9 rad = 0.002 rad near "
        "±π, 15x below the sensor's phase noise; a third of the bytes) or 'float32'")
    split_ratios: tuple[int, int, int] = Field((6, 2, 2), description="train:val:test, per block of their sum")

    @field_validator("pass_encoding")
    @classmethod
    def _known_encoding(cls, v: str) -> str:
        from synth.io.passes import PASS_ENCODINGS

        PASS_ENCODINGS.get_method(v, key="pass_encoding")
        return v

    @field_validator("primary_split")
    @classmethod
    def _known_split(cls, v: str) -> str:
        from synth.io.passes import PRIMARY_SPLITS

        PRIMARY_SPLITS.get_method(v, key="primary_split")
        return v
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
        for key, lens in zip(("camera.optics", "camera.optics_right"), self.camera.lenses()):
            f_m = self.rig.camera.focal_length_mm * 1e-3
            if lens.thin_lens and not lens.focus_distance_m > 2 * f_m:
                raise ValueError(f"{key}.focus_distance_m={lens.focus_distance_m} must exceed twice the focal "
                                 f"length ({2 * f_m} m) for a real image")
        return self

    def render_fingerprint(self) -> dict[str, Any]:
        """What the rendered passes depend on, as plain data; a sweep (which reuses the passes)
        refuses any variant that changes it: the seed, the rig (projector included), the pattern,
        the scene sampler, the render settings, and each camera's thin-lens render (aperture and
        focus: defocus is rendered; nothing for a pinhole lens, whose optics are all applied
        after the render)."""
        d = config_to_dict(self)
        out: dict[str, Any] = {k: d[k] for k in ("seed", "rig", "pattern", "scene", "render")}
        # the projector's per-primary gains and colour sequence scale the stored per-primary passes
        out["rig"]["projector"] = {k: v for k, v in out["rig"]["projector"].items() if k != "sequence"}
        out["rig"]["projector"]["response"] = {k: v for k, v in out["rig"]["projector"]["response"].items() if k != "gain"}
        for name, lens in zip(("camera.optics", "camera.optics_right"), self.camera.lenses()):
            out[name] = {"thin_lens": True, "f_number": lens.f_number, "focus_distance_m": lens.focus_distance_m} \
                if lens.renders_defocus else {"thin_lens": False}
        return out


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
    """The mapping in a config file (:class:`~synth.errors.InputFileError` naming the file when it
    is missing, a folder, not UTF-8, empty or not YAML; an empty mapping ``{}`` means defaults)."""
    from synth.io.text import read_yaml_file

    p = Path(path)
    if not p.exists():
        raise InputFileError(f"cannot read config {str(p)!r}: no such file")
    data = read_yaml_file(p, "config YAML")
    if data is None:
        raise InputFileError(f"{p}: empty config file (write `{{}}` in it for the built-in defaults)")
    if not isinstance(data, dict):
        raise ConfigError(f"{p}: the top level must be a mapping of sections, got {type(data).__name__}")
    return data


#: Keys of earlier schemas and where they are now (the error message says so).
MOVED_KEYS: dict[str, str] = {
    f"camera.{s}.{old}": new
    for s in ("sensor", "sensor_right")
    for old, new in (("f_number", "camera.optics.f_number (the lens; optics_right for the right camera)"),
                     ("lens_transmittance", "camera.optics.transmittance"),
                     ("pixel_pitch_um", "rig.camera.pixel_pitch_um (the sensor's native pitch)"))
}


def config_from_dict(data: Mapping[str, Any], source: str = "") -> GenerateConfig:
    try:
        return GenerateConfig.model_validate(dict(data))
    except ValidationError as exc:
        raise validation_error_to_config_error(exc, GenerateConfig, source, moved=MOVED_KEYS) from None
    except ConfigError as exc:
        raise ConfigError(f"{source}: {exc}" if source else str(exc)) from None


def read_overlay(path: str | Path) -> dict[str, Any]:
    """A config overlay file (``--set-file``): a YAML mapping of dotted keys
    (``camera.sensor.gain_dn_per_e: 0.12``) or nested sections, or both, as plain nested data.
    A key given twice (dotted and nested) is an error naming the file and the key."""
    from synth.io.text import read_yaml_file

    p = Path(path)
    if not p.exists():
        raise InputFileError(f"--set-file {str(p)!r}: no such file")
    data = read_yaml_file(p, "--set-file YAML")
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"--set-file {p}: the top level must be a mapping of config keys, got {type(data).__name__}")
    out: dict[str, Any] = {}

    def put(parts: list[str], value: Any) -> None:
        cur = out
        for q in parts[:-1]:
            nxt = cur.setdefault(q, {})
            if not isinstance(nxt, dict):
                raise ConfigError(f"--set-file {p}: {'.'.join(parts)}: {q!r} is given as a value and as a section")
            cur = nxt
        if parts[-1] in cur:
            raise ConfigError(f"--set-file {p}: {'.'.join(parts)}: given twice")
        cur[parts[-1]] = value

    def walk(prefix: list[str], node: dict[str, Any]) -> None:
        for key, value in node.items():
            if not isinstance(key, str) or not key.strip("."):
                raise ConfigError(f"--set-file {p}: keys must be config key names, got {key!r}")
            parts = prefix + [q for q in key.split(".") if q]
            if isinstance(value, dict) and value:
                walk(parts, value)
            else:
                put(parts, value)

    walk([], data)
    return out


def deep_merge(base: Mapping[str, Any], overlay: Mapping[str, Any]) -> dict[str, Any]:
    """``base`` with ``overlay`` merged in: sections merge key by key, any other value replaces."""
    out = dict(base)
    for key, value in overlay.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = deep_merge(out[key], value)
        else:
            out[key] = value
    return out


def load_config(path: str | Path | None, overrides: Sequence[str] = (),
                set_files: Sequence[str | Path] = ()) -> GenerateConfig:
    """Read, overlay, override and validate a config (``None`` = all defaults). ``set_files``
    (``--set-file``) are YAML overlays of dotted or nested keys, deep-merged in order over the
    file, before the ``--set`` overrides. An error that the file alone has names the file; one
    that only the overlays or the overrides bring names them."""
    data = read_yaml(path) if path is not None else {}
    source = str(path) if path is not None else "<defaults>"
    if not overrides and not set_files:
        return config_from_dict(data, source)
    layered = data
    for f in set_files:
        layered = deep_merge(layered, read_overlay(f))
    if set_files:
        try:
            config_from_dict(layered, "")
        except ConfigError as exc:
            config_from_dict(data, source)  # the file's own error first, if it has one
            over = f" (over {source})" if path is not None else ""
            names = ", ".join(f"--set-file {f}" for f in set_files)
            raise ConfigError(f"{names}{over}: {exc}") from None
    if not overrides:
        return config_from_dict(layered, "")
    merged = apply_overrides(layered, overrides)
    try:
        return config_from_dict(merged, "")
    except ConfigError as exc:
        config_from_dict(data, source)  # the file's own error first, if it has one
        text = str(exc)
        keys = [o.split("=", 1)[0].strip() for o in overrides]
        named = [o for o, k in zip(overrides, keys) if k and k in text] or list(overrides)
        over = f" (over {source})" if path is not None else ""
        raise ConfigError(f"{', '.join(f'--set {o}' for o in named)}{over}: {text}") from None


def config_to_dict(cfg: StrictModel) -> dict[str, Any]:
    """Plain data (``model_dump(mode="json")``), safe to ``yaml.safe_dump``/``json.dump``."""
    return cfg.model_dump(mode="json")


def save_config(cfg: StrictModel, path: str | Path) -> None:
    Path(path).write_text(yaml.safe_dump(config_to_dict(cfg), sort_keys=False), encoding="utf-8")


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
