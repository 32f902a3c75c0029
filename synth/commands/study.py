"""``synth study --mode quick --out DIR``: the paper's Table 1 on a cross-scene target with
replicated training and tests that can resolve an effect, and a factor-by-factor ablation in
physical units, on synthetic data (:mod:`synth.studies.domain_gap`)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any


def _seeds(text: str) -> tuple[int, ...]:
    try:
        return tuple(int(s) for s in text.split(",") if s.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"--seeds: expected comma-separated integers, got {text!r}") from None


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "study",
        help="domain-gap study: Table 1 on a cross-scene target with tests that can resolve, and a factor ablation",
        description=(
            "Renders the source (speckle scenes), a SceneFlow analogue of its own (projector off, another layout and "
            "depth range, texture everywhere) and a cross-scene target (its own sampler: brighter coloured ambient "
            "light, other albedos, more dark and metal surfaces, finer texture, nearer), develops the target through "
            "shifted devices by synth sweep, trains the small network on SceneFlow-analogue RGB and PPN and on speckle "
            "PPN and RGB (replicates differing in seed and training subset, fixed length), scores every model and SGBM "
            "per image, and tests the paper's orderings one-sided with a crossed bootstrap over replicates and scenes "
            "(Holm-corrected), with a positive control, variance components and minimum detectable effects. Writes "
            "DIR/study.md (the report, with PNG plots), DIR/study.json and DIR/table.txt. Re-running resumes. quick: "
            "<= 30 min on 2 CPU cores; gpu: sized for one GPU; full: the paper's scale."
        ),
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("--mode", choices=["quick", "gpu", "full"], default="quick",
                   help="preset of synth.studies.domain_gap.STUDY_MODES")
    p.add_argument("--out", metavar="DIR", type=Path, required=True, help="study folder")
    p.add_argument("--config", metavar="YAML", default=None,
                   help="synth generate config of every render (default: the mode's, in render_configs/)")
    p.add_argument("--set", metavar="KEY=VALUE", action="append", default=[], dest="overrides",
                   help="extra `synth generate --set` for every render (repeatable)")
    p.add_argument("--num-source", type=int, default=None, help="source samples (default: the mode's)")
    p.add_argument("--num-sceneflow", type=int, default=None, help="SceneFlow-analogue samples (default: the mode's)")
    p.add_argument("--num-target", type=int, default=None, help="target scenes (default: the mode's)")
    p.add_argument("--seeds", type=_seeds, default=None, help="replicate seeds, e.g. 0,1,2 (default: the mode's)")
    p.add_argument("--steps", type=int, default=None, help="training steps per run (default: the mode's)")
    p.add_argument("--model", default=None, help="network of synth.train.models.MODELS (default: small)")
    p.add_argument("--workers", type=int, default=None, help="processes for rendering, sweeps, training, scoring")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.add_argument("--report-only", action="store_true",
                   help="recompute every figure and rewrite DIR's report from its study.json; runs nothing")
    return p


def run(args: argparse.Namespace) -> int:
    from synth.studies.domain_gap import format_table, rewrite_report, run_study, study_config

    if args.report_only:
        result = rewrite_report(args.out)
        print(format_table(result))
        print(f"rewrote {args.out / 'study.md'}, {args.out / 'study.json'}, {args.out / 'table.txt'}")
        return 0
    over: dict[str, Any] = {}
    if args.config is not None:
        over["generate_config"] = args.config
    if args.overrides:
        over["generate_overrides"] = tuple(args.overrides)
    for name in ("num_source", "num_sceneflow", "num_target", "seeds", "workers", "steps"):
        if getattr(args, name) is not None:
            over[name] = getattr(args, name)
    if args.model is not None:
        over["train"] = {"model": args.model}
    cfg = study_config(args.mode, **over)
    result = run_study(cfg, args.out, progress=not args.no_progress)
    print(format_table(result))
    print("timings (s): " + ", ".join(f"{k} {v}" for k, v in result["timings"]["wall_s"].items()))
    print(f"wrote {args.out / 'study.md'}, {args.out / 'study.json'}, {args.out / 'table.txt'}")
    return 0
