"""The procedural scene sampler: :class:`SceneSamplerConfig` (the ``scene:`` section of a config)
and :func:`sample_scene`, which draws a :class:`~synth.scene.spec.SceneSpec` deterministically
from a seed with one of the layouts of :mod:`synth.scene.layouts` (background, support, objects
from :mod:`synth.scene.families`, materials from :mod:`synth.scene.materials`, ambient light from
:mod:`synth.scene.lights`).

Regenerate the shipped examples with ``python -m synth.scene.sampler --examples scenes/`` or one
scene with ``python -m synth.scene.sampler --seed N --out path.yaml``.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from pathlib import Path

import yaml
from pydantic import ValidationError

from synth.config_base import validation_error_to_config_error
from synth.scene.config import SceneRig, SceneSamplerConfig
from synth.errors import ConfigError
from synth.scene.analytic import plane_scene
from synth.scene.layouts import sample_layout_scene
from synth.scene.spec import SceneSpec, save_scene

__all__ = ["SceneSamplerConfig", "sample_scene", "write_example_scenes"]

def sample_scene(cfg: SceneSamplerConfig, seed: int, rig: SceneRig | None = None) -> SceneSpec:
    """Draw a random scene, deterministically from ``seed``, with the layout ``cfg.layout``
    (see :mod:`synth.scene.layouts`: background, support, objects from the object families, materials
    from :mod:`synth.scene.materials`, ambient light from :mod:`synth.scene.lights`).

    Raises
    ------
    ConfigError
        If ``min_objects`` objects cannot be placed (the config is too tight).
    """
    return sample_layout_scene(cfg, rig if rig is not None else SceneRig.default(), seed)


# --------------------------------------------------------------------------------------------
# Shipped examples / CLI
# --------------------------------------------------------------------------------------------


def write_example_scenes(out_dir: str | Path) -> list[Path]:
    """(Re)write the shipped examples: ``plane_1m.yaml``, ``plane_0p75m.yaml`` (analytic planes)
    and ``example_000.yaml``, ``example_001.yaml`` (default sampler, seeds 0 and 1),
    ``example_table_000.yaml``, ``example_bin_000.yaml`` (the table and bin layouts, seed 0)."""
    d = Path(out_dir)
    out = [
        save_scene(plane_scene(1.0), d / "plane_1m.yaml"),
        save_scene(plane_scene(0.75), d / "plane_0p75m.yaml"),
    ]
    cfg = SceneSamplerConfig()
    for seed in (0, 1):
        out.append(save_scene(sample_scene(cfg, seed), d / f"example_{seed:03d}.yaml"))
    for layout in ("table", "bin"):
        c = SceneSamplerConfig(layout=layout)
        out.append(save_scene(sample_scene(c, 0), d / f"example_{layout}_000.yaml"))
    return out


def main(argv: Sequence[str] | None = None) -> int:
    import argparse

    parser = argparse.ArgumentParser(
        prog="python -m synth.scene.sampler",
        description="Sample a scene spec from a seed (default sampler config) and save it as YAML, "
        "or regenerate the shipped examples.",
    )
    parser.add_argument("--seed", type=int, help="scene seed")
    parser.add_argument("--out", type=Path, help="output YAML path (with --seed)")
    parser.add_argument(
        "--config", type=Path, help="YAML file with SceneSamplerConfig fields (optional)"
    )
    parser.add_argument(
        "--examples", type=Path, metavar="DIR", help="rewrite the shipped example scenes into DIR"
    )
    args = parser.parse_args(argv)
    try:
        if args.examples is not None:
            for p in write_example_scenes(args.examples):
                print(p)
            return 0
        if args.seed is None or args.out is None:
            parser.error("give --seed and --out, or --examples DIR")
        cfg = SceneSamplerConfig()
        if args.config is not None:
            data = yaml.safe_load(args.config.read_text()) or {}
            try:
                cfg = SceneSamplerConfig.model_validate(data)
            except ValidationError as exc:
                raise validation_error_to_config_error(
                    exc, SceneSamplerConfig, str(args.config)
                ) from None
        print(save_scene(sample_scene(cfg, args.seed), args.out))
        return 0
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
