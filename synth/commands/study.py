"""``synth study --mode quick --out DIR``: the paper's Table 1 with seeds and intervals, and a
factor-by-factor ablation, on synthetic data (:mod:`synth.studies.domain_gap`)."""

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
        help="domain-gap study (Table 1 with CIs over seeds) and a factor-by-factor ablation",
        description=(
            "Renders speckle source scenes and unseen target scenes (synth generate, plus re-renders of "
            "the target for the uncompensated projector gamma), derives the domains by synth sweep "
            "(textured = projector off: the SceneFlow analogue; the real-like target: defocus, chromatic "
            "aberration, projector gamma, DLP imbalance, rectification residual, another ISP) and one "
            "sweep per ablation point, trains the small network on textured RGB, textured PPN, speckle "
            "PPN and speckle RGB with several seeds, each until its in-domain validation EPE plateaus, "
            "and scores everything against SGBM. Writes DIR/study.md (the report, with PNG plots), "
            "DIR/study.json and DIR/table.txt. Orderings of the paper hold or fail only when the 95 % "
            "intervals over seeds separate. Re-running resumes. quick: <= 30 min on 2 CPU cores; "
            "full: for a GPU node (the report of a quick run estimates its runtime)."
        ),
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("--mode", choices=["quick", "full"], default="quick",
                   help="preset of synth.studies.domain_gap.STUDY_MODES")
    p.add_argument("--out", metavar="DIR", type=Path, required=True, help="study folder")
    p.add_argument("--config", metavar="YAML", default=None,
                   help="synth generate config of every render (default: render_configs/study_<mode>.yaml)")
    p.add_argument("--set", metavar="KEY=VALUE", action="append", default=[], dest="overrides",
                   help="extra `synth generate --set` for every render (repeatable)")
    p.add_argument("--num-source", type=int, default=None, help="source samples (default: the mode's)")
    p.add_argument("--num-target", type=int, default=None, help="target samples (default: the mode's)")
    p.add_argument("--seeds", type=_seeds, default=None, help="training seeds, e.g. 0,1,2 (default: the mode's)")
    p.add_argument("--max-steps", type=int, default=None,
                   help="step cap per run (a multiple of the validation period; default: the mode's)")
    p.add_argument("--model", default=None, help="network of synth.train.models.MODELS (default: small)")
    p.add_argument("--workers", type=int, default=None, help="processes for rendering, sweeps, training, scoring")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.add_argument("--report-only", action="store_true",
                   help="rewrite DIR's report (verdicts, orderings, study.md, plots) from its study.json; runs nothing")
    return p


def run(args: argparse.Namespace) -> int:
    from synth.studies.domain_gap import format_table, rewrite_report, run_study, study_config

    over: dict[str, Any] = {}
    if args.config is not None:
        over["generate_config"] = args.config
    if args.overrides:
        over["generate_overrides"] = tuple(args.overrides)
    for name in ("num_source", "num_target", "seeds", "workers"):
        if getattr(args, name) is not None:
            over[name] = getattr(args, name)
    if args.max_steps is not None:
        over["plateau"] = {"max_steps": args.max_steps}
    if args.model is not None:
        over["train"] = {"model": args.model}
    if args.report_only:
        result = rewrite_report(args.out)
        print(format_table(result))
        print(f"rewrote {args.out / 'study.md'}, {args.out / 'study.json'}, {args.out / 'table.txt'}")
        return 0
    cfg = study_config(args.mode, **over)
    result = run_study(cfg, args.out, progress=not args.no_progress)
    print(format_table(result))
    t = result["timings_s"]
    print("timings (s): " + ", ".join(f"{k} {v}" for k, v in t.items()))
    print(f"wrote {args.out / 'study.md'}, {args.out / 'study.json'}, {args.out / 'table.txt'}")
    return 0
