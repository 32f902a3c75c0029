"""``synth graycode SCENE.yaml``: simulate the paper's Gray-code ground-truth measurement (§3.3)."""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "graycode",
        help="simulate the Gray-code + phase-shift GT measurement of a scene and compare it with the exact GT",
        description=(
            "Render a Gray-code + phase-shift sequence of a saved scene through the same projector, sensor and "
            "ISP as `synth generate`, decode projector columns in both cameras, match them into a 'measured' "
            "disparity and compare it with the exact GT: writes report.json (EPE, bad-0.5/1/2, coverage, failure "
            "classes, cost), failure_map.png, error.png and disp_graycode.pfm. Each --sweep adds a label-noise "
            "curve (curve_KEY.csv/.json/.png); albedo re-renders, sensor keys (ambient_level, exposure_s, ...) "
            "re-use the renders."
        ),
        epilog="example: synth graycode scenes/plane_1m.yaml --out /tmp/gc --set rig.resolution_scale=0.05 "
        "--sweep ambient_level=0,0.5,1,2 --sweep exposure_s=0.0025,0.005,0.01",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("scene", type=Path, help="scene spec YAML (scenes/*.yaml or a sample's scene.yaml)")
    p.add_argument("--out", metavar="DIR", type=Path, required=True,
                   help="output folder (new, empty, or an earlier `synth graycode` output, replaced whole; it appears "
                        "when the run is done)")
    p.add_argument("--config", metavar="YAML", type=Path, default=None, help="dataset config (rig, render, camera)")
    p.add_argument("--set", metavar="KEY=VALUE", action="append", default=[], dest="overrides", help="config override, e.g. rig.resolution_scale=0.05")
    p.add_argument("--set-file", metavar="YAML", type=Path, action="append", default=[], dest="set_files",
                   help="a config overlay (nested sections or dotted keys, e.g. synth fit's fitted.yaml) merged over "
                        "the config before --set (repeatable)")
    p.add_argument("--gc", metavar="KEY=VALUE", action="append", default=[], dest="gc_overrides",
                   help="Gray-code option (synth.studies.graycode.GraycodeConfig), e.g. phase_period_px=16, triangulation=projector, capture=ideal")
    p.add_argument("--sweep", metavar="KEY=V1,V2,...", action="append", default=[], dest="sweeps",
                   help="label-noise curve over albedo or a camera.sensor field (ambient_level, exposure_s, ...)")
    p.add_argument("--seed", type=int, default=None, help="render/sensor seed (default: the spec's seed)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar over the renders")
    return p


def gc_config(overrides: list[str]):
    from pydantic import ValidationError

    from synth.config import parse_override
    from synth.config_base import validation_error_to_config_error
    from synth.errors import ConfigError
    from synth.io.text import plain_copy
    from synth.studies.graycode import GraycodeConfig

    data: dict[str, Any] = {}
    for text in overrides:
        parts, value = parse_override(text)
        if len(parts) != 1:
            raise ConfigError(f"--gc {text!r}: keys are flat (valid keys: {list(GraycodeConfig.model_fields)})")
        data[parts[0]] = value
    try:
        return GraycodeConfig.model_validate(plain_copy(data))
    except ValidationError as exc:
        raise validation_error_to_config_error(exc, GraycodeConfig, "--gc", ("graycode",)) from None


def check_sweep_values(ctx, key: str, values: list[float]) -> None:
    """Validate every swept value before anything renders (a bad value names the key)."""
    from pydantic import ValidationError

    from synth.camera.config import SensorConfig
    from synth.config_base import validation_error_to_config_error
    from synth.errors import ConfigError
    from synth.studies.graycode import camera_configs

    for v in values:
        if key == "albedo":
            if not 0.0 <= v <= 1.0:
                raise ConfigError(f"--sweep albedo={v:g}: must lie in [0, 1]")
            continue
        try:
            camera_configs(ctx, {key: v})
        except ValidationError as exc:
            raise validation_error_to_config_error(exc, SensorConfig, f"--sweep {key}={v:g}", ("camera", "sensor")) from None


def run(args: argparse.Namespace) -> int:
    from synth.config import config_to_dict, load_config
    from synth.pipeline import GenerationContext
    from synth.io.atomic import atomic_output_dir
    from synth.scene.spec import load_scene
    from synth.studies.graycode import parse_sweep, simulate_graycode, sweep, write_curve, write_result

    from synth.io.outputs import check_output_place
    from synth.render.backend import check_forced_variant

    check_output_place(args.out, [("SCENE", args.scene), ("--config", args.config),
                                  *(("--set-file", f) for f in args.set_files)])
    cfg = load_config(args.config, args.overrides, args.set_files)
    gc = gc_config(args.gc_overrides)
    sweeps = [parse_sweep(s) for s in args.sweeps]
    spec = load_scene(args.scene)
    out: Path = args.out
    ctx = GenerationContext.build(cfg)
    for key, values in sweeps:
        check_sweep_values(ctx, key, values)
    seed = spec.seed if args.seed is None else args.seed
    # the output is a temporary folder until every render and file is done: an --out that cannot
    # be written fails before the first render, and a failed run leaves nothing behind
    check_forced_variant()
    with atomic_output_dir(out, "--out", command="graycode") as tmp:
        t0 = time.perf_counter()
        result, renders = simulate_graycode(ctx, spec, gc, seed, progress=not args.no_progress)
        write_result(tmp, result, renders, gc, {"scene": str(args.scene), "seed": seed, "dataset_config": config_to_dict(cfg)})
        m, c = result.metrics, result.cost
        print(
            f"measured: EPE {m['epe_px']:.4f} px, bad-1 {m['bad_1']:.4f}, coverage {m['coverage']:.3f} "
            f"({c['resolution'][0]}x{c['resolution'][1]}, period {renders.seq.period_px} px, {renders.seq.n_bits} Gray bits, "
            f"{c['renders']['total']} renders, {c['total_s']:.1f} s)"
        )
        for key, values in sweeps:
            print(f"sweep {key}: {len(values)} values" + (" (re-renders each)" if key == "albedo" else " (sensor stage only)"))
            rows = sweep(ctx, spec, key, values, gc, seed, renders=renders, progress=not args.no_progress)
            for r in rows:
                print(f"  {key}={r[key]:g}: EPE {r['epe_px']:.4f} px, bad-1 {r['bad_1']:.4f}, coverage {r['coverage']:.3f}, {r['seconds']:.1f} s")
            paths = write_curve(tmp, key, rows)
            print(f"  curve: {', '.join(p.name for p in paths)}")
    print(f"wrote {out} in {time.perf_counter() - t0:.1f} s")
    return 0
