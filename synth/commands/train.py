"""``synth train --dataset DIR --out DIR``: train a stereo network (AdamW + one-cycle) on a split."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    from synth.train.config import TrainConfig

    p = subparsers.add_parser(
        "train",
        help="train a stereo network (default: the small CPU baseline) on a synth dataset",
        description=(
            "A minimal training loop as the paper's (IGEV): AdamW with the one-cycle learning-rate "
            "schedule, random crops, smooth-L1 loss on the valid pixels (L1 sequence loss for "
            "iterative models). Writes OUT/checkpoint.pth (model, optimizer, step, config), "
            "OUT/model_final.pth and OUT/log.jsonl (step, loss, lr, seconds; validation lines with "
            "EPE / D1 from synth.train.metrics). --resume continues the same run."
        ),
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("--dataset", metavar="DIR", type=Path, action="append", default=None,
                   help="dataset root or sweep folder (repeatable; required unless --resume)")
    p.add_argument("--out", metavar="DIR", type=Path, required=True, help="run folder")
    d = TrainConfig.__dataclass_fields__
    dflt = lambda name: d[name].default  # noqa: E731
    # Options default to None so that --resume can tell what was given: a resumed run keeps its
    # config, changes what may change (--steps, --val-every, --ckpt-every) and refuses the rest.
    p.add_argument("--model", default=None, help="a model of synth.train.models.MODELS (default: small); a wrong name "
                   "is answered with the list")
    p.add_argument("--model-kwargs", metavar="JSON", default=None,
                   help='model keyword arguments, e.g. \'{"aggregation": "3d"}\' (default: none)')
    p.add_argument("--split", choices=["train", "val", "test"], default=None, help="training split (default: train)")
    p.add_argument("--input", choices=["rgb", "ppn"], default=None, help="ISP images or PPN images (default: rgb)")
    p.add_argument("--masks", default=None, help=f"masks ANDed into the loss's valid pixels (default: {dflt('masks')})")
    p.add_argument("--crop", metavar=("H", "W"), type=int, nargs=2, default=None, help="random crop, px (default: 96 160)")
    p.add_argument("--batch", type=int, default=None, help=f"batch size (default: {dflt('batch')})")
    p.add_argument("--steps", type=int, default=None,
                   help=f"optimizer steps (default: {dflt('steps')}; with --resume: continue the run to this many)")
    p.add_argument("--lr", type=float, default=None, help=f"one-cycle peak learning rate (default: {dflt('lr'):g}, the paper's)")
    p.add_argument("--weight-decay", type=float, default=None, help=f"AdamW weight decay (default: {dflt('weight_decay'):g})")
    p.add_argument("--max-disp", type=int, default=None, help="search range, px (default: the largest ndisp)")
    p.add_argument("--loss", choices=["smooth_l1", "l1"], default=None, help="per-pixel loss (default: smooth_l1)")
    p.add_argument("--val-every", metavar="K", type=int, default=None, help="validate every K steps (default: 0, at the end)")
    p.add_argument("--val-dataset", metavar="DIR", type=Path, default=None, help="validation root (default: the first --dataset)")
    p.add_argument("--val-split", choices=["train", "val", "test"], default=None, help="validation split (default: val)")
    p.add_argument("--ckpt-every", metavar="K", type=int, default=None,
                   help=f"write checkpoint.pth every K steps (default: {dflt('ckpt_every')})")
    p.add_argument("--seed", type=int, default=None, help="initialisation, batch order, augmentation (default: 0)")
    p.add_argument("--resume", action="store_true",
                   help="continue OUT/checkpoint.pth with the checkpoint's own config (from any folder: its dataset "
                        "paths are stored absolute); only --steps, --val-every and --ckpt-every may change")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


#: CLI option -> TrainConfig field.
OPTION_FIELDS = {
    "model": "model", "model_kwargs": "model_kwargs", "split": "split", "input": "input", "masks": "masks",
    "crop": "crop_hw", "batch": "batch", "steps": "steps", "lr": "lr", "weight_decay": "weight_decay",
    "max_disp": "max_disp", "loss": "loss", "val_every": "val_every", "val_dataset": "val_dataset",
    "val_split": "val_split", "ckpt_every": "ckpt_every", "seed": "seed",
}

#: What ``synth`` prints after Ctrl-C (see :mod:`synth.cli`).
INTERRUPT_HINT = "a checkpoint at the step reached is kept; `synth train --out RUN --resume` continues"


def given_options(args: argparse.Namespace) -> dict[str, Any]:
    """The TrainConfig fields the command line sets (options left out are absent)."""
    from synth.errors import ConfigError

    out: dict[str, Any] = {}
    for opt, fld in OPTION_FIELDS.items():
        v = getattr(args, opt)
        if v is None:
            continue
        if opt == "model_kwargs":
            try:
                v = json.loads(v)
            except json.JSONDecodeError as exc:
                raise ConfigError(f"--model-kwargs: not valid JSON ({exc})") from None
            if not isinstance(v, dict):
                raise ConfigError("--model-kwargs: expected a JSON object")
        elif opt == "crop":
            v = tuple(v)
        elif opt == "val_dataset":
            v = str(Path(v).resolve())
        out[fld] = v
    return out


def run(args: argparse.Namespace) -> int:
    from synth.errors import ConfigError
    from synth.train.loop import CHECKPOINT, RESUME_MAY_CHANGE, TrainConfig, load_checkpoint, train

    given = given_options(args)
    datasets = None if args.dataset is None else tuple(str(Path(d).resolve()) for d in args.dataset)
    ck = args.out / CHECKPOINT
    if args.resume:
        if not ck.exists():
            raise ConfigError(f"--resume: no {CHECKPOINT} in {args.out}")
        stored = TrainConfig.from_dict(load_checkpoint(ck)["config"]).to_dict()
        if datasets is not None:
            given["dataset"] = datasets
        changed = {k: v for k, v in given.items() if TrainConfig.from_dict({**stored, k: v}).to_dict()[k] != stored[k]}
        refused = sorted(k for k in changed if k not in RESUME_MAY_CHANGE)
        if refused:
            names = ", ".join(f"--{k.replace('_', '-')}" if k != "crop_hw" else "--crop" for k in refused)
            raise ConfigError(f"--resume: {names} differ(s) from the run's own config; a resumed run keeps it "
                              f"(only {', '.join('--' + k.replace('_', '-') for k in RESUME_MAY_CHANGE)} can change)")
        cfg = TrainConfig.from_dict({**stored, **changed})
        if "steps" in changed:
            print(f"resume: steps {stored['steps']} -> {cfg.steps} (the schedule of a {cfg.steps}-step run from the "
                  f"checkpoint's step on)")
    else:
        if datasets is None:
            raise ConfigError("--dataset DIR is required (unless --resume continues a run with its own config)")
        cfg = TrainConfig(dataset=datasets, **given)
    res = train(cfg, args.out, resume=args.resume, progress=not args.no_progress)
    val = "" if not res.val else f"; val {cfg.val_split}: EPE {res.val['epe']:.3f} px, D1 {res.val['d1']:.2f} %"
    print(f"done: {res.steps} steps in {res.seconds:.1f} s, last loss {res.final_loss:.4f}{val}; wrote {res.checkpoint}")
    return 0
