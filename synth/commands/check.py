"""``synth check DATASET``: re-verify every sample folder of a dataset written by ``synth generate``.

For each ``samples/NNNNNN``: every expected file is present and readable with synth's own readers,
at the resolution in ``meta.json``; no NaN in any PFM/EXR; disparity is positive where finite,
``+inf`` only where there is no surface (depth ``+inf``) and equal to ``fx * B / Z`` elsewhere;
every non-occluded pixel (``mask0nocc``) has a finite disparity; masks hold only 0/255; the
GT check figure in ``meta.json`` passed within its tolerance; ``calib.txt`` agrees with the
meta. Dataset-level: ``manifest.json`` lists exactly the complete folders, no incomplete
``NNNNNN`` folder, and no recorded failures in ``errors/``. Exit 0 when all is well, 1 when
anything is wrong (each problem printed as ``NNNNNN: what``), 2 when DATASET is no dataset.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "check",
        help="re-verify every sample of a dataset (files, NaN, GT consistency, manifest)",
        description=__doc__.split("\n\n", 1)[1] if __doc__ else None,
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("dataset", metavar="DATASET", type=Path, help="dataset folder (holds dataset.json)")
    p.add_argument("--max-report", metavar="N", type=int, default=50, help="print at most N problems")
    return p


def run(args: argparse.Namespace) -> int:
    from synth.dataset.verify import check_dataset

    n, problems = check_dataset(args.dataset)
    for line in problems[: max(0, args.max_report)]:
        print(line)
    if len(problems) > args.max_report:
        print(f"... and {len(problems) - args.max_report} more")
    tmp = [p.name for p in (args.dataset / "samples").glob(".tmp-*")] if (args.dataset / "samples").is_dir() else []
    note = f"; {len(tmp)} leftover .tmp-* folders of killed runs (harmless; --resume removes them)" if tmp else ""
    status = "OK" if not problems else f"{len(problems)} problem(s)"
    print(f"synth check: {n} samples in {args.dataset}: {status}{note}", file=sys.stderr if problems else sys.stdout)
    return 1 if problems else 0
