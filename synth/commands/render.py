"""``synth render SCENE.yaml``: render one saved scene spec into a sample folder."""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "render",
        help="render a saved scene spec (scenes/*.yaml or a sample's scene.yaml) into a sample folder",
        description=(
            "Render one scene spec with a config and write the same files as one sample of "
            "`synth generate`. The Monte Carlo and sensor seeds default to the spec's seed, so "
            "re-rendering a sample's scene.yaml with its dataset's config.yaml reproduces it."
        ),
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("scene", type=Path, help="scene spec YAML")
    p.add_argument("--config", metavar="YAML", type=Path, default=None, help="config file (default: built-in defaults)")
    p.add_argument("--out", metavar="DIR", type=Path, required=True, help="output sample folder (must not exist)")
    p.add_argument("--seed", type=int, default=None, help="render/sensor seed (default: the spec's seed)")
    p.add_argument("--set", metavar="KEY=VALUE", action="append", default=[], dest="overrides", help="config override")
    p.add_argument("--set-file", metavar="YAML", type=Path, action="append", default=[], dest="set_files",
                   help="a config overlay (nested sections or dotted keys, e.g. synth fit's fitted.yaml) merged over "
                        "the config before --set (repeatable)")
    return p


def run(args: argparse.Namespace) -> int:
    from synth.config import load_config
    from synth.dataset.writer import sample_meta, write_sample_files
    from synth.pipeline import GenerationContext, render_and_develop
    from synth.io.text import write_json
    from synth.errors import ConfigError
    from synth.io.atomic import atomic_output_dir
    from synth.render.ground_truth import require_passed
    from synth.scene.spec import load_scene

    cfg = load_config(args.config, args.overrides, args.set_files)
    spec = load_scene(args.scene)
    out: Path = args.out
    if out.exists() or out.is_symlink():
        raise ConfigError(f"--out {out} already exists; choose a new folder")
    ctx = GenerationContext.build(cfg)
    seed = spec.seed if args.seed is None else args.seed
    # the temporary folder is made before rendering: an --out that cannot be written fails now
    with atomic_output_dir(out, "--out") as tmp:
        t0 = time.perf_counter()
        rendered, check, images = render_and_develop(ctx, spec, seed)
        require_passed(check, str(args.scene))
        write_sample_files(tmp, ctx, spec, rendered, images)
        rendered.timing_s["total_s"] = time.perf_counter() - t0
        write_json(tmp / "meta.json", sample_meta(ctx, None, seed, spec, rendered, check, images))
    print(
        f"wrote {out} in {rendered.timing_s['total_s']:.2f} s; GT reprojection error "
        f"{check.max_error_px:.2e} px (max over {check.checked_pixels} non-occluded pixels); PPN decoder {cfg.ppn.decoder}"
    )
    return 0
